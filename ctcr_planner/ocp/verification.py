"""Verification of a solved plan: forward kinematics at every node, the stability continuation
check, the terminal tolerances; the result's status and message. No ROS.

Verification: after IPOPT converges, the stand-alone forward kinematics ``model.solve`` is run at
every node from the NLP's state; if it fails or its backbone differs from the NLP's by more than
``verification_tolerance`` the result is SOLVER_ERROR, never a silent plan. A verified plan is
SUCCEEDED only if its tip ends within ``position_tolerance`` (and, in CONSTRAINT mode, within
``orientation_tolerance``), otherwise UNREACHABLE, whatever the weights.

Stability (issue 16; ``PlanProblem.stability_guard``, on by default): the margin rows det G(s_j) >=
delta of the NLP (``TranscribedOcp(stability_rows=True)``, left out for robots that cannot snap:
:func:`can_snap`) and node 0 pinned to the robot's equilibrium are set by the planner; here:

* the NLP nodes' own margins (from the NLP states, so an unstable node state is seen even where
  the FK would switch branches) must be >= delta / 2;
* continuation check (:meth:`PlanVerifier.continuation_check`): the interpolated controls are
  followed with ``continuation_substeps`` warm-started forward-kinematics steps per interval,
  halved where the branch is steep (``model.continuation.follow_many``: the same step of every
  interval in one call, an interval that halves or snaps finished alone, so the result
  is ``follow``'s per interval); they must converge, stay on
  the stable branch (no snap, also where the next node's equilibrium is unique), keep margin >=
  delta / 2 and arrive at the next node's state (within ``continuation_tolerance``).

Failing that, the result is UNSTABLE. Without the guard the check still runs with threshold 0 (a
plan that leaves the stable branch is never SUCCEEDED). ``PlanResult.stability_margin`` is the
minimum over the nodes and steps.

Batched: the node margins and the NLP backbone positions are one mapped call each over the m + 1
nodes, the forward kinematics at the nodes one mapped Newton call (``KinematicsModel.solve_each``;
the search for a stable equilibrium only where it fails); each node's numbers are those of the
per-node calls, bit for bit (bench/verification.py measures the difference in CPU).

Obstacles (issue 21): a plan is checked against the whole scene at the nodes and between them
(``collision.motion_clearance``, independent of the NLP's rows); a clearance below min(clearance,
the start's clearance) / 2 anywhere makes it COLLISION (``PlanResult.collisions`` lists where, for
the planner's refinement). A solve that fails in a scene whose last iterate comes that close to
an obstacle at a node is COLLISION too. ``PlanResult.min_clearance`` is the smallest clearance.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ctcr_planner.model import KinematicsError, KinematicsModel, Robot
from ctcr_planner.model.compiled import MappedCall
from ctcr_planner.model.continuation import follow_many
from ctcr_planner.model.equations import directors

from .collision import backbone_clearance, motion_clearance
from .ik import angle_between, orientation_error
from .problem import OrientationMode, PlanProblem, TerminalMode
from .result import PlanResult, PlanStatus
from .solver import PlannerOptions


class PlanVerifier:
    """Classifies a solved plan of one model (module docstring): ``classify(result, states,
    return_status, stop_status, problem, limit, iteration_limit) -> result`` with its status,
    message, stability margin and verified backbones. ``backbone_positions(X, y)``: the CasADi
    Function of the backbone positions r (3 x n_samples) of one NLP node state;
    :meth:`node_positions` and :meth:`node_margins` evaluate it, and the margin, at every node."""

    def __init__(self, model: KinematicsModel, options: PlannerOptions):
        self.model, self.options = model, options
        Xs, ys = ca.SX.sym("X", model.nx, model.n_nodes), ca.SX.sym("y", 2 * model.robot.n_tubes)
        self.backbone_positions = ca.Function(
            "backbone_positions", [Xs, ys], [model.backbone_expressions(Xs, ys)["r"]])
        self._jacobi_dets = ca.Function(
            "jacobi_dets", [Xs, ys], [model.jacobi_determinant_expressions(Xs, ys)])
        self._node_positions = MappedCall(self.backbone_positions, {})
        self._node_dets = MappedCall(self._jacobi_dets, {})

    def classify(self, result: PlanResult, states: list, return_status: str, stop_status,
                 problem: PlanProblem, limit: float, iteration_limit=None) -> PlanResult:
        """Status and message of a solve that ended with IPOPT's ``return_status`` (and the
        monitor's ``stop_status``: time ``limit`` [s], ``iteration_limit``, the caller), after the
        stability and verification checks of the module docstring."""
        if return_status == "User_Requested_Stop" and stop_status is not None:
            result.status = stop_status
            result.message = {PlanStatus.TIME_LIMIT: f"time limit of {limit:g} s reached; controls are "
                                                     "the last iterate, not a verified plan",
                              PlanStatus.CANCELLED: "stopped on request (cancelled)",
                              PlanStatus.SOLVER_ERROR: f"iteration limit of {iteration_limit} "
                                                       "reached",
                              PlanStatus.PREEMPTED: "stopped on request (preempted)"}[stop_status]
            return result
        if return_status == "Maximum_WallTime_Exceeded":
            result.status, result.message = PlanStatus.TIME_LIMIT, "IPOPT max_wall_time reached"
            return result
        if return_status not in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
            result.status, result.message = PlanStatus.SOLVER_ERROR, f"IPOPT: {return_status}"
            if problem.obstacles:
                self._iterate_clearance(result, states, problem)
            return result
        threshold = problem.stability_margin / 2 if problem.stability_guard else 0.0
        margins = [float(v) for v in self.node_margins(result.controls, states)]
        result.stability_margin = min(margins)
        low = [k for k in range(1, len(margins)) if not margins[k] >= threshold]
        if low:
            k = low[0]
            result.status = PlanStatus.UNSTABLE
            result.message = (f"unstable plan: the NLP state at t_{k} = {result.times[k]:.3f} has "
                              f"stability margin {margins[k]:.4g} < {threshold:g} "
                              f"({len(low)} node(s); IPOPT: {return_status})")
            return result
        try:
            result.backbones = self.verified_backbones(result, states)
        except KinematicsError as exc:
            result.status, result.message = PlanStatus.SOLVER_ERROR, f"verification failed: {exc}"
            return result
        failure, step_margin = self.continuation_check(result, threshold)
        result.stability_margin = min(result.stability_margin, step_margin)
        if failure:
            result.status = PlanStatus.UNSTABLE
            result.message = f"unstable plan: {failure} (IPOPT: {return_status})"
            return result
        result.min_clearance = np.inf
        if problem.obstacles:
            failure = self.clearance_check(result, problem)
            if failure:
                result.status, result.message = failure
                result.message += f" (IPOPT: {return_status})"
                return result
        miss = terminal_miss(problem, result)
        if miss:
            result.status = PlanStatus.UNREACHABLE
            result.message = (f"target not reached: {miss}; this is the best reachable plan for "
                              f"these weights (IPOPT: {return_status})")
        else:
            result.status, result.message = PlanStatus.SUCCEEDED, f"IPOPT: {return_status}"
        return result

    def continuation_check(self, result: PlanResult, threshold: float) -> tuple[str, float]:
        """Follow the piecewise-linear controls between the nodes with warm-started forward
        kinematics, ``continuation_substeps`` steps per interval (module docstring).
        Returns (why it fails or '', the minimum margin of the steps)."""
        lowest, Y, backbones, t = np.inf, result.controls, result.backbones, result.times
        try:   # follow_many runs the first-try steps of every interval at once
            intervals = follow_many(self.model, backbones[:-1], Y[1:],
                                    steps=self.options.continuation_substeps)
        except KinematicsError as exc:
            return f"continuation did not converge ({exc})", lowest
        for k in range(len(Y) - 1):
            try:
                followed = next(intervals)
            except KinematicsError as exc:
                return f"continuation from t_{k} did not converge ({exc})", lowest
            lowest = min(lowest, followed.lowest_margin)
            start, span = t[k], t[k + 1] - t[k]
            if followed.snaps:
                snap = followed.snaps[0]
                return (f"continuation step at t = {start + snap.fraction * span:.3f} leaves the "
                        f"stable branch (it ends at margin {snap.before.stability_margin:.3g}): "
                        f"the robot would snap, its tip by {snap.tip_jump:.3g} m"), lowest
            low = [j for j, margin in enumerate(followed.margins) if not margin >= threshold]
            if low:
                return (f"continuation step at t = {start + followed.fractions[low[0]] * span:.3f} "
                        f"has stability margin {followed.margins[low[0]]:.4g} < {threshold:g}"), lowest
            backbone = followed.backbone
            jump = float(np.abs(backbone.r - backbones[k + 1].r).max())
            if not jump <= self.options.continuation_tolerance:
                return (f"the continuation from t_{k} arrives {jump:.3g} m from the NLP state at "
                        f"t_{k + 1} (another branch: the robot would snap)"), lowest
        return "", lowest

    def clearance_check(self, result: PlanResult, problem: PlanProblem):
        """The motion's clearance (module docstring, Obstacles): sets ``min_clearance`` and
        ``collisions``; returns (status, message) of a failure, else None."""
        start = backbone_clearance(self.model.robot, problem.obstacles, result.backbones[0]).value
        threshold = min(problem.clearance, start) / 2
        try:
            lowest, result.collisions = motion_clearance(
                self.model, problem.obstacles, result.times, result.controls, result.backbones,
                threshold)
        except KinematicsError as exc:
            return PlanStatus.SOLVER_ERROR, f"clearance check: forward kinematics failed ({exc})"
        result.min_clearance = lowest.value
        if not result.collisions:
            return None
        return PlanStatus.COLLISION, (
            f"no collision-free plan: the closest clearance is {1e3 * lowest.value:.3f} mm (obstacle "
            f"{lowest.obstacle}, t = {lowest.t:.3f}, s = {lowest.s:.4f} m), below "
            f"{1e3 * threshold:.3f} mm at {len(result.collisions)} checked configuration(s)")

    def _iterate_clearance(self, result: PlanResult, states: list, problem: PlanProblem) -> None:
        """A failed solve in a scene: COLLISION if the last iterate's nodes come within half the
        clearance of an obstacle (their forward kinematics from the NLP states)."""
        lowest = np.inf
        for y, Xk in zip(result.controls[1:], states[1:]):
            try:
                backbone = self.model.solve(y, X0=Xk)
            except KinematicsError:
                continue
            lowest = min(lowest, backbone_clearance(self.model.robot, problem.obstacles,
                                                    backbone).value)
        result.min_clearance = lowest
        if lowest < problem.clearance / 2:
            result.status = PlanStatus.COLLISION
            result.message = (f"no collision-free plan: {result.message}; the last iterate comes "
                              f"within {1e3 * lowest:.3f} mm of an obstacle")

    def verified_backbones(self, result: PlanResult, states: list) -> list:
        """Forward kinematics at every node from the NLP state; raises KinematicsError on mismatch."""
        positions, backbones = self.node_positions(result.controls, states), []
        for k, backbone in enumerate(self.model.solve_each(result.controls, states)):
            mismatch = float(np.abs(backbone.r - positions[k]).max())
            if not mismatch <= self.options.verification_tolerance:
                raise KinematicsError(
                    f"at t_{k} = {result.times[k]:.3f} the NLP backbone is {mismatch:.3g} m from the "
                    f"forward-kinematics equilibrium (tolerance {self.options.verification_tolerance:g} m)")
            backbones.append(backbone)
        return backbones

    def node_margins(self, controls, states) -> np.ndarray:
        """The stability margin min_s det G(s) of every node's NLP state (m+1): ``controls``
        (m+1 x 2N) and ``states`` (m+1 arrays nx x n_nodes), in one mapped call."""
        return _at_nodes(self._node_dets, controls, states).min(axis=1)

    def node_positions(self, controls, states) -> np.ndarray:
        """:attr:`backbone_positions` of every node's NLP state (m+1 x n_samples x 3; [m]),
        in one mapped call (arguments as :meth:`node_margins`)."""
        return _at_nodes(self._node_positions, controls, states).reshape(len(states), -1, 3).copy()


def _at_nodes(call: MappedCall, controls, states) -> np.ndarray:
    """A mapped (X, y) Function at every node in one call: row k its output at node k."""
    X = np.concatenate([np.ravel(Xk, order="F") for Xk in states])
    return call(len(states), X, np.ravel(controls))


def can_snap(robot: Robot) -> bool:
    """False only where the closed form proves a single (stable) equilibrium for every control
    within the length limits: one tube, or two tubes with c l_2,max^2 <= pi^2/4, c = kappa_1
    kappa_2 K11_1 K11_2 / (K11_1 + K11_2) (1/K33_1 + 1/K33_2) (model/stability.py, issue 16; exposed
    overlap l_2 = L_2 <= max_length_2). N >= 3: True (no closed form)."""
    n = robot.n_tubes
    if n == 1:
        return False
    if n >= 3:
        return True
    t1, t2 = robot.tubes
    kappa = [float(np.hypot(*t.precurvature[:2])) for t in (t1, t2)]
    c = (kappa[0] * kappa[1] * t1.K11 * t2.K11 / (t1.K11 + t2.K11) * (1 / t1.K33 + 1 / t2.K33))
    return bool(c * robot.max_lengths[1] ** 2 > np.pi ** 2 / 4)


def terminal_miss(problem: PlanProblem, result: PlanResult) -> str:
    """Why the plan's end misses the target ('' if it does not): the tip position beyond
    position_tolerance, and in CONSTRAINT mode the orientation beyond orientation_tolerance."""
    misses = []
    if not result.tip_position_error <= problem.position_tolerance:
        misses.append(f"the tip ends {1e3 * result.tip_position_error:.3f} mm from r_tar "
                      f"(tolerance {1e3 * problem.position_tolerance:.3f} mm)")
    if problem.terminal_mode == TerminalMode.CONSTRAINT:
        angle = orientation_error(problem.orientation_mode, result.backbones[-1],
                                  problem.target_tangent, problem.target_quaternion)
        if not angle <= problem.orientation_tolerance:
            misses.append(f"the tip orientation is {np.degrees(angle):.3f} deg off (tolerance "
                          f"{np.degrees(problem.orientation_tolerance):.3f} deg)")
    return " and ".join(misses)


def tangent_error(problem: PlanProblem, tip_tangent) -> float:
    """Angle [rad] between d3(y(1), l_1) and the targeted tangent (0 without one)."""
    mode = OrientationMode(problem.orientation_mode)
    if mode == OrientationMode.TANGENT:
        return angle_between(tip_tangent, problem.target_tangent)
    if mode == OrientationMode.FULL:
        return angle_between(tip_tangent, np.asarray(directors(problem.target_quaternion)[2]).ravel())
    if problem.path_tangents is not None:
        return angle_between(tip_tangent, np.atleast_2d(problem.path_tangents)[-1])
    return 0.0
