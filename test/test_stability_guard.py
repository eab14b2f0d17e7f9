"""The planner's elastic-stability guard (issue 16) on the snapping high-curvature robot and the
Table 1 example 6.1: margin rows, node 0 pinned, the post-solve continuation check, UNSTABLE."""

import dataclasses

import numpy as np
import pytest

from ctcr_planner.model import load_robot
from ctcr_planner.ocp import Planner, PlanProblem, PlanResult, PlanStatus, Weights
from ctcr_planner.ocp.examples import EXAMPLES_DIR, load_example
from ctcr_planner.ocp.verification import can_snap
from ctcr_planner.model.robot import Robot

ROBOT = load_robot("config/robots/high_curvature.yaml")
DELTA = 0.05


@pytest.fixture(scope="module")
def planner():
    return Planner(ROBOT, intervals=10)


def turning_request(planner, overlap, turn, guard, delta=DELTA):
    """Turn tube 2 from a relative rotation pi - turn towards the tip of pi + turn (the snapping
    band is around pi for overlaps > 0.0795 m), at a fixed tube 1 extension of 0.05 m."""
    y0 = np.array([0.05, overlap, 0.0, np.pi - turn])
    target = planner.model.solve(np.array([0.05, overlap, 0.0, np.pi + turn])).tip_position
    return PlanProblem(initial_controls=y0, target_position=target,
                       weights=Weights(lambda0=100.0, lambda3=1.0), length_unit=0.1,
                       position_tolerance=2e-3, stability_guard=guard, stability_margin=delta)


def followed_margins(planner, result, steps=8):
    """Independent of the planner's check: margins of every node and of ``steps`` warm-started FK
    steps per interval, and the largest jump where a step arrives at a node."""
    margins, jumps = [b.stability_margin for b in result.backbones], []
    for k in range(len(result.controls) - 1):
        X = result.backbones[k].X
        for j in range(1, steps + 1):
            b = planner.model.solve(result.controls[k] + j / steps * (result.controls[k + 1]
                                                                      - result.controls[k]), X0=X)
            margins.append(b.stability_margin)
            X = b.X
        jumps.append(float(np.abs(b.r - result.backbones[k + 1].r).max()))
    return np.array(margins), max(jumps)


@pytest.mark.parametrize("delta", [DELTA, 0.3])   # 0.3: above the start's margin 0.153, binding
def test_unguarded_plan_passes_an_unstable_state_the_guarded_one_does_not(planner, delta):
    unguarded = planner.solve(turning_request(planner, 0.12, 0.7, guard=False))
    assert unguarded.status == PlanStatus.UNSTABLE, unguarded.message
    assert unguarded.stability_margin < 0 and "margin" in unguarded.message
    guarded = planner.solve(turning_request(planner, 0.12, 0.7, guard=True, delta=delta))
    # penalty mode: the guarded optimum ends 5-8 mm off the target across the band, the best
    # stable plan it finds (UNREACHABLE is the contract, not a plan that snaps)
    assert guarded.status == PlanStatus.UNREACHABLE, guarded.message
    margins, jump = followed_margins(planner, guarded)
    assert jump <= 1e-6
    nodes = np.array([b.stability_margin for b in guarded.backbones])
    assert nodes[0] >= 0.15 and nodes[1:].min() >= delta * (1 - 1e-6)   # node 0 is given
    assert margins.min() >= min(delta / 2, nodes[0]) * (1 - 1e-6)     # every continuation step
    assert guarded.stability_margin >= min(delta / 2, nodes[0]) * (1 - 1e-6)
    # node 0 is the robot's stable equilibrium at y(0), pinned in the NLP
    start = planner.model.solve(guarded.controls[0])
    np.testing.assert_allclose(guarded.backbones[0].r, start.r, atol=1e-9)


def test_continuation_check_catches_a_snap_between_stable_nodes(planner):
    """Every NLP node is on a stable branch with margin >= delta (the rows hold), but between
    t_8 and t_9 the motion crosses the fold: warm-started FK arrives on another branch."""
    result = planner.solve(turning_request(planner, 0.11, 0.9, guard=True))
    assert result.status == PlanStatus.UNSTABLE, result.message
    assert "continuation" in result.message and "branch" in result.message
    assert result.stability_margin >= DELTA * (1 - 1e-6)   # the nodes are fine, the motion is not


def test_margin_default_and_validation(planner):
    problem = turning_request(planner, 0.12, 0.7, guard=True)
    assert PlanProblem(np.zeros(4), np.zeros(3)).stability_margin == DELTA
    for bad in (-0.05, 0.0, 1.0, float("nan")):
        result = planner.solve(dataclasses.replace(problem, stability_margin=bad))
        assert result.status == PlanStatus.INVALID_REQUEST and "stability_margin" in result.message


def test_guard_on_6_1_gives_the_same_objective():
    example = load_example(EXAMPLES_DIR / "6_1_ftl_deviation.yaml")
    planner = Planner(example.robot, intervals=10)
    off = planner.solve(dataclasses.replace(example.problem, stability_guard=False))
    on = planner.solve(dataclasses.replace(example.problem, stability_guard=True))
    assert off.status == on.status == PlanStatus.SUCCEEDED
    assert abs(on.objective - off.objective) <= 1e-6
    assert planner.built_nlp(example.problem).ocp.stability_rows   # 3 tubes: rows used
    assert 0.05 < on.stability_margin < 1 and abs(on.stability_margin - off.stability_margin) < 1e-6


def test_robots_that_cannot_snap_get_the_nlp_without_rows():
    assert can_snap(ROBOT) and can_snap(load_robot("config/robots/table1.yaml"))
    tubes = load_robot("config/robots/table1.yaml").tubes[:2]
    short = Robot(name="short", tubes=(tubes[0], dataclasses.replace(tubes[1], max_length=0.2)))
    assert not can_snap(short)   # c = 52 1/m^2: c 0.2^2 = 2.08 < pi^2 / 4
    planner = Planner(short, intervals=2)
    problem = PlanProblem(np.array([0.05, 0.1, 0.0, 0.0]), np.array([0.0, 0.0, 0.15]),
                          weights=Weights(lambda0=1.0))
    assert not planner.built_nlp(problem).ocp.stability_rows


def test_continuation_check_catches_a_snap_into_a_unique_equilibrium(planner):
    """Two nodes both stable with margin >= delta: on the branch of pi - 1 at pi + 0.52, and at
    pi + 0.71, beyond that branch's fold (pi + 0.7097 at 8, 0.709 at the planner's 4 RK4 steps),
    where the one equilibrium is the other branch. Following the controls between them arrives at
    the next node's state (it is the only one), but only after a snap in between: UNSTABLE."""
    model = planner.model
    here = model.solve([0.05, 0.12, 0.0, np.pi - 1.0])
    for x in np.linspace(-1.0, 0.52, 80):
        here = model.solve([0.05, 0.12, 0.0, np.pi + x], X0=here.X)
    there = model.solve([0.05, 0.12, 0.0, np.pi + 0.71])
    assert len(model.equilibria(there.y)) == 1 and min(here.stability_margin,
                                                       there.stability_margin) >= DELTA
    result = PlanResult(status=PlanStatus.SUCCEEDED, message="", times=np.array([0.0, 1.0]),
                        controls=np.array([here.y, there.y]), backbones=[here, there])
    failure, lowest = planner.verifier.continuation_check(result, DELTA / 2)
    assert "leaves the stable branch" in failure and "snap" in failure, failure
    assert 0 < lowest < DELTA / 2   # the branch's margin falls to its fold
