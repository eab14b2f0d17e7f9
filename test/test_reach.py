"""Reach mode (issue 15): random reachable targets are reached within 1 mm (and 1 degree), checked
by an independent integrator (scipy, reference_bvp); unreachable ones get the nearest reachable
tip (a stable plan, also where the plan to the nearest pose fails: then the penalty-mode plan); the
IK, the derived y_FTL, the out-of-time fallback and the ``ik`` verb."""

import dataclasses
import itertools
import json

import numpy as np
import pytest

from ctcr_planner.model import FollowTheLeaderCurve, load_robot, shared_model
from ctcr_planner.model.ftl import check_follow_the_leader
from ctcr_planner.model.robot import sample_configurations, sample_points_beyond
from ctcr_planner.ocp import (OrientationMode, Planner, PlanProblem, PlanResult, PlanStatus,
                              TerminalMode, Weights)
from ctcr_planner.ocp import reach
from ctcr_planner.ocp.ik import angle_between, nearest_equivalent
from ctcr_planner.ocp.problem import NAVIGATION_DISTANCE_SMOOTHING
from reference_bvp import reference_solve

ROBOT = load_robot("config/robots/table1.yaml")
M = 6
PAPER_START = np.array([0.04, 0.06, 0.05, 0.5, 3.64, 3.84])
TOLERANCE, ANGLE_TOLERANCE = 1e-3, np.radians(1.0)
# A fixed sample of the whole joint space (bench/reach.py draws the same way): rotations in
# [-2 pi, 2 pi], a quarter of the lengths with one exposed length at 95-100 % of its maximum.
SAMPLE = sample_configurations(ROBOT, 14, np.random.default_rng(15))
STARTS = [PAPER_START, SAMPLE[0]]
TARGETS = SAMPLE[1:]


@pytest.fixture(scope="module")
def planner():
    return Planner(ROBOT, intervals=M, share_builds=True)


def reach_problem(start, y_target, mode=OrientationMode.NONE, **changes) -> PlanProblem:
    """planner_node's default request (reach mode, weights of 6.1) for the tip pose of y_target."""
    tip = shared_model(ROBOT, 1, 4).solve(y_target)
    unit = lambda v: v / np.linalg.norm(v)   # noqa: E731
    fields = dict(weights=Weights(400, 0, 50, 5), orientation_mode=mode,
                  target_tangent=unit(tip.tip_tangent), target_quaternion=unit(tip.tip_quaternion),
                  length_unit=0.1, position_tolerance=TOLERANCE,
                  orientation_tolerance=ANGLE_TOLERANCE, terminal_mode=TerminalMode.CONSTRAINT,
                  distance_smoothing=NAVIGATION_DISTANCE_SMOOTHING)
    fields = {"target_position": tip.tip_position, **fields, **changes}
    return PlanProblem(np.asarray(start, float), **fields)


def assert_reached_independently(result, problem):
    """The final controls put scipy's tip (a different integrator and formulation) within the
    tolerances of the target."""
    assert result.status == PlanStatus.SUCCEEDED, result.message
    assert result.iterations > 0 and "no optimal plan" not in result.message   # an optimum
    reference = reference_solve(ROBOT, result.controls[-1], 1e-9, 1e-11,
                                beta0_guess=result.backbones[-1].X[7 + ROBOT.n_tubes - 1:, 0])
    error = np.linalg.norm(reference["tip_position"] - problem.target_position)
    assert error <= TOLERANCE + 1e-6, (error, result.message)
    if problem.orientation_mode == OrientationMode.TANGENT:
        assert angle_between(reference["tip_R"][:, 2], problem.target_tangent) <= ANGLE_TOLERANCE + 1e-6
    assert np.all(result.controls[:, :ROBOT.n_tubes] >= 0)
    assert all(ROBOT.lengths_feasible(y[:ROBOT.n_tubes], tol=1e-8) for y in result.controls)
    np.testing.assert_allclose(result.controls[0], problem.initial_controls, atol=1e-12)


@pytest.mark.parametrize("start", range(len(STARTS)), ids=["paper_start", "random_start"])
@pytest.mark.parametrize("target", range(len(TARGETS)))
def test_every_sampled_reachable_position_target_is_reached(planner, start, target):
    problem = reach_problem(STARTS[start], TARGETS[target])
    assert_reached_independently(planner.solve(problem), problem)


@pytest.mark.parametrize("mode", [OrientationMode.TANGENT, OrientationMode.FULL])
@pytest.mark.parametrize("target", range(3))
def test_sampled_pose_targets_are_reached_in_position_and_orientation(planner, mode, target):
    problem = reach_problem(PAPER_START, TARGETS[target], mode)
    result = planner.solve(problem)
    assert_reached_independently(result, problem)
    if mode == OrientationMode.FULL:
        q = result.backbones[-1].tip_quaternion
        angle = 2 * np.arccos(min(1.0, abs(np.dot(q / np.linalg.norm(q), problem.target_quaternion))))
        assert angle <= ANGLE_TOLERANCE + 1e-6


def test_an_unreachable_target_gets_a_plan_to_the_nearest_reachable_tip(planner):
    problem = reach_problem(PAPER_START, PAPER_START, target_position=np.array([0.25, 0.0, 0.35]))
    result = planner.solve(problem)
    assert result.status == PlanStatus.UNREACHABLE, result.message
    assert "nearest reachable tip" in result.message
    np.testing.assert_allclose(result.final_tip_position, result.backbones[-1].tip_position, atol=1e-7)
    distance = np.linalg.norm(result.final_tip_position - problem.target_position)
    assert result.tip_position_error == pytest.approx(distance, rel=1e-9)
    # No sampled configuration's tip comes nearer (the sample is an independent search).
    model = shared_model(ROBOT, 1, 4)
    sampled = min(np.linalg.norm(model.solve(y).tip_position - problem.target_position)
                  for y in sample_configurations(ROBOT, 300, np.random.default_rng(1)))
    assert distance <= sampled + 1e-6


# Outside the workspace (tube 1 is 0.33 m long): first, one of bench/reach.py's outside targets
# (seed 0) whose nearest pose (found by the IK from the 6.1 start) has margin 0.031 < delta: at
# m = 10 reach mode's attempt there stops at its iteration limit and the straight-line motion is
# unstable (before: the answer was UNSTABLE; chaotic: the target rounded to 8 digits is planned to
# the nearest pose directly); then seeded random directions at 0.35-0.6 m from the base.
OUTSIDE = ([np.array([0.028693098641348738, -0.07714140001549652, 0.36193173997732386])]
           + list(sample_points_beyond(4, np.random.default_rng(7), 0.35, 0.6)))


@pytest.fixture(scope="module")
def planner_m10():
    return Planner(ROBOT, intervals=10, share_builds=True)


def assert_stable_unreachable(result, problem):
    """UNREACHABLE with a verified plan that keeps half the margin, its tip error that of its end."""
    assert result.status == PlanStatus.UNREACHABLE, result.message
    assert result.backbones is not None and len(result.backbones) == len(result.controls)
    assert result.stability_margin >= problem.stability_margin / 2, result.message
    np.testing.assert_allclose(result.final_tip_position, result.backbones[-1].tip_position, atol=1e-7)
    assert result.tip_position_error == pytest.approx(
        np.linalg.norm(result.final_tip_position - problem.target_position), rel=1e-9)
    np.testing.assert_allclose(result.controls[0], problem.initial_controls, atol=1e-12)


@pytest.mark.parametrize("target", range(len(OUTSIDE)))
def test_every_sampled_outside_target_gets_a_stable_plan_towards_it(planner_m10, target):
    problem = reach_problem(PAPER_START, PAPER_START, target_position=OUTSIDE[target])
    result = planner_m10.solve(problem)
    assert_stable_unreachable(result, problem)
    assert result.tip_position_error >= np.linalg.norm(OUTSIDE[target]) - ROBOT.max_lengths[0]


def test_a_nearest_pose_without_a_verified_plan_gets_the_penalty_mode_plan(planner, monkeypatch):
    """Reach mode's attempts towards the nearest pose fail (one iteration each) and the
    straight-line motion there is not verified: the answer is the penalty-mode plan, UNREACHABLE,
    not the failed motion's status."""
    monkeypatch.setattr(reach, "REACH_ITERATION_LIMIT", 1)
    monkeypatch.setattr(planner, "interpolated_plan", lambda *_: PlanResult(
        PlanStatus.UNSTABLE, "unstable plan: planted"))
    problem = reach_problem(PAPER_START, PAPER_START, target_position=np.array([0.25, 0.0, 0.35]))
    result = planner.solve(problem)
    assert_stable_unreachable(result, problem)
    assert "nearest reachable tip" in result.message and "UNSTABLE" in result.message
    assert "penalty-mode plan" in result.message and "planted" in result.message


def test_a_failed_straight_line_fallback_says_so(planner, monkeypatch):
    """Every attempt fails and the straight-line motion to the IK solution fails verification:
    its status and reason, never "verified ... feasible"."""
    monkeypatch.setattr(reach, "REACH_ITERATION_LIMIT", 1)
    monkeypatch.setattr(planner, "interpolated_plan", lambda *_: PlanResult(
        PlanStatus.UNSTABLE, "unstable plan: planted"))
    result = planner.solve(reach_problem(PAPER_START, TARGETS[0]))
    assert result.status == PlanStatus.UNSTABLE
    assert "fails verification: unstable plan: planted" in result.message
    assert "feasible" not in result.message


def test_without_any_ik_pose_the_answer_is_the_penalty_mode_plan(planner, monkeypatch):
    """Every IK start fails (no solution, no nearest pose): the request in penalty mode, whose
    plan ends a few millimetres off a reachable target with the 6.1 weights (UNREACHABLE)."""
    monkeypatch.setattr(planner, "ik_search", lambda *_: reach.Terminals([], None))
    problem = reach_problem(PAPER_START, TARGETS[1])
    result = planner.solve(problem)
    assert_stable_unreachable(result, problem)
    assert "every inverse-kinematics start failed" in result.message
    assert "penalty-mode plan" in result.message


def bench_target(index: int):
    """Target ``index`` of bench/reach.py's default sample (seed 0, after its one random start)."""
    rng = np.random.default_rng(0)
    sample_configurations(ROBOT, 1, rng)
    return sample_configurations(ROBOT, 60, rng)[index]


def test_a_pose_target_the_free_attempts_miss_gets_an_optimal_plan(planner_m10):
    """bench/reach.py's full target 7 from the 6.1 start, m = 10: every free-terminal attempt
    turns the tubes onto another island of configurations and ends locally infeasible (before:
    the straight-line motion, "no optimal plan"); the attempt with y(t_m) fixed converges."""
    problem = reach_problem(PAPER_START, bench_target(7), OrientationMode.FULL)
    assert_reached_independently(planner_m10.solve(problem), problem)


def fail_free_attempts(planner, monkeypatch) -> list:
    """Planner.run fails every reach-mode attempt whose terminal is free ("planted failure");
    returns the list of the fixed terminals it was given."""
    run, fixed = planner.run, []

    def failing(*args, terminal_controls=None, **kwargs):
        if terminal_controls is None:
            return PlanResult(PlanStatus.SOLVER_ERROR, "planted failure")
        fixed.append(terminal_controls)
        return run(*args, terminal_controls=terminal_controls, **kwargs)
    monkeypatch.setattr(planner, "run", failing)
    return fixed


def test_the_fixed_terminal_attempt_ends_at_the_ik_solution_and_improves_on_the_straight_line(
        planner, monkeypatch):
    """Free attempts made to fail: the plan is optimal with y(t_m) exactly the first IK solution
    (fixed by its bounds; IPOPT returns it to ~1e-10), verified, and its J below that of the
    straight-line motion there."""
    problem = reach_problem(PAPER_START, TARGETS[2], OrientationMode.TANGENT)
    first = next(iter(planner.ik_search(problem, np.inf, False)))   # reach mode's first
    fail_free_attempts(planner, monkeypatch)
    result = planner.solve(problem)
    assert_reached_independently(result, problem)
    assert "fixed to the first IK solution" in result.message and "planted failure" in result.message
    np.testing.assert_allclose(result.controls[-1], first.controls, rtol=0, atol=1e-9)
    built = planner.built_nlp(problem)
    straight = planner.interpolated_plan(built, dataclasses.replace(
        problem, reference_controls=result.reference_controls), planner.model.solve(PAPER_START),
        first.controls)
    assert result.objective < straight.objective - 1e-6


def test_ik_twins_of_a_pose_target_are_one_solution(planner):
    """Starts whose minimisers differ by the regularisation's pull (~1e-4) give one solution,
    not three attempts from the same island (bench/reach.py's full target 7)."""
    problem = reach_problem(PAPER_START, bench_target(7), OrientationMode.FULL)
    solutions = list(planner.ik_search(problem, np.inf, False))
    assert solutions
    for a, b in itertools.combinations(solutions, 2):
        assert np.max(np.abs(a.controls - b.controls)) >= 1e-3


def test_no_fixed_terminal_attempt_ends_where_the_margin_rows_cannot(planner):
    """The nearest pose the IK finds for OUTSIDE[0] has margin 0.031 < delta = 0.05: an NLP
    with y(t_m) fixed there is not tried; with delta below it, or without the guard, it is."""
    problem = reach_problem(PAPER_START, PAPER_START, target_position=OUTSIDE[0])
    search = planner.ik_search(problem, np.inf, False)
    assert not list(search)
    nearest = search.nearest
    margin = planner.model.solve(nearest.controls, beta0=nearest.beta0).stability_margin
    assert 0 < margin < problem.stability_margin
    assert not reach.keeps_margin(planner, problem, nearest)
    assert reach.keeps_margin(planner, dataclasses.replace(problem, stability_margin=margin / 2),
                              nearest)
    assert reach.keeps_margin(planner, dataclasses.replace(problem, stability_guard=False), nearest)


def test_ik_angles_are_the_equivalents_nearest_a_start_with_large_rotations(planner):
    start = PAPER_START + np.r_[0, 0, 0, 4 * np.pi, -6 * np.pi, 2 * np.pi]
    problem = reach_problem(start, TARGETS[2])
    solutions = planner.inverse_kinematics(problem)
    assert solutions and all(s.position_error <= TOLERANCE for s in solutions)
    for solution in solutions:
        assert np.all(np.abs(solution.controls[3:] - start[3:]) <= np.pi + 1e-12)
    assert [s.distance for s in solutions] == sorted(s.distance for s in solutions)
    np.testing.assert_allclose(nearest_equivalent([7.0, -7.0], [0.0, 0.0]),
                               [7.0 - 2 * np.pi, -7.0 + 2 * np.pi])


def test_the_derived_reference_is_the_ftl_configuration_that_reaches_the_target(planner):
    problem = reach_problem(PAPER_START, TARGETS[4])
    result = planner.solve(problem)
    assert result.status == PlanStatus.SUCCEEDED, result.message
    reference = result.reference_controls
    check_follow_the_leader(ROBOT, reference)
    l1 = float(np.sum(reference[:ROBOT.n_tubes]))
    tip = FollowTheLeaderCurve(ROBOT, reference).position(l1)
    assert np.linalg.norm(tip - problem.target_position) <= TOLERANCE


def test_a_request_out_of_time_gets_the_verified_straight_line_plan(planner):
    """No time for IPOPT: the plan is the motion to the first IK solution, verified, within 1 mm."""
    problem = reach_problem(PAPER_START, TARGETS[0])
    result = planner.solve(problem, time_limit=1e-3)
    assert result.status == PlanStatus.SUCCEEDED and result.iterations == 0
    assert "no optimal plan" in result.message and "time limit" in result.message
    assert result.tip_position_error <= TOLERANCE
    steps = np.diff(result.controls, axis=0)
    np.testing.assert_allclose(steps, np.tile(steps[:1], (M, 1)), atol=1e-12)   # linear in t


def test_penalty_mode_keeps_the_papers_soft_target(planner):
    """The paper's M1 (10): the same request in penalty mode ends off the target (6.1: ~6 mm),
    where the reach mode ends within the tolerance."""
    problem = reach_problem(PAPER_START, PAPER_START, target_position=np.array([-0.04, 0.0, 0.1]),
                            position_tolerance=0.01)
    soft = planner.solve(dataclasses.replace(problem, terminal_mode=TerminalMode.PENALTY))
    hard = planner.solve(problem)
    assert soft.status == hard.status == PlanStatus.SUCCEEDED
    assert soft.tip_position_error > 2e-3 and hard.tip_position_error <= 0.01


def test_ik_verb_prints_configurations_that_reach_the_target(cli):
    proc = cli("ik", "-0.04", "0", "0.1")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["reached"] and out["solutions"]
    model = shared_model(ROBOT, 1, 4)
    for solution in out["solutions"]:
        tip = model.solve(np.r_[solution["L"], solution["theta"]]).tip_position
        assert np.linalg.norm(tip - [-0.04, 0, 0.1]) <= TOLERANCE
    far = cli("ik", "0.3", "0", "0.4")
    assert far.returncode == 1 and not json.loads(far.stdout)["reached"]
    assert cli("ik", "0", "0", "0.1", "--start", "1").returncode == 1


def test_targets_in_a_row_through_ros_are_reached_by_plan_and_by_the_sim(ros):
    """planner_node with its shipped defaults (reach mode) and sim_node: sampled reachable
    target_poses one after another, each planned from where the robot stopped, end SUCCEEDED
    within 1 mm, and so does the simulated robot's tip_pose."""
    from ctcr_planner.msg import ExecutionStatus, PlanResult as PlanResultMsg
    from test_nodes import Graph, pose

    graph = Graph(ros)
    graph.wait_for_joint_state()
    model = shared_model(ROBOT, 1, 4)
    statuses, previous_end = graph.received["execution_status"], None
    for y in TARGETS[:5]:
        target = model.solve(y).tip_position
        seen = len(statuses)
        graph.publish("target_pose", pose(target))
        result = graph.next_result()
        assert result.status == PlanResultMsg.STATUS_SUCCEEDED, result.message
        assert result.tip_position_error <= TOLERANCE
        assert ros.spin_until(lambda: any(s.state == ExecutionStatus.STATE_SUCCEEDED
                                          for s in statuses[seen:])), "not executed"
        tip = graph.after_now("tip_pose").pose.position
        assert np.linalg.norm(np.array([tip.x, tip.y, tip.z]) - target) <= TOLERANCE
        start = np.concatenate([result.points[0].segment_lengths, result.points[0].rotations])
        if previous_end is not None:   # planned from where the robot stopped
            np.testing.assert_allclose(start, previous_end, atol=1e-6)
        previous_end = np.concatenate([result.points[-1].segment_lengths,
                                       result.points[-1].rotations])


def test_succeeded_is_never_reported_outside_the_tolerance(planner):
    """Penalty mode with lambda0 = 0 (no pull towards the target): the verified plan ends where
    J2 and J3 leave it, off the target, so it is UNREACHABLE whatever the weights (issue 19)."""
    problem = reach_problem(PAPER_START, TARGETS[3], terminal_mode=TerminalMode.PENALTY,
                            weights=Weights(0, 0, 50, 5))
    result = planner.solve(problem)
    assert result.status == PlanStatus.UNREACHABLE, result.message
    assert result.tip_position_error > TOLERANCE and "target not reached" in result.message
