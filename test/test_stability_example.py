"""The shipped snapping example config/examples/high_curvature_turn.yaml (issue 16): unguarded,
the plan passes an unstable state (and the simulated robot executing it snaps); guarded, it
SUCCEEDS with every node and every continuation step at margin >= delta, and the simulator
executes it without a snap. Stability is checked independently of the planner: a finite-element
Hessian at every node, and a continuation of its own between the nodes."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid
from scipy.spatial.transform import Rotation
from std_msgs.msg import Header

from ctcr_planner.__main__ import main as cli
from ctcr_planner.msg import ExecutionStatus
from ctcr_planner.nodes.plan_messages import trajectory_message
from ctcr_planner.ocp import Planner, PlanStatus
from ctcr_planner.ocp.examples import find_example, load_example
from fe_energy import FiniteElementEnergy
from reference_bvp import reference_solve
from test_sim_stability import HighCurvatureSim

# The module's fixtures (one guarded and one unguarded solve) are shared: one worker runs them all.
pytestmark = pytest.mark.xdist_group("stability_example")

EXAMPLE = find_example("high_curvature_turn")
DELTA = 0.05


@pytest.fixture(scope="module")
def example():
    return load_example(EXAMPLE)


@pytest.fixture(scope="module")
def planner(example):
    return Planner(example.robot, example.intervals)


@pytest.fixture(scope="module")
def guarded(planner, example):
    return planner.solve(example.problem)


@pytest.fixture(scope="module")
def unguarded(planner):
    return planner.solve(load_example(EXAMPLE, ["stability_guard=false"]).problem)


def test_the_target_is_the_pose_of_the_target_controls(example, planner):
    """target_controls_tip / _orientation: the pose of [0.05 m, 0.12 m, 0, pi + 1] (scipy; the
    model's beta(0) only as its shooting guess)."""
    y = np.array([0.05, 0.12, 0.0, np.pi + 1.0])
    reference = reference_solve(example.robot, y,
                                beta0_guess=planner.model.beta0(planner.model.solve(y)))
    # the planner's discretisation (4 RK4 steps per segment) is 4e-5 m off at this curvature
    np.testing.assert_allclose(example.problem.target_position, reference["tip_position"], atol=1e-4)
    q = Rotation.from_matrix(reference["tip_R"]).as_quat()     # (x, y, z, w) = (q1, q2, q3, q4)
    assert abs(np.dot(q, example.problem.target_quaternion)) == pytest.approx(1.0, abs=1e-6)
    assert example.problem.stability_guard and example.problem.stability_margin == DELTA


def fe_is_stable(robot, backbone) -> bool:
    """The finite-element energy's Hessian at the equilibrium next to ``backbone`` is positive
    definite (fe_energy.py; as in test_stability)."""
    fe = FiniteElementEnergy(robot, backbone.y, elements_per_metre=300.0)
    psi1 = backbone.y[2] - cumulative_trapezoid(backbone.beta.sum(axis=1) / robot.tubes[0].K33,
                                                backbone.s, initial=0)
    guess = fe.unknowns_from_relative(backbone.s, backbone.alpha, psi1)
    u = fe.equilibrium(guess)
    assert np.abs(u - guess).max() < 0.05     # the same equilibrium
    return bool(np.linalg.eigvalsh(fe.gradient_and_hessian(u)[1])[0] > 0)


def test_guarded_plan_succeeds_with_every_node_and_step_at_least_delta(guarded, example, planner):
    assert guarded.status == PlanStatus.SUCCEEDED, guarded.message
    assert guarded.tip_position_error <= example.problem.position_tolerance
    nodes = [b.stability_margin for b in guarded.backbones]
    assert min(nodes) >= DELTA and guarded.stability_margin >= DELTA
    assert all(fe_is_stable(example.robot, b) for b in guarded.backbones)
    # a continuation of our own: 20 warm-started steps per interval, none jumps, all >= delta
    model, steps = planner.model, 20
    for k in range(len(guarded.controls) - 1):
        backbone = guarded.backbones[k]
        for j in range(1, steps + 1):
            y = guarded.controls[k] + j / steps * (guarded.controls[k + 1] - guarded.controls[k])
            step = model.solve(y, X0=backbone.X)
            assert step.stability_margin >= DELTA, (k, j, step.stability_margin)
            assert np.abs(step.r - backbone.r).max() < 2e-3, (k, j)   # mm per step: no snap
            backbone = step
        assert np.abs(backbone.r - guarded.backbones[k + 1].r).max() < 1e-6
    # the route: tube 2 turned the other way round, 2 pi - 2 rad, the relative rotation falling
    relative = guarded.controls[:, 3] - guarded.controls[:, 2]
    assert np.all(np.diff(relative) < 0)
    assert relative[0] - relative[-1] == pytest.approx(2 * np.pi - 2, abs=0.02)


def test_unguarded_plan_passes_an_unstable_state(unguarded):
    """Without the guard the plan turns the short way, through the snapping band, and one of its
    nodes sits on an unstable equilibrium: UNSTABLE, never SUCCEEDED."""
    assert unguarded.status == PlanStatus.UNSTABLE, unguarded.message
    assert unguarded.stability_margin < 0 and "stability margin" in unguarded.message
    relative = unguarded.controls[:, 3] - unguarded.controls[:, 2]
    assert relative[-1] - relative[0] == pytest.approx(2.0, abs=0.02)   # the short way


def execute(ros, example, result) -> tuple[HighCurvatureSim, ExecutionStatus]:
    sim = HighCurvatureSim(ros, start=example.problem.initial_controls)
    trajectory = trajectory_message(result, Header(frame_id="ctcr_base"), 2, duration=2.0)
    return sim, sim.send(trajectory)


def test_the_sim_executes_the_guarded_plan_without_a_snap(ros, example, guarded):
    sim, final = execute(ros, example, guarded)
    assert final.state == ExecutionStatus.STATE_SUCCEEDED, final.message
    assert final.snap_count == 0 and final.snap_tip_jump == 0.0
    assert min(s.stability_margin for s in sim.statuses) >= DELTA
    assert np.linalg.norm(sim.tip() - example.problem.target_position) \
        <= example.problem.position_tolerance


def test_the_sim_snaps_executing_the_unguarded_plan(ros, example, unguarded):
    """The unguarded controls, executed anyway: the robot snaps (its tip jumps ~19 cm)."""
    _, final = execute(ros, example, unguarded)
    assert final.state == ExecutionStatus.STATE_SUCCEEDED, final.message   # joints arrived
    assert final.snap_count >= 1 and final.snap_tip_jump > 0.1, final.message


def test_the_plan_verb_runs_the_example_with_and_without_the_guard(capsys, unguarded):
    assert cli(["plan", "high_curvature_turn", "--set", "stability_guard=false", "--json"]) == 1
    summary = json.loads(capsys.readouterr().out)
    assert summary["status"] == "UNSTABLE" and summary["stability_margin"] < 0
    assert summary["objective"] == pytest.approx(unguarded.objective, rel=1e-9)
