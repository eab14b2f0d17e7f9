"""Inverse kinematics: terminal configurations y(1) whose tip reaches a target pose.

The planner's reach mode (``TerminalMode.CONSTRAINT``) starts its optimal control problem from a
motion that already ends at the target: y(t) interpolated from y(0) to an IK solution. This module
finds such solutions with the planner's own discretised model (so the NLP sees the same tip).

Formulation, one small NLP per start (single shooting, exact derivatives): unknowns y = [L, theta]
and beta(0); the natural conditions beta(l_1)(y, beta(0)) = 0 of (7) are equality constraints, the
length bounds (9) are bounds and linear rows, and the objective is

    (|r_tip - r_tar| / 1 mm)^2 + (phi / 1 deg)^2 + REGULARISATION |y - y_s|^2_u

with phi the tip-tangent or the full-orientation angle to the target (second order, as in (10) and
(11)) and y_s the start, |.|_u lengths in the objective's length unit, angles in rad. For a
reachable target the first two terms vanish at a solution; otherwise the minimiser is the nearest
reachable pose (in that metric), which is what UNREACHABLE reports.

Multi-start: the solution set of a position target is a 3-manifold in the 6-dimensional joint
space (N = 3), and a local solve from a poor start ends in a local minimum of the distance. The
starts are y(0) itself, then y(0) with every relative rotation theta_i - theta_1 offset by 0, pi/2,
pi, 3 pi/2, each turned about e3 so that its tip points at the target's azimuth (turning every
theta_i by delta turns the whole backbone by delta about e3, paper-notes item 1). Rotations are
periodic: every solution's angles are replaced by the equivalents nearest y(0). Solutions are
ranked by |y - y(0)|^2_u, which is J3 of the straight-line motion to them (the rate
regularisation of (17) with y(t) linear in t).
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ctcr_planner.model import KinematicsError, KinematicsModel
from ctcr_planner.model.equations import directors

from .objectives import orientation_cosines
from .problem import OrientationMode

POSITION_SCALE = 1e-3            # [m]: 1 mm of tip error weighs as ...
ANGLE_SCALE = np.radians(1.0)    # [rad]: ... 1 degree of orientation error
REGULARISATION = 1e-4            # weight of |y - y_s|^2 (selects, among solutions, one near y_s)
RELATIVE_OFFSETS = (0.0, 0.5 * np.pi, np.pi, 1.5 * np.pi)
FTL_OFFSETS = (0.0, np.pi)
# A target beyond tube 1's maximum length is out of reach whatever the configuration: only this
# many starts look for the nearest reachable tip (every start ends fully extended towards it).
OUT_OF_REACH_STARTS = 3
IK_IPOPT_OPTIONS = {"tol": 1e-10, "acceptable_tol": 1e-8, "max_iter": 60, "print_level": 0,
                    "sb": "yes", "mu_strategy": "adaptive", "linear_solver": "mumps"}


@dataclass
class IkSolution:
    """One terminal configuration: controls y (2N), beta(0) (N-1), its tip pose, errors to the
    target (position [m], orientation [rad]; 0 without an orientation target) and ``distance``
    = |y - y(0)|^2_u, the J3 of the straight-line motion from y(0)."""

    controls: np.ndarray
    beta0: np.ndarray
    tip_position: np.ndarray
    tip_tangent: np.ndarray
    tip_quaternion: np.ndarray
    position_error: float
    orientation_error: float
    distance: float

    def reaches(self, position_tolerance: float, orientation_tolerance: float) -> bool:
        return (self.position_error <= position_tolerance
                and self.orientation_error <= orientation_tolerance)


def nearest_equivalent(angles, reference) -> np.ndarray:
    """The angles + 2 pi k nearest ``reference`` (elementwise): the same tube rotations."""
    angles, reference = np.asarray(angles, float), np.asarray(reference, float)
    return reference + np.mod(angles - reference + np.pi, 2 * np.pi) - np.pi


class InverseKinematics:
    """Multi-start IK on ``model`` (take the planner's, so that both see the same tip).

    ``search(start, target_position, ...) -> IkSearch``: the lazy multi-start search
    (``Planner.inverse_kinematics`` lists its solutions). Not re-entrant (one IPOPT instance);
    ``Planner`` keeps one per planner.
    """

    def __init__(self, model: KinematicsModel):
        self.model = model
        n = self.n_tubes = model.n_tubes
        nb = n - 1
        y, beta0 = ca.SX.sym("y", 2 * n), ca.SX.sym("beta0", nb)
        p = ca.SX.sym("p", 3 + 3 + 4 + 2 + 2 * n + 1)
        target, tangent, quaternion = p[0:3], p[3:6], p[6:10]
        tangent_weight, quaternion_weight = p[10], p[11]
        reference, unit = p[12:12 + 2 * n], p[12 + 2 * n]
        nodes = model.sweep_expressions(y, beta0)
        tip, q = nodes[0:3, -1], nodes[3:7, -1]
        d3 = directors(q)[2]
        tangent_cosine, half_rotation_cosine2 = orientation_cosines(q, d3, tangent, quaternion)
        f = (ca.sumsqr((tip - target) / POSITION_SCALE)
             + tangent_weight * 2 * (1 - tangent_cosine) / ANGLE_SCALE**2
             + quaternion_weight * 4 * (1 - half_rotation_cosine2) / ANGLE_SCALE**2
             + REGULARISATION * (ca.sumsqr((y[:n] - reference[:n]) / unit)
                                 + ca.sumsqr(y[n:] - reference[n:])))
        A = model.robot.length_bounds()[0][n:]
        g = ca.vertcat(nodes[7 + nb:, -1] / model.moment_scale, ca.mtimes(ca.DM(A), y[:n]),
                       y[n + 1:] - y[n])
        self._solver = ca.nlpsol("ik", "ipopt", {"x": ca.vertcat(y, beta0), "p": p, "f": f, "g": g},
                                 {"ipopt": IK_IPOPT_OPTIONS, "print_time": False})
        self._lbg = np.concatenate([np.zeros(nb), np.full(n + nb, -np.inf)])
        self._ubg = np.concatenate([np.zeros(nb), model.robot.max_lengths, np.full(nb, np.inf)])
        self._lbx = np.concatenate([np.zeros(n), np.full(n + nb, -np.inf)])

    # ---- public ----------------------------------------------------------------------------------

    def search(self, start, target_position, orientation_mode=OrientationMode.NONE,
               target_tangent=None, target_quaternion=None, position_tolerance: float = 1e-3,
               orientation_tolerance: float = np.radians(1.0), length_unit: float = 0.1,
               deadline: float = np.inf, follow_the_leader: bool = False) -> "IkSearch":
        """The lazy multi-start search for the target (:class:`IkSearch`). ``deadline``: a
        time.monotonic() after which no further start is tried (at least one always is).
        ``follow_the_leader``: only configurations whose relative rotations theta_i - theta_1 are
        multiples of pi (follow-the-leader configurations, notes item 5), one start per
        combination, the combination nearest y(0)'s first."""
        mode = OrientationMode(orientation_mode)
        target = _Target(np.asarray(target_position, float), mode,
                         None if target_tangent is None else np.asarray(target_tangent, float),
                         None if target_quaternion is None else np.asarray(target_quaternion, float),
                         float(position_tolerance), float(orientation_tolerance))
        return IkSearch(self, np.asarray(start, float), target, float(length_unit), deadline,
                        follow_the_leader)

    # ---- steps -----------------------------------------------------------------------------------

    def starts(self, start: np.ndarray, target: np.ndarray, follow_the_leader: bool):
        """The start configurations: y(0) and y(0) with every relative-rotation offset of
        RELATIVE_OFFSETS, or (follow_the_leader) y(0) with its relative rotations set to each
        combination of 0 and pi, nearest first; each turned towards the target azimuth."""
        n = self.n_tubes
        if follow_the_leader:
            relative = start[n + 1:] - start[n]
            combinations = sorted(itertools.product(FTL_OFFSETS, repeat=n - 1), key=lambda c: float(
                np.sum(np.abs(nearest_equivalent(relative, np.asarray(c)) - np.asarray(c)))))
            guesses = [np.concatenate([start[:n + 1], start[n] + np.asarray(c)])
                       for c in combinations]
        else:
            guesses = [start] + [np.concatenate([start[:n + 1], start[n + 1:] + np.asarray(offsets)])
                                 for offsets in itertools.product(RELATIVE_OFFSETS, repeat=n - 1)]
        if beyond_reach(self.model.robot, target):
            guesses = guesses[:OUT_OF_REACH_STARTS]
        for guess in guesses:
            yield self._towards_azimuth(guess, target)

    def _towards_azimuth(self, guess: np.ndarray, target: np.ndarray) -> np.ndarray:
        """``guess`` turned about e3 (every theta_i + delta) so that its tip points at the
        target's azimuth; unchanged when either lies on the axis or its equilibrium fails."""
        n = self.n_tubes
        try:
            tip = self.model.solve(guess).tip_position
        except KinematicsError:
            return guess
        if np.hypot(tip[0], tip[1]) < 1e-9 or np.hypot(target[0], target[1]) < 1e-9:
            return guess
        turned = guess.copy()
        turned[n:] += np.arctan2(target[1], target[0]) - np.arctan2(tip[1], tip[0])
        return turned

    def local_solve(self, guess: np.ndarray, start: np.ndarray, target: "_Target", unit: float,
                    fix_relative: bool) -> IkSolution | None:
        """One IPOPT solve from ``guess`` (its relative rotations fixed if ``fix_relative``),
        checked by forward kinematics; None if that fails or the lengths leave bounds (9)."""
        n = self.n_tubes
        p = np.concatenate([target.parameters(), guess, [unit]])
        x0 = np.concatenate([guess, np.zeros(n - 1)])
        lbg, ubg = self._lbg.copy(), self._ubg.copy()
        if fix_relative:
            lbg[-(n - 1):] = ubg[-(n - 1):] = guess[n + 1:] - guess[n]
        answer = self._solver(x0=x0, p=p, lbx=self._lbx, lbg=lbg, ubg=ubg)
        x = np.asarray(answer["x"]).ravel()
        y, beta0 = x[:2 * n].copy(), x[2 * n:]
        y[:n] = self._inside_length_bounds(y[:n])
        y[n:] = nearest_equivalent(y[n:], start[n:])
        try:
            backbone = self.model.solve(y, beta0=beta0)
        except KinematicsError:
            return None
        distance = float(np.sum(((y[:n] - start[:n]) / unit) ** 2) + np.sum((y[n:] - start[n:]) ** 2))
        return IkSolution(y, backbone.X[7 + n - 1:, 0].copy(), backbone.tip_position,
                          backbone.tip_tangent, backbone.tip_quaternion,
                          float(np.linalg.norm(backbone.tip_position - target.position)),
                          orientation_error(target.mode, backbone, target.tangent, target.quaternion),
                          distance)


    def _inside_length_bounds(self, L: np.ndarray) -> np.ndarray:
        """L projected into the bounds (9) that IPOPT relaxes by ~1e-8 relative: L >= 0, then
        scaled down until every exposed length l_k <= its maximum."""
        L = np.maximum(L, 0.0)
        n, (A, ub) = self.n_tubes, self.model.robot.length_bounds()
        exposed = A[n:] @ L
        return L * min(1.0, float(np.min(ub[n:] / np.maximum(exposed, 1e-300))))


@dataclass(frozen=True)
class _Target:
    """The target pose of a search and its tolerances (SI)."""

    position: np.ndarray
    mode: OrientationMode
    tangent: np.ndarray | None
    quaternion: np.ndarray | None
    position_tolerance: float
    orientation_tolerance: float

    def parameters(self) -> np.ndarray:
        """The target part of the IK NLP's parameters: r_tar, n_tar, q_tar and the two weights."""
        tangent = self.mode == OrientationMode.TANGENT
        full = self.mode == OrientationMode.FULL
        return np.concatenate([self.position, self.tangent if tangent else np.zeros(3),
                               self.quaternion if full else np.zeros(4), [float(tangent), float(full)]])


class IkSearch:
    """A lazy multi-start search (:meth:`InverseKinematics.search`). Iterating it runs the starts
    in order and yields each new solution that reaches the target within the tolerances;
    ``nearest`` is the closest miss seen so far (None if none), the nearest reachable pose once
    the iteration is exhausted without a reaching solution."""

    def __init__(self, ik: InverseKinematics, start, target: _Target, unit: float, deadline: float,
                 follow_the_leader: bool):
        self.nearest: IkSolution | None = None
        self._iterator = self._run(ik, start, target, unit, deadline, follow_the_leader)

    def __iter__(self):
        return self._iterator

    def _run(self, ik, start, target, unit, deadline, follow_the_leader):
        found = []
        for guess in ik.starts(start, target.position, follow_the_leader):
            solution = ik.local_solve(guess, start, target, unit, follow_the_leader)
            if solution is None:
                pass
            elif solution.reaches(target.position_tolerance, target.orientation_tolerance):
                if not any(_same(solution, other) for other in found):
                    found.append(solution)
                    yield solution
            elif self.nearest is None or _error(solution) < _error(self.nearest):
                self.nearest = solution
            if time.monotonic() > deadline:
                return


def beyond_reach(robot, target) -> bool:
    """True if no configuration reaches ``target``: the tip is at most the backbone's length
    l_1 <= max_length_1 from the base."""
    return bool(np.linalg.norm(target) > robot.max_lengths[0])


def orientation_error(mode, backbone, target_tangent, target_quaternion) -> float:
    """The tip's angle [rad] from an orientation target: the tangent's (TANGENT), the rotation's
    (FULL, 2 arccos |q . q_tar|), 0 for NONE."""
    mode = OrientationMode(mode)
    if mode == OrientationMode.TANGENT:
        return angle_between(backbone.tip_tangent, target_tangent)
    if mode == OrientationMode.FULL:
        q = backbone.tip_quaternion / np.linalg.norm(backbone.tip_quaternion)
        cos_half = min(1.0, abs(float(np.dot(q, target_quaternion))))
        return 2 * float(np.arccos(cos_half))
    return 0.0


def angle_between(a, b) -> float:
    """The angle [rad] between two 3-vectors (atan2 form: accurate near 0 and pi)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.arctan2(np.linalg.norm(np.cross(a, b)), np.dot(a, b)))


def _error(solution: IkSolution) -> float:
    """The IK objective's measure of a miss: position in mm and orientation in degrees."""
    return (solution.position_error / POSITION_SCALE) ** 2 + (solution.orientation_error
                                                               / ANGLE_SCALE) ** 2


def _same(a: IkSolution, b: IkSolution) -> bool:
    """Two solutions are the same configuration (to 1e-3 in lengths [m] and angles [rad]): the
    regularisation pulls each start's minimiser of a pose target by ~1e-4 towards that start,
    and reach mode's attempts from such twins fail alike (bench/reach.py: full-pose p95 1.40 ->
    1.22 s, tangent 1.60 -> 1.20 s)."""
    return bool(np.max(np.abs(a.controls - b.controls)) < 1e-3)
