"""Reach mode (``TerminalMode.CONSTRAINT``): the target as a constraint at t_m, started from the
inverse-kinematics solutions in turn. No ROS.

The target is a constraint at t_m (:func:`reach_bounds`, 1 % inside the tolerances), in an NLP of
its own (penalty-mode solves keep the NLP without these rows). Terminal configurations come from the
multi-start inverse kinematics (``ik.py``), searched lazily: first the follow-the-leader
configuration that reaches the target (position targets with a derived y_FTL), then the general
solutions nearest y(0). Each attempt starts IPOPT from y(t) interpolated linearly from y(0) to a
terminal configuration (among obstacles: the first of ``avoidance.start_path``'s candidates that keeps
the clearance), with the equilibria at the nodes (a feasible start), and is stopped after
REACH_ITERATION_LIMIT iterations; at most MAX_REACH_ATTEMPTS attempts, then one with y(t_m) fixed
to the first solution (:func:`fixed_terminal_plan`, where its margin allows), then the verified
straight-line motion to the first solution is the plan. A target no IK start
reaches (searched within IK_TIME_SHARE of the time limit) is UNREACHABLE, planned to the nearest
reachable pose. Without that pose (every IK start failed), or when no verified plan ends there (the
IK's configuration for it may be below the stability margin, and the motion to it may pass one
that is), the plan is the request in penalty mode (:func:`best_reachable`): the best verified plan
towards the target for its weights, with the stability guard. The time limit covers the whole
request.

Reference: a request with the FTL deviation (13), lambda2 > 0 and no y_FTL gets the
follow-the-leader configuration that reaches the target position, nearest y(0); without one (an
orientation target, or none found), the nearest FTL configuration of the first IK solution
(``nearest_follow_the_leader``). ``PlanResult.reference_controls`` holds the y_FTL used.

The functions here drive a :class:`~ctcr_planner.ocp.planner.Planner` through its steps
(``ik_search``, ``interpolated_start``, ``interpolated_plan``, ``run``).
"""

from __future__ import annotations

import dataclasses
import itertools
import time

import numpy as np

from ctcr_planner.model import KinematicsError
from ctcr_planner.model.ftl import nearest_follow_the_leader

from . import avoidance
from .ik import IkSearch, IkSolution, beyond_reach
from .nlp import TranscribedOcp
from .problem import OrientationMode, PlanProblem, TerminalMode, VolumeMeasure
from .result import PlanResult, PlanStatus, SolverState
from .solver import Budget, BuiltNlp
from .verification import tangent_error

# The reach constraint's radius and angle are this fraction inside the request's tolerances: the other
# terms of (17) press the tip onto the constraint's boundary, where IPOPT may leave it outside by its
# constraint tolerance and bound relaxation (~1e-6 relative), and the discretised model's tip differs
# from the exact BVP's by up to ~3e-6 m (4 RK4 steps per segment, Table 1 robot at full length,
# against scipy in test_reach): 1 % of a 1 mm tolerance covers both.
REACH_TIGHTENING = 1e-2
# Share of a request's time limit that reach mode's inverse-kinematics multi-start may use.
IK_TIME_SHARE = 0.3
# Reach mode: at most this many IPOPT solves per request (one per start), each stopped after this
# many iterations: from a feasible start the section 6 weights converge in 7-40 iterations
# (bench/reach.py), and a solve that has not converged by then rarely does within a time limit
# (among obstacles avoidance.ITERATION_LIMIT: going around one takes more).
MAX_REACH_ATTEMPTS = 3
REACH_ITERATION_LIMIT = 60
# Reach mode's IPOPT attempts stop this share of the time limit before it, so that the iteration
# in progress and the straight-line fallback (forward kinematics and verification at every node)
# end within the limit also on a loaded machine (bench/reach.py: up to 0.19 s over 3 s without).
FALLBACK_RESERVE = 0.1


def needs_reference(problem: PlanProblem) -> bool:
    """The FTL deviation (13) weighs in but the request gives no y_FTL: the planner derives it."""
    return (problem.volume_measure == VolumeMeasure.FTL_DEVIATION and problem.weights.lambda2 > 0
            and problem.reference_controls is None)


def reach_bounds(ocp: TranscribedOcp, problem: PlanProblem, lb: np.ndarray, ub: np.ndarray) -> None:
    """Bounds of the reach rows at t_m (CONSTRAINT mode): |r - r_tar| <= tol' as |r - r_tar|^2 <=
    tol'^2 (in the objective unit), and d3 . n_tar >= cos(tol_angle') or (q . q_tar)^2 >=
    cos^2(tol_angle' / 2), each tolerance tightened by REACH_TIGHTENING."""
    tightening = 1 - REACH_TIGHTENING
    radius = tightening * problem.position_tolerance / problem.length_unit
    ub[ocp.rows["terminal_position"]] = radius ** 2
    angle = tightening * problem.orientation_tolerance
    mode = OrientationMode(problem.orientation_mode)
    if mode == OrientationMode.TANGENT:
        lb[ocp.rows["terminal_tangent"]] = np.cos(angle)
    if mode == OrientationMode.FULL:
        lb[ocp.rows["terminal_quaternion"]] = np.cos(angle / 2) ** 2


def terminals_and_reference(planner, problem: PlanProblem, budget: Budget):
    """(terminal configurations, y_FTL): the lazily searched IK solutions of CONSTRAINT mode
    (module docstring) and the request's y_FTL or, when the FTL deviation needs one
    and the request gives none, the derived one (Reference). The IK may use up to
    IK_TIME_SHARE of the request's time limit."""
    deadline = time.monotonic() + IK_TIME_SHARE * budget.remaining()
    aligned, reference = [], problem.reference_controls
    if (needs_reference(problem) and problem.orientation_mode == OrientationMode.NONE
            and not beyond_reach(planner.robot, problem.target_position)):
        # An FTL configuration has N + 1 free controls: it can reach a position (N = 3),
        # generically not a position and an orientation.
        aligned = list(itertools.islice(planner.ik_search(problem, deadline, True), 1))
        reference = aligned[0].controls if aligned else None
    needs_general = problem.terminal_mode == TerminalMode.CONSTRAINT or reference is None
    search = planner.ik_search(problem, deadline, False) if needs_general else None
    if needs_reference(problem) and reference is None:
        aligned = list(itertools.islice(search, 1))
        source = aligned[0] if aligned else search.nearest
        reference = nearest_follow_the_leader(
            planner.robot, problem.initial_controls if source is None else source.controls)
    order = ((lambda solutions: avoidance.clear_first(planner, problem, solutions))
             if problem.obstacles else None)
    return Terminals(aligned, search, order), reference


def reach(planner, built: BuiltNlp, problem: PlanProblem, initial, state, terminals: "Terminals",
          callback, budget: Budget) -> PlanResult:
    """CONSTRAINT mode: solve from the motions towards the IK solutions in turn (after a given
    warm start), at most MAX_REACH_ATTEMPTS solves of at most REACH_ITERATION_LIMIT
    iterations; a target no IK start reaches is UNREACHABLE, planned to the nearest reachable
    pose. See the module docstring."""
    failures, first, timed_out = [], None, False
    for start in itertools.islice(itertools.chain([state] if state is not None else [],
                                                  terminals), MAX_REACH_ATTEMPTS):
        if isinstance(start, SolverState):
            start_point = start
        else:
            first = start if first is None else first
            start_point = attempt_start(planner, built, problem, initial, start.controls)
        result = planner.run(built, problem, start_point, callback, budget, attempt_limit(problem),
                             FALLBACK_RESERVE * budget.limit)
        if result.status in (PlanStatus.SUCCEEDED, PlanStatus.CANCELLED, PlanStatus.PREEMPTED):
            if failures:
                result.message += f"; after {len(failures)} failed start(s): " + "; ".join(failures)
            return result
        failures.append(result.message)
        if result.status == PlanStatus.TIME_LIMIT:
            timed_out = True
            break
    if first is None:
        return unreachable(planner, built, problem, initial, terminals.nearest, callback, budget)
    if not timed_out and keeps_margin(planner, problem, first):
        result = fixed_terminal_plan(planner, built, problem, initial, first.controls, callback,
                                     budget)
        if result.status in (PlanStatus.SUCCEEDED, PlanStatus.CANCELLED, PlanStatus.PREEMPTED):
            result.message = (f"optimal with y(t_m) fixed to the first IK solution, after "
                              f"{len(failures)} failed free-terminal start(s) ("
                              + "; ".join(failures) + f"): {result.message}")
            return result
        failures.append(f"with y(t_m) fixed: {result.message}")
    fallback = planner.interpolated_plan(built, problem, initial, first.controls)
    why = "no optimal plan (" + "; ".join(failures) + ")"
    fallback.message = (f"{why}: the plan is the verified straight-line motion in the joints to "
                        "the first IK solution, feasible but not optimal" if fallback.status.has_plan
                        else f"{why}, and the straight-line motion to the first IK solution fails "
                        f"verification: {fallback.message}")
    return fallback


def attempt_start(planner, built: BuiltNlp, problem: PlanProblem, initial, y_end) -> np.ndarray:
    """The primal start of an attempt towards the terminal controls ``y_end``: the interpolated
    motion, among obstacles the first of ``avoidance.start_path``'s candidates that keeps clear."""
    if problem.obstacles:
        return avoidance.start_path(planner, built, problem, initial, y_end)
    return planner.interpolated_start(built, problem, initial, y_end)


def attempt_limit(problem: PlanProblem) -> int:
    """The iteration limit of one reach-mode attempt (among obstacles going around takes more)."""
    return avoidance.ITERATION_LIMIT if problem.obstacles else REACH_ITERATION_LIMIT


def fixed_terminal_plan(planner, built: BuiltNlp, problem: PlanProblem, initial, terminal,
                        callback, budget: Budget) -> PlanResult:
    """The motion to the IK solution ``terminal`` optimised with y(t_m) fixed to it (bounds), from
    :func:`attempt_start` within :func:`attempt_limit` iterations. A pose target's terminal
    configurations are small islands in the joint space (as many conditions as controls): a free
    attempt's first steps can turn the tubes by radians, onto another island that misses the
    orientation, and IPOPT ends locally infeasible. With y(t_m) fixed, the NLP is well posed
    (the reach rows hold there by the IK) and the plan optimal among the motions ending there."""
    start_point = attempt_start(planner, built, problem, initial, terminal)
    return planner.run(built, problem, start_point, callback, budget, attempt_limit(problem),
                       FALLBACK_RESERVE * budget.limit, terminal_controls=terminal)


def keeps_margin(planner, problem: PlanProblem, solution: IkSolution) -> bool:
    """The IK solution's equilibrium has the stability margin that the NLP's margin rows demand
    at t_m (delta, with the stability guard on a robot that can snap; else any): otherwise an NLP
    with y(t_m) fixed there cannot end on that equilibrium."""
    if not (problem.stability_guard and planner.can_snap):
        return True
    try:
        backbone = planner.model.solve(solution.controls, beta0=solution.beta0)
    except KinematicsError:
        return False
    return backbone.stability_margin >= problem.stability_margin


def unreachable(planner, built: BuiltNlp, problem: PlanProblem, initial,
                nearest: IkSolution | None, callback, budget: Budget) -> PlanResult:
    """No IK start reaches the target (outside the workspace): plan to the nearest reachable pose
    in CONSTRAINT mode and report UNREACHABLE with its distance to the target; without that pose
    (every IK start failed), or if no verified plan ends there, the :func:`best_reachable` plan."""
    if nearest is None:
        return best_reachable(planner, problem, initial, callback, budget,
                              "every inverse-kinematics start failed")
    retarget = dataclasses.replace(problem, target_position=nearest.tip_position,
                                   target_tangent=nearest.tip_tangent,
                                   target_quaternion=nearest.tip_quaternion)
    reachable = dataclasses.replace(nearest, position_error=0.0, orientation_error=0.0)
    result = reach(planner, built, retarget, initial, None, Terminals([reachable], None), callback,
                   budget)
    if result.status in (PlanStatus.CANCELLED, PlanStatus.PREEMPTED):
        return result
    if not result.status.has_plan:
        return best_reachable(planner, problem, initial, callback, budget,
                              f"the plan to the nearest reachable tip found by the inverse "
                              f"kinematics, {1e3 * nearest.position_error:.3f} mm from r_tar, "
                              f"failed ({result.status.name}: {result.message})")
    result.tip_position_error = float(np.linalg.norm(result.final_tip_position
                                                     - problem.target_position))
    result.tip_tangent_error = tangent_error(problem, result.backbones[-1].tip_tangent)
    result.status = PlanStatus.UNREACHABLE
    result.message = (f"target out of reach: the nearest reachable tip "
                      f"{np.round(nearest.tip_position, 6).tolist()} m is "
                      f"{1e3 * nearest.position_error:.3f} mm from r_tar"
                      + (f" and {np.degrees(nearest.orientation_error):.3f} deg from its "
                         "orientation" if nearest.orientation_error > 0 else "")
                      + f"; the plan ends there ({result.message})")
    return result


def best_reachable(planner, problem: PlanProblem, initial, callback, budget: Budget,
                   why: str) -> PlanResult:
    """The request in penalty mode (M1 (10) instead of the reach rows) from the constant start
    y(t) = y(0), in the time left: the best verified plan towards the target for the request's
    weights, with the stability guard; UNREACHABLE where it ends outside the tolerances. ``why``
    (reach mode's plan was not possible) starts its message."""
    penalty = dataclasses.replace(problem, terminal_mode=TerminalMode.PENALTY)
    built = planner.built_nlp(penalty)
    start = planner.interpolated_start(built, penalty, initial, penalty.initial_controls)
    result = planner.run(built, penalty, start, callback, budget)
    result.message = f"{why}; the plan is the penalty-mode plan towards it: {result.message}"
    return result


class Terminals:
    """The terminal configurations of one request: the given ones (the aligned FTL solution),
    then those of a lazy IK search (which runs only as far as they are taken), reordered by
    ``order`` (among obstacles: the collision-free ones first); ``nearest`` is the search's
    nearest miss."""

    def __init__(self, given: list, search: IkSearch | None, order=None):
        self._given, self._search, self._order = given, search, order

    def __iter__(self):
        solutions = itertools.chain(self._given, self._search if self._search is not None else ())
        yield from (self._order(solutions) if self._order is not None else solutions)

    @property
    def nearest(self) -> IkSolution | None:
        return None if self._search is None else self._search.nearest
