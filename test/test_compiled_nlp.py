"""Compiled NLP blocks (issue 17, ``ocp/chain.py``, ``ocp/node_blocks.py``): the chain-rule blocks
against CasADi's AD of the whole node (no compiler needed), and a plan with the blocks compiled
against the same plan in the VM (same iterations, same J)."""

import dataclasses
import hashlib
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from ctcr_planner.model import KinematicsModel, load_robot
from ctcr_planner.model.compiled import CompilationError, generated_c
from ctcr_planner.ocp import Planner, PlannerOptions, PlanProblem, TerminalMode, Weights
from ctcr_planner.ocp.examples import EXAMPLES_DIR, load_example
from ctcr_planner.ocp.clearance import ClearanceSpec
from ctcr_planner.ocp.nlp import TranscribedOcp
from ctcr_planner.ocp import chain
from ctcr_planner.ocp.chain import _split_product, structural_function
from ctcr_planner.ocp.node_blocks import bound, chain_blocks, sx_blocks
from ctcr_planner.ocp.problem import VolumeMeasure

ROBOTS = Path(__file__).resolve().parents[1] / "config" / "robots"


def node_point(ocp, rng):
    """A node argument near an equilibrium with plausible parameters (unit, smoothing, y_FTL)."""
    model, n = ocp.model, ocp.model.n_tubes
    y = np.concatenate([np.full(n, 0.04), rng.uniform(-1, 1, n)])
    z = np.concatenate([y, np.ravel(model.solve(y).X, order="F")])
    z += 1e-3 * rng.standard_normal(z.size)
    p_global = rng.standard_normal(ocp.parameters.n_request)
    slices = ocp.parameters._slices(ocp.parameters.request_sizes)
    p_global[slices["unit"]], p_global[slices["distance_smoothing"]] = 0.01, 0.01
    p_global[slices["reference_controls"]] = np.concatenate([np.full(n, 0.04), np.zeros(n)])
    return [z, rng.standard_normal(ocp.parameters.n_node), np.array([0.1, 1.0]), p_global]


@pytest.mark.parametrize("robot, measure, terminal, stability", [
    ("table1", VolumeMeasure.FTL_DEVIATION, True, True),
    ("table1", VolumeMeasure.SWEPT_AREA, False, False),
    ("two_tubes", VolumeMeasure.FTL_DEVIATION, False, True)])
def test_chain_blocks_are_the_derivatives_of_the_whole_node(robot, measure, terminal, stability):
    """Each chain block is CasADi's AD of the whole node (SX), the partial Hessian included; and
    the partial Hessian is the full one with the stability rows' multipliers set to 0 (the rows
    located here from the row sizes, independently of ``node_rows``)."""
    model = KinematicsModel(load_robot(ROBOTS / f"{robot}.yaml"), 1, 4, compiled=False)
    ocp = TranscribedOcp(model, 2, measure, terminal, stability)
    node = ocp._node_function()
    reference = sx_blocks(node, ocp.node_rows().get("stability"))
    chained = bound(chain_blocks(ocp, "test_chain"), model.params)
    assert (chained.partial_hessian is None) == (reference.partial_hessian is None) == (not stability)
    rng = np.random.default_rng(3)
    args = node_point(ocp, rng)
    mu = rng.standard_normal(node.size1_out(1))
    for ours, theirs in zip(chained.functions(), reference.functions(), strict=True):
        extra = [0.7, mu] if ours.n_in() > 4 else []
        for a, b in zip(ours.call([*args, *extra]), theirs.call([*args, *extra]), strict=True):
            a, b = np.array(ca.densify(a)), np.array(ca.densify(b))
            assert np.abs(a - b).max() <= 1e-12 * max(1.0, np.abs(b).max()), ours.name()
    if stability:
        start = model.nx * model.n_nodes + model.n_tubes + 1 + (3 if terminal else 0)
        zeroed = mu.copy()
        zeroed[start:start + (model.n_tubes - 1) * 4] = 0.0   # 4 RK4 steps per segment S_k, k >= 2
        partial = np.array(ca.densify(chained.partial_hessian(*args, 0.7, mu)))
        full = np.array(ca.densify(chained.hessian(*args, 0.7, zeroed)))
        assert np.abs(partial - full).max() <= 1e-12 * np.abs(full).max()
        assert np.abs(partial - np.array(ca.densify(chained.hessian(*args, 0.7, mu)))).max() > 1e-6


def other_two_tubes():
    """A robot of two tubes unlike two_tubes.yaml (stiffer, more curved, shorter) that can snap as
    well (the same NLP variant: margin rows)."""
    base = load_robot(ROBOTS / "two_tubes.yaml")
    tubes = [dataclasses.replace(tube, K11=1.5 * tube.K11, K33=1.2 * tube.K33,
                                 precurvature=(1.1 * tube.precurvature[0], 0.0, 0.0),
                                 max_length=tube.max_length - 0.02) for tube in base.tubes]
    return dataclasses.replace(base, tubes=tuple(tubes), name="other_two_tubes")


def test_the_compiled_blocks_hold_no_robot_and_no_scene():
    """The C of the chain blocks is the same for two robots with N tubes (their parameters are an
    input) and with the clearance rows of a scene (the obstacles are not their input), and bound
    to each robot they differ."""
    robots = load_robot(ROBOTS / "two_tubes.yaml"), other_two_tubes()
    ocps = [TranscribedOcp(KinematicsModel(robot, 1, 4, compiled=False), 2,
                           VolumeMeasure.FTL_DEVIATION, False, True) for robot in robots]
    in_a_scene = TranscribedOcp(ocps[0].model, 2, VolumeMeasure.FTL_DEVIATION, False, True,
                                ClearanceSpec(2))
    blocks = [chain_blocks(ocp, "test_chain") for ocp in [*ocps, in_a_scene]]
    for a, b, c in zip(*(block.functions() for block in blocks), strict=True):
        assert generated_c(a) == generated_c(b) == generated_c(c), a.name()
    args = node_point(ocps[0], np.random.default_rng(4))
    values = [bound(block, ocp.model.params).values.call(args) for block, ocp in zip(blocks, ocps)]
    assert np.abs(np.array(values[0][1]) - np.array(values[1][1])).max() > 1e-3


def two_tube_problem() -> PlanProblem:
    return PlanProblem(initial_controls=np.array([0.05, 0.04, 0.0, 0.0]),
                       target_position=np.array([0.01, 0.0, 0.085]),
                       weights=Weights(lambda0=1.0, lambda3=1e-3), length_unit=0.01)


@pytest.fixture(scope="module")
def two_plans():
    """The same request planned with the node blocks compiled and in the VM (two tubes)."""
    robot, problem = load_robot(ROBOTS / "two_tubes.yaml"), two_tube_problem()
    planners = {mode: Planner(robot, 4, PlannerOptions(compiled=mode)) for mode in (True, False)}
    return {mode: (planner, planner.solve(problem)) for mode, planner in planners.items()}


def test_a_compiled_plan_is_the_interpreted_plan(two_plans):
    (fast, a), (vm, b) = two_plans[True], two_plans[False]
    assert all(built.ocp.evaluation.compiled for built in fast._built.values())
    assert not any(built.ocp.evaluation.compiled for built in vm._built.values())
    assert a.status.has_plan and b.status.has_plan, (a.message, b.message)
    assert a.iterations == b.iterations
    assert abs(a.objective - b.objective) <= 1e-9
    assert np.abs(a.controls - b.controls).max() <= 1e-8


def test_a_second_robot_with_as_many_tubes_reuses_the_libraries(two_plans):
    """Planned with the libraries two_plans compiled for two_tubes.yaml (a cache hit, no compiler
    run), another two-tube robot's plan is its plan in the VM."""
    robot, problem = other_two_tubes(), two_tube_problem()
    plans = {}
    for mode in (True, False):
        planner = Planner(robot, 4, PlannerOptions(compiled=mode))
        plans[mode] = planner.solve(problem)
        evaluation = planner.built_nlp(problem).ocp.evaluation
        assert evaluation.compiled == mode and evaluation.cache_hit == mode, evaluation
    a, b = plans[True], plans[False]
    assert a.status.has_plan and b.status.has_plan, (a.message, b.message)
    assert a.iterations == b.iterations and abs(a.objective - b.objective) <= 1e-9
    assert np.abs(a.controls - b.controls).max() <= 1e-8
    reference = two_plans[False][1]
    assert np.abs(a.controls - reference.controls).max() > 1e-3   # another robot, another plan


def test_an_iteration_evaluates_each_derivative_once():
    """IPOPT's fixed variables (y(t_0), the guarded node-0 states) without bound multipliers
    (solver.IPOPT_OPTIONS): with them, an iteration of the 6.1 plan (m = 10) evaluates the
    gradient twice."""
    example = load_example(EXAMPLES_DIR / "6_1_ftl_deviation.yaml", ["lambda2=50"])
    planner = Planner(example.robot, example.intervals, PlannerOptions(compiled=False))
    result = planner.solve(example.problem)
    stats = planner.built_nlp(example.problem).cold.stats()
    assert result.status.has_plan and stats["iter_count"] == result.iterations >= 5
    assert stats["n_call_nlp_grad_f"] <= stats["iter_count"] + 2
    assert stats["n_call_nlp_jac_g"] <= stats["iter_count"] + 2
    assert stats["n_call_nlp_hess_l"] == stats["iter_count"]


def test_without_a_compiler_the_blocks_stay_in_the_vm_or_the_build_fails(monkeypatch, two_plans):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    planner, problem = two_plans[False][0], two_tube_problem()
    fallback = Planner(planner.robot, 4, PlannerOptions(compiled=None)).built_nlp(problem)
    assert not fallback.ocp.evaluation.compiled
    assert "no C compiler" in fallback.ocp.evaluation.detail
    with pytest.raises(CompilationError, match="no C compiler"):
        Planner(planner.robot, 4, PlannerOptions(compiled=True)).built_nlp(problem)


def test_planner_node_with_compiled_nlp_plans_the_interpreted_plan(ros, two_plans):
    """planner_node's compiled_nlp parameter: its NLP is compiled, and a request
    gets the Planner's interpreted plan (same iterations, J to 1e-9)."""
    from rclpy.parameter import Parameter
    from test_nodes import FRAME, Graph

    from ctcr_planner.nodes.plan_messages import request_from_problem
    interpreted = two_plans[False][1]
    graph = Graph(ros, sim=False, planner=[
        Parameter("robot_file", value=str(ROBOTS / "two_tubes.yaml")),
        Parameter("compiled_nlp", value=True), Parameter("intervals", value=4)])
    assert ros.spin_until(graph.planner.solver_ready.is_set, 120.0), "solver never ready"
    built = graph.planner._planners[4]._built.values()
    assert built and all(b.ocp.evaluation.compiled for b in built)
    # reach mode (the default) and its penalty-mode fallback: no compile inside a request
    assert {b.key[2] for b in built} == {TerminalMode.CONSTRAINT, TerminalMode.PENALTY}
    request = request_from_problem(two_tube_problem(), 4, FRAME)
    request.request_id, request.time_limit = "compiled", 120.0
    graph.publish("plan_request", request)
    result = graph.next_result(120.0)
    assert result.status == interpreted.status.value, result.message
    assert result.iterations == interpreted.iterations
    assert abs(result.objective - interpreted.objective) <= 1e-9


STRUCTURAL_CASE = """
import hashlib
import casadi as ca
from ctcr_planner.model.compiled import generated_c
from ctcr_planner.ocp.chain import _split_product, structural_function
J, S = ca.MX.sym("J", ca.Sparsity.lower(3)), ca.MX.sym("S", ca.Sparsity.dense(3, 2))
product = structural_function("fwd3", _split_product((3,)), [J, S], {})
print(product.name(), hashlib.sha256(generated_c(product).encode()).hexdigest())
"""


def test_structural_products_are_shared_fold_constants_and_are_named_by_content():
    """chain.structural_function: one Function per kind and sparsities in a cache (a second
    request returns it), a constant argument folded in (not an input), the product exact, and
    its name and generated C (the compile cache's key) the same in another process."""
    build, cache = _split_product((3,)), {}
    J, S = ca.MX.sym("J", ca.Sparsity.lower(3)), ca.MX.sym("S", ca.Sparsity.dense(3, 2))
    product = structural_function("fwd3", build, [J, S], cache)
    again = [ca.MX.sym("K", ca.Sparsity.lower(3)), ca.MX.sym("T", ca.Sparsity.dense(3, 2))]
    assert structural_function("fwd3", build, again, cache) is product
    selection = ca.DM([[1, 0], [0, 0], [0, 1]])
    folded = structural_function("fwd3", build, [J, ca.MX(selection)], cache)
    assert folded is not product and folded.n_in() == 1
    values = ca.DM(ca.Sparsity.lower(3), [1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    np.testing.assert_array_equal(np.array(ca.densify(folded(values))),
                                  np.array(ca.densify(values)) @ np.array(selection))
    other = subprocess.run([sys.executable, "-c", STRUCTURAL_CASE], capture_output=True, text=True,
                           check=True, timeout=120)
    assert other.stdout.split() == [product.name(),
                                    hashlib.sha256(generated_c(product).encode()).hexdigest()]


@pytest.mark.parametrize("limit", [0, 10 ** 9], ids=["all-in-mx", "all-in-sx"])
def test_the_chain_hessian_is_the_same_with_its_products_in_mx_or_in_sx(monkeypatch, limit):
    """chain.STRAIGHT_LINE_LIMIT moves each stage's S^T H S between the straight-line SX sum and
    the MX product: either way the (partial) Hessian is CasADi's AD of the whole node."""
    monkeypatch.setattr(chain, "STRAIGHT_LINE_LIMIT", limit)
    model = KinematicsModel(load_robot(ROBOTS / "two_tubes.yaml"), 1, 4, compiled=False)
    ocp = TranscribedOcp(model, 2, VolumeMeasure.FTL_DEVIATION, False, True)
    reference = sx_blocks(ocp._node_function(), ocp.node_rows()["stability"])
    chained = bound(chain_blocks(ocp, "test_limit"), model.params)
    rng = np.random.default_rng(6)
    args, mu = node_point(ocp, rng), rng.standard_normal(reference.values.size1_out(1))
    for ours, theirs in ((chained.hessian, reference.hessian),
                         (chained.partial_hessian, reference.partial_hessian)):
        a, b = (np.array(ca.densify(f(*args, 0.7, mu))) for f in (ours, theirs))
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max()
