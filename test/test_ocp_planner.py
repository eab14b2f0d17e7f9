"""Planner: the section 6 examples' properties, verification, warm start, time limit, callback."""

import dataclasses

import numpy as np
import objective_reference as independent
import pytest
from test_kinematics import run_in_threads

from ctcr_planner.model import KinematicsError
from ctcr_planner.ocp import Planner, PlanStatus
from ctcr_planner.ocp.examples import EXAMPLES_DIR, load_example
from ctcr_planner.ocp.grid import resample_in_time
from ctcr_planner.ocp.result import PlanResult, SolverState

M = 5   # intervals: enough for the properties below, small for the test runtime


def example(name, *overrides):
    return load_example(EXAMPLES_DIR / name, [f"intervals={M}", *overrides])


def planner_robot():
    return example("6_1_ftl_deviation.yaml").robot


@pytest.fixture(scope="module")
def planner():
    return Planner(planner_robot(), intervals=M, share_builds=True)


def solve_sweep(planner, name, key, values):
    results, previous = [], None
    for value in values:
        result = planner.solve(example(name, f"{key}={value}").problem, warm_start=previous)
        assert result.status == PlanStatus.SUCCEEDED, result.message
        results.append(result)
        previous = result
    return results


@pytest.mark.parametrize("name, lambdas", [("6_1_ftl_deviation.yaml", [0, 50, 100, 200]),
                                           ("6_1_swept_area.yaml", [0, 5, 20])])
def test_tables_2_and_3_trends_J2_falls_and_J_rises_with_lambda2(planner, name, lambdas):
    results = solve_sweep(planner, name, "lambda2", lambdas)
    J2 = [r.J2 for r in results]
    J = [r.objective for r in results]
    assert all(a > b for a, b in zip(J2, J2[1:])), J2
    assert all(a < b for a, b in zip(J, J[1:])), J
    # lambda2 = 0: the controls are linear in t (section 6.1, Figure 2b)
    y = results[0].controls
    assert np.abs(y - (y[0] + np.outer(results[0].times, y[-1] - y[0]))).max() < 1e-6


def test_6_1_with_the_deviation_measure_the_robot_retracts_and_extends_again(planner):
    """Section 6.1: for lambda2 > 0 the robot reduces its length, then extends it in the end."""
    result = planner.solve(example("6_1_ftl_deviation.yaml", "lambda2=200").problem)
    l1 = result.controls[:, :3].sum(axis=1)
    turn = int(np.argmin(l1))
    assert 0 < turn < M and l1[-1] > l1[turn] + 1e-3


def test_optimum_satisfies_the_bvp_at_every_node(planner):
    result = planner.solve(example("6_1_ftl_deviation.yaml").problem)
    assert result.status == PlanStatus.SUCCEEDED, result.message
    assert len(result.backbones) == M + 1
    for y, backbone in zip(result.controls, result.backbones):
        cold = planner.model.solve(y)   # stand-alone forward kinematics from its own initial guess
        assert np.abs(cold.r - backbone.r).max() < 1e-8
    variables = planner.built_nlp(example("6_1_ftl_deviation.yaml").problem).ocp.variables
    for y, Xk in zip(result.controls, variables.unpack(result.solver_state.w)[2]):
        residual = np.asarray(planner.model.residual(Xk, y, planner.model.params))
        assert np.abs(residual).max() < 1e-9


def test_warm_start_reuses_the_built_solver_and_needs_fewer_iterations(planner):
    first = planner.solve(example("6_1_ftl_deviation.yaml", "lambda2=50").problem)
    builds = planner.build_count
    cold = planner.solve(example("6_1_ftl_deviation.yaml", "lambda2=100").problem)
    warm = planner.solve(example("6_1_ftl_deviation.yaml", "lambda2=100").problem, warm_start=first)
    assert planner.build_count == builds
    assert warm.status == cold.status == PlanStatus.SUCCEEDED, (warm.message, cold.message)
    assert warm.iterations < cold.iterations
    assert warm.objective == pytest.approx(cold.objective, rel=1e-6)


@pytest.mark.parametrize("name", ["6_1_ftl_deviation.yaml", "6_1_swept_area.yaml"])
def test_objective_terms_match_an_independent_evaluation_of_the_plan(planner, name):
    """J2 ((13)-(14) and (15)), J3 with its 1/m (m = 5), M1 and J = lambda0 M1 + lambda2 J2 +
    lambda3 J3 recomputed with numpy/scipy from the plan's controls and verified backbones
    (test/objective_reference.py), not from the NLP's expressions."""
    problem = example(name).problem
    result = planner.solve(problem)
    assert result.status == PlanStatus.SUCCEEDED, result.message
    unit, w = problem.length_unit, problem.weights
    if name == "6_1_ftl_deviation.yaml":
        J2 = independent.ftl_deviation(result, planner.robot, problem.reference_controls, unit,
                                       problem.distance_smoothing)
    else:
        J2 = independent.swept_area(result, unit)
        assert independent.swept_area_by_triangles(result, unit) == pytest.approx(J2, rel=1e-2)
    J3 = independent.rate_regularisation(result, unit)
    M1 = independent.position_penalty(result, problem.target_position, unit)
    assert (result.J2, result.J3, result.M1) == pytest.approx((J2, J3, M1), rel=1e-9)
    assert result.objective == pytest.approx(w.lambda0 * M1 + w.lambda2 * J2 + w.lambda3 * J3,
                                             rel=1e-9)
    assert M1 > 0 and J2 > 0 and J3 > 0   # every term shows


def test_one_built_solver_serves_any_ftl_reference():
    """y_FTL is an NLP parameter: new references re-use the built NLP and change J2 as (13) says."""
    fresh = Planner(planner_robot(), intervals=M, share_builds=True)
    references = {"paper": None, "rotated": "[0.9, 4.041592653589793, 4.041592653589793, 0.4, 0.6, 0.5]",
                  "longer": "[0.5, 3.641592653589793, 0.5, 0.9, 0.3, 0.4]"}
    results = {}
    for name, reference in references.items():
        problem = example("6_1_ftl_deviation.yaml", *([f"reference_controls={reference}"] if reference
                                                      else [])).problem
        results[name] = fresh.solve(problem)
        assert results[name].status == PlanStatus.SUCCEEDED, results[name].message
        assert results[name].J2 == pytest.approx(independent.ftl_deviation(
            results[name], fresh.robot, problem.reference_controls, problem.length_unit,
            problem.distance_smoothing), rel=1e-9)
    assert fresh.build_count == 1
    assert len({round(r.J2, 6) for r in results.values()}) == 3
    again = fresh.solve(example("6_1_ftl_deviation.yaml").problem)
    assert again.objective == pytest.approx(results["paper"].objective, rel=1e-12)
    assert fresh.build_count == 1


def test_planners_sharing_builds_share_the_transcription_and_solve_at_once_as_alone():
    """share_builds: one model and transcription per process, own IPOPT instances per Planner;
    two such Planners solving in two threads at once give the results of solving alone."""
    first, second = (Planner(planner_robot(), intervals=M, share_builds=True) for _ in range(2))
    problems = [example("6_1_ftl_deviation.yaml", f"lambda2={value}").problem for value in (20, 80)]
    built = [planner.built_nlp(problems[0]) for planner in (first, second)]
    assert first.model is second.model and built[0].ocp is built[1].ocp
    assert built[0].cold is not built[1].cold and built[0].monitor is not built[1].monitor
    unshared = Planner(planner_robot(), intervals=M)
    assert unshared.model is not first.model
    assert unshared.built_nlp(problems[0]).ocp is not built[0].ocp
    alone = [unshared.solve(problem) for problem in problems]
    together = [None, None]

    def solve(i):
        together[i] = (first, second)[i].solve(problems[i])
    run_in_threads(solve, count=2)
    for mine, reference in zip(together, alone):
        assert mine.status == PlanStatus.SUCCEEDED, mine.message
        assert mine.iterations == reference.iterations
        np.testing.assert_allclose(mine.controls, reference.controls, rtol=0, atol=1e-12)


def test_a_reference_that_is_not_follow_the_leader_is_an_invalid_request(planner):
    builds = planner.build_count
    result = planner.solve(example("6_1_ftl_deviation.yaml",
                                   "reference_controls=[0.5, 3.64, 3.84, 0.4, 0.6, 0.5]").problem)
    assert result.status == PlanStatus.INVALID_REQUEST and "follow-the-leader" in result.message
    assert planner.build_count == builds


TABLE_1_MAX_LENGTHS = np.array([0.33, 0.22, 0.11])   # m, the paper's Table 1


def test_a_target_out_of_reach_presses_the_plan_against_the_length_bounds(planner):
    """(9): r_tar 0.5 m up, beyond tube 1's 0.33 m. The best reachable plan (UNREACHABLE is the
    contract) ends with l_1 = max_length_1 and L_3 = 0, both bounds active, and no exposed length
    l_k = L_k + ... + L_N (summed here) beyond Table 1's at any node."""
    result = planner.solve(example("6_1_ftl_deviation.yaml", "target_position=[0, 0, 5]").problem)
    assert result.status == PlanStatus.UNREACHABLE, result.message
    segments = result.controls[:, :3]
    exposed = np.cumsum(segments[:, ::-1], axis=1)[:, ::-1]
    assert np.all(exposed <= TABLE_1_MAX_LENGTHS + 1e-9) and np.all(segments >= -1e-9)
    assert exposed[-1, 0] == pytest.approx(TABLE_1_MAX_LENGTHS[0], abs=1e-8)
    assert segments[-1, 2] == pytest.approx(0.0, abs=1e-8)


def test_time_limit_gives_time_limit_status(planner):
    result = planner.solve(example("6_1_ftl_deviation.yaml").problem, time_limit=1e-6)
    assert result.status == PlanStatus.TIME_LIMIT
    assert result.backbones is None


@pytest.mark.parametrize("answer, status", [(True, PlanStatus.CANCELLED),
                                            (PlanStatus.PREEMPTED, PlanStatus.PREEMPTED)])
def test_callback_reports_progress_and_can_stop_the_solve(planner, answer, status):
    seen = []

    def callback(progress):
        seen.append(progress)
        return answer if progress.iteration == 2 else None

    result = planner.solve(example("6_1_ftl_deviation.yaml").problem, callback=callback)
    assert result.status == status
    assert [p.iteration for p in seen] == [0, 1, 2]
    assert all(np.isfinite(p.objective) and p.constraint_violation >= 0 for p in seen)
    assert seen[0].constraint_violation < 1e-9   # the initial guess is the initial equilibrium


@pytest.mark.parametrize("failure", ["no convergence", "other equilibrium", "at t_1 only"])
def test_failed_verification_is_a_solver_error(planner, monkeypatch, failure):
    """The forward kinematics at the nodes (``solve_each`` with the NLP states as X0s) fails or
    disagrees; 'at t_1 only': it disagrees at the first interior node alone, by more than the
    verification tolerance and less than the continuation check's (the verification looks at every
    node)."""
    problem = example("6_1_ftl_deviation.yaml").problem
    options = planner.options
    offset = 5 * options.verification_tolerance
    assert offset < options.continuation_tolerance
    solve_each = planner.model.solve_each
    disagreed = []

    def failing_solve_each(Y, X0s=None):
        for y, backbone in zip(Y, solve_each(Y, X0s), strict=True):
            if failure == "no convergence":
                raise KinematicsError("no convergence")
            if failure == "at t_1 only" and (disagreed or np.allclose(
                    y, problem.initial_controls, rtol=0, atol=1e-9)):
                yield backbone   # t_0 (y(0), within IPOPT's bound relaxation) and every node after t_1
                continue
            disagreed.append(y)
            backbone.r = backbone.r + offset
            yield backbone

    monkeypatch.setattr(planner.model, "solve_each", failing_solve_each)
    result = planner.solve(problem)
    assert result.status == PlanStatus.SOLVER_ERROR and "verification" in result.message, \
        result.message
    assert result.backbones is None
    if failure == "at t_1 only":
        assert "at t_1 = 0.200" in result.message, result.message


def test_invalid_request_is_rejected_before_any_solve(planner):
    builds = planner.build_count
    result = planner.solve(example("6_1_ftl_deviation.yaml", "lambda2=-1").problem)
    assert result.status == PlanStatus.INVALID_REQUEST and "lambda2" in result.message
    result = planner.solve(example("6_1_ftl_deviation.yaml", "initial_controls=[0.5, 3.6, 3.8, 4, 0.6, 0.5]").problem)
    assert result.status == PlanStatus.INVALID_REQUEST and "length bounds" in result.message
    assert planner.build_count == builds and result.iterations == 0


@pytest.mark.parametrize("changes, words", [
    (dict(orientation_mode=7), "orientation_mode: 7 is not one of 0 (NONE), 1 (TANGENT), 2 (FULL)"),
    (dict(volume_measure=9), "volume_measure: 9 is not one of 0 (FTL_DEVIATION), 1 (SWEPT_AREA)"),
    (dict(volume_measure="swept"), "volume_measure: 'swept' is not one of"),
    (dict(length_unit="decimetre"), "length_unit: not a number"),
    (dict(length_unit=[0.1, 0.2]), "length_unit: not a number"),
    (dict(weights={"lambda0": 1.0}), "weights: expected a Weights"),
])
def test_solve_returns_invalid_request_and_never_raises(planner, changes, words):
    problem = dataclasses.replace(example("6_1_ftl_deviation.yaml").problem, request_id="r7", **changes)
    result = planner.solve(problem)
    assert result.status == PlanStatus.INVALID_REQUEST and words in result.message, result.message
    assert result.request_id == "r7"
    assert result.length_unit == (0.1 if "length_unit" not in changes else 1.0)   # 1 if unusable


def test_warm_start_of_another_size_is_an_invalid_request(planner):
    """Same key (m, measure) but another NLP size (a planner of another robot): rejected, not
    handed to IPOPT."""
    problem = example("6_1_ftl_deviation.yaml").problem
    key = planner.built_nlp(problem).key
    foreign = PlanResult(PlanStatus.SUCCEEDED, "", solver_state=SolverState(key, np.zeros(7), np.zeros(7),
                                                                             np.zeros(3)))
    result = planner.solve(problem, warm_start=foreign)
    assert result.status == PlanStatus.INVALID_REQUEST and "warm_start" in result.message


def test_opposite_consecutive_path_tangents_are_an_invalid_request():
    """n_path = +e3 then -e3 interpolates through 0 at the time node t = 1/2 (m = 2)."""
    base = example("6_2_straight_line.yaml").problem
    problem = dataclasses.replace(base, path_tangents=np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]))
    result = Planner(planner_robot(), intervals=2, share_builds=True).solve(problem)
    assert result.status == PlanStatus.INVALID_REQUEST
    assert "path_tangents" in result.message and "opposite" in result.message


def tip_angles(result, direction):
    return np.degrees(np.arccos(np.clip([b.tip_tangent @ direction for b in result.backbones], -1, 1)))


def test_6_2_tip_follows_the_line_and_keeps_its_tangent_more_so_for_larger_lambda(planner):
    results = solve_sweep(planner, "6_2_straight_line.yaml", "lambda", [0, 10])
    problem = example("6_2_straight_line.yaml").problem
    line = resample_in_time(problem.path_positions, M)
    n_tar = problem.path_tangents[0]
    for result in results:
        tips = np.array([b.tip_position for b in result.backbones])
        assert np.linalg.norm(tips - line, axis=1).max() < 0.01    # within 1 cm of a 7 cm line
        assert tip_angles(result, n_tar).max() < 5.0
    assert tip_angles(results[1], n_tar).max() < 0.5 * tip_angles(results[0], n_tar).max()


def test_6_3_tip_stays_at_the_target_while_the_tangent_turns_to_the_target_direction(planner):
    result = planner.solve(example("6_3_reorient.yaml").problem)
    assert result.status == PlanStatus.SUCCEEDED, result.message
    problem = example("6_3_reorient.yaml").problem
    tips = np.array([b.tip_position for b in result.backbones])
    assert np.linalg.norm(tips - problem.target_position, axis=1).max() < 0.006
    angles = tip_angles(result, np.array([0.0, 0.0, 1.0]))
    assert np.all(np.diff(angles) < 0), angles            # turns monotonically towards n_tar
    assert angles[0] > 10.0 and angles[-1] < 6.0          # from 10.6 deg to ~4 (paper: ~5 deg off)
    assert np.degrees(result.tip_tangent_error) == pytest.approx(angles[-1], abs=1e-6)


def test_tangent_cone_path_constraint_holds_at_every_node(planner):
    """(16): a 3 deg cone about the initial tangent stops 6.3's turn (unconstrained: ~6.5 deg)."""
    free = planner.solve(example("6_3_reorient.yaml").problem)
    coned = planner.solve(example("6_3_reorient.yaml",
                                  "cone={axis: initial_tangent, half_angle_deg: 3.0}").problem)
    assert coned.status == PlanStatus.SUCCEEDED, coned.message
    axis = coned.backbones[0].tip_tangent
    assert tip_angles(free, axis).max() > 5.0
    assert tip_angles(coned, axis).max() <= 3.0 + 1e-6
