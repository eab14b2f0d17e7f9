"""A planning request: the data of the optimal control problem (17), in SI, and its validation.

:class:`PlanProblem` is a plain dataclass (numbers and numpy arrays only) so that a ROS node can
fill it from a ``PlanRequest`` message field by field. Everything is SI (m, rad) except
``length_unit``: the length [m] in which the objective (10)-(15) is *evaluated*, so that weights
and reported objective values can refer to the paper's unit of 0.1 m (paper-notes, note 10).

:func:`validate_problem` checks a problem against a robot before any solve and raises
:class:`InvalidProblem` with a message naming the offending field.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from ctcr_planner.model.ftl import check_follow_the_leader
from ctcr_planner.model.scene import Scene

from .grid import resample_directions

UNIT_VECTOR_TOLERANCE = 1e-6
PAPER_DISTANCE_SMOOTHING = 1e-4       # PlanProblem.distance_smoothing: section 6.1 as published
NAVIGATION_DISTANCE_SMOOTHING = 1e-2  # planner_node's default: robust from any start
DEFAULT_STABILITY_MARGIN = 0.05       # PlanProblem.stability_margin delta (bench/stability.py)
DEFAULT_CLEARANCE = 1e-3              # PlanProblem.clearance [m] from the robot's surface
MAX_MESH_CLEARANCE = 6e-3             # [m] clearance + outer tube radius with mesh obstacles
                                      # (the grids of ocp/clearance.py reach 10 mm beyond a mesh)


class InvalidProblem(ValueError):
    """A request that cannot be solved as stated (rejected before any solve)."""


class OrientationMode(enum.IntEnum):
    """What of the tip orientation the final-time penalty M1 targets (values as in PlanRequest.msg)."""

    NONE = 0      # position only, eq. (10) with lambda = 0
    TANGENT = 1   # tip tangent d3 towards target_tangent, eq. (11)
    FULL = 2      # full tip quaternion target_quaternion, eq. (10)


class TerminalMode(enum.IntEnum):
    """How the final-time target enters (17) (values as in PlanRequest.msg, shifted by one there:
    0 means "the node's parameter")."""

    PENALTY = 0      # the paper's M1 (10)/(11), weighted by lambda0
    CONSTRAINT = 1   # reach: |r(1) - r_tar| <= position_tolerance (and the orientation angle <=
                     # orientation_tolerance) as constraints, M1 stays in the objective


class VolumeMeasure(enum.IntEnum):
    """Working-volume measure J2 (values as in PlanRequest.msg)."""

    FTL_DEVIATION = 0   # eqs. (13)-(14)
    SWEPT_AREA = 1      # eq. (15)


@dataclass
class Weights:
    """Weights of J = lambda0 M1 + lambda1 J1 + lambda2 J2 + lambda3 J3 (eq. 17) and the lambda of (10)-(12)."""

    lambda0: float = 0.0
    lambda1: float = 0.0
    lambda2: float = 0.0
    lambda3: float = 0.0
    orientation: float = 0.0   # the paper's lambda: orientation versus position in M1 and J1


@dataclass
class PlanProblem:
    """One instance of the optimal control problem (17) for a given robot, SI units.

    initial_controls: y(0) = [L_1..L_N, theta_1..theta_N] (eq. 8).
    target_position: r_tar of M1 (10)/(11).
    orientation_mode / target_tangent / target_quaternion: the orientation part of M1; the
        quaternion is (q1, q2, q3, q4), q4 scalar.
    path_positions: r_path(t) of J1 (12), shape (P, 3), P >= 1 points evenly spaced in pseudo-time
        over [0, 1] (P = 1: a fixed point); interpolated linearly to the time nodes. None: no J1.
    path_tangents: n_path(t) of J1, unit vectors, shape (P', 3), likewise; None: no tangent term.
    volume_measure / reference_controls: J2 (13)-(15); y_FTL of (13) (for FTL_DEVIATION it must be
        a follow-the-leader configuration, relative angles 0 or pi). None with lambda2 > 0: the
        planner derives y_FTL from the terminal configuration (``Planner`` docstring, Reference).
    cone_axis / cone_half_angle: path constraint (16), the tip tangent stays within the half angle
        [rad] of the unit axis at every time node; cone_half_angle = 0: no constraint.
    length_unit: length [m] in which the objective is evaluated (weights and reported J refer to it).
    position_tolerance: tip position error [m] at t = 1 above which a converged plan is reported as
        UNREACHABLE (best reachable plan); in CONSTRAINT mode also the radius of the reach constraint.
    terminal_mode: PENALTY (the paper's M1) or CONSTRAINT (reach the target within the tolerances).
    orientation_tolerance: [rad] the tip-tangent (TANGENT) or rotation (FULL) angle allowed at t = 1
        in CONSTRAINT mode, and the angle above which a plan is UNREACHABLE there.
    distance_smoothing: eps of the FTL distance of (13), smoothed as sqrt(d^2 + eps^2) - eps (note
        12), in length_unit; the bias is at most eps * l_1 per node. PAPER_DISTANCE_SMOOTHING =
        1e-4 (the default) reproduces section 6.1: it moves J2 by 0.2 % against 1e-5 (1e-3: by
        2 %). Smaller eps make the Hessian stiff near the base, where the distance vanishes for
        every configuration; from starts far from the reference that stiffness makes IPOPT
        oscillate: 10 % of random reach requests need a fallback with 1e-4, 1 % with 1e-2
        (bench/reach.py), so planner_node uses NAVIGATION_DISTANCE_SMOOTHING = 1e-2.
    stability_guard / stability_margin: the elastic-stability guard of issue 16 (``Planner``
        docstring, Stability): rows det G(s_j) >= stability_margin (delta, in (0, 1), dimensionless)
        at every node t_1..t_m, node 0 pinned to the robot's actual equilibrium, and the post-solve
        continuation check with margin >= delta / 2. Off: the paper's NLP, unchanged.
    initial_beta0: beta(0) (N-1 twist moments [N m]) of the robot's actual equilibrium at y(0),
        to pick its branch where several exist (e.g. the sim's state); None: the stable
        equilibrium the forward kinematics finds from beta(0) = 0.
    obstacles / clearance: the scene (``model.scene.Scene``, or a list of obstacles) and the
        clearance [m] the robot's surface keeps from every obstacle at every time node and
        backbone point (issue 21, ``Planner`` docstring, Obstacles); None or empty: no obstacles.
    """

    initial_controls: np.ndarray
    target_position: np.ndarray
    weights: Weights = field(default_factory=Weights)
    orientation_mode: OrientationMode = OrientationMode.NONE
    target_tangent: np.ndarray | None = None
    target_quaternion: np.ndarray | None = None
    path_positions: np.ndarray | None = None
    path_tangents: np.ndarray | None = None
    volume_measure: VolumeMeasure = VolumeMeasure.FTL_DEVIATION
    reference_controls: np.ndarray | None = None
    cone_axis: np.ndarray | None = None
    cone_half_angle: float = 0.0
    length_unit: float = 1.0
    position_tolerance: float = 1e-3
    terminal_mode: TerminalMode = TerminalMode.PENALTY
    orientation_tolerance: float = float(np.radians(1.0))
    distance_smoothing: float = PAPER_DISTANCE_SMOOTHING
    stability_guard: bool = True
    stability_margin: float = DEFAULT_STABILITY_MARGIN
    initial_beta0: np.ndarray | None = None
    obstacles: Scene | None = None
    clearance: float = DEFAULT_CLEARANCE
    request_id: str = ""


def _vector(name: str, value, size: int | None, rows: bool = False) -> np.ndarray:
    """``value`` as a finite float array of length ``size`` (or shape (P, size) if ``rows``)."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidProblem(f"{name}: not numeric ({exc})") from exc
    if rows:
        if array.ndim == 1 and size is not None and array.size == size:
            array = array.reshape(1, size)
        if array.ndim != 2 or array.shape[1] != size:
            raise InvalidProblem(f"{name}: expected shape (P, {size}), got {array.shape}")
        if array.shape[0] == 0:
            raise InvalidProblem(f"{name}: empty (at least one point is needed)")
    elif array.shape != (size,):
        raise InvalidProblem(f"{name}: expected {size} numbers, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise InvalidProblem(f"{name}: contains NaN or inf: {array.tolist()}")
    return array


def _unit_rows(name: str, rows: np.ndarray) -> None:
    norms = np.linalg.norm(rows, axis=-1)
    if np.any(np.abs(norms - 1.0) > UNIT_VECTOR_TOLERANCE):
        raise InvalidProblem(f"{name}: must be unit vectors, norms are {np.round(norms, 9).tolist()}")


def _scalar(name: str, value, positive: bool = False) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError) as exc:
        raise InvalidProblem(f"{name}: not a number ({value!r})") from exc
    if not np.isfinite(number):
        raise InvalidProblem(f"{name}: must be finite, got {number}")
    if number < 0 or (positive and number == 0):
        raise InvalidProblem(f"{name}: must be {'> 0' if positive else '>= 0'}, got {number}")
    return number


def check_controls(name: str, robot, controls) -> np.ndarray:
    """Controls y = [L, theta] of the right size, finite, with lengths inside bounds (9)."""
    n = robot.n_tubes
    y = _vector(name, controls, 2 * n)
    if not robot.lengths_feasible(y[:n], tol=1e-12):
        A, ub = robot.length_bounds()
        raise InvalidProblem(
            f"{name}: segment lengths L = {y[:n].tolist()} m violate the length bounds (9): "
            f"need L_k >= 0 and l_k = sum_(i>=k) L_i <= {ub[n:].tolist()} m, "
            f"got l = {(A[n:] @ y[:n]).tolist()} m")
    return y


def check_intervals(intervals) -> int:
    """m, the number of pseudo-time intervals: an integer >= 1 (raises :class:`InvalidProblem`)."""
    if isinstance(intervals, bool) or not isinstance(intervals, (int, np.integer)) or intervals < 1:
        raise InvalidProblem(f"m (number of time intervals) must be an integer >= 1, got {intervals!r}")
    return int(intervals)


def _enum(name: str, kind: type[enum.IntEnum], value) -> enum.IntEnum:
    try:
        return kind(value)
    except (TypeError, ValueError) as exc:
        choices = ", ".join(f"{member.value} ({member.name})" for member in kind)
        raise InvalidProblem(f"{name}: {value!r} is not one of {choices}") from exc


def validate_problem(problem: PlanProblem, robot, intervals: int) -> PlanProblem:
    """Check every field of ``problem`` for ``robot`` and ``intervals`` = m time intervals.

    Returns a copy with arrays normalised to float numpy arrays; raises :class:`InvalidProblem`.
    """
    intervals = check_intervals(intervals)
    if not isinstance(problem, PlanProblem):
        raise InvalidProblem(f"expected a PlanProblem, got {type(problem).__name__}")
    w = problem.weights
    if not isinstance(w, Weights):
        raise InvalidProblem(f"weights: expected a Weights, got {type(w).__name__}")
    weights = Weights(*(_scalar(f"weights.{name}", getattr(w, name))
                        for name in ("lambda0", "lambda1", "lambda2", "lambda3", "orientation")))
    mode = _enum("orientation_mode", OrientationMode, problem.orientation_mode)
    measure = _enum("volume_measure", VolumeMeasure, problem.volume_measure)
    orientation_tolerance = _scalar("orientation_tolerance", problem.orientation_tolerance,
                                    positive=True)
    if orientation_tolerance >= np.pi:
        raise InvalidProblem(f"orientation_tolerance must be < pi, got {orientation_tolerance}")
    checked = dict(
        initial_controls=check_controls("initial_controls", robot, problem.initial_controls),
        target_position=_vector("target_position", problem.target_position, 3),
        weights=weights, orientation_mode=mode, volume_measure=measure,
        length_unit=_scalar("length_unit", problem.length_unit, positive=True),
        position_tolerance=_scalar("position_tolerance", problem.position_tolerance, positive=True),
        cone_half_angle=_scalar("cone_half_angle", problem.cone_half_angle),
        terminal_mode=_enum("terminal_mode", TerminalMode, problem.terminal_mode),
        orientation_tolerance=orientation_tolerance,
        distance_smoothing=_scalar("distance_smoothing", problem.distance_smoothing, positive=True),
        stability_guard=bool(problem.stability_guard),
        stability_margin=_scalar("stability_margin", problem.stability_margin, positive=True),
        request_id=str(problem.request_id))
    checked["obstacles"], checked["clearance"] = _scene(problem.obstacles, problem.clearance, robot)
    if checked["stability_margin"] >= 1:
        raise InvalidProblem(f"stability_margin must be < 1 (det G = 1 for uncoupled tubes), "
                             f"got {checked['stability_margin']}")
    if problem.initial_beta0 is not None:
        checked["initial_beta0"] = _vector("initial_beta0", problem.initial_beta0, robot.n_tubes - 1)
    if mode == OrientationMode.TANGENT:
        checked["target_tangent"] = _required_unit("target_tangent", problem.target_tangent, 3)
    if mode == OrientationMode.FULL:
        checked["target_quaternion"] = _required_unit("target_quaternion", problem.target_quaternion, 4)
    for name in ("path_positions", "path_tangents"):
        if getattr(problem, name) is not None:
            checked[name] = _vector(name, getattr(problem, name), 3, rows=True)
    if checked.get("path_tangents") is not None:
        _unit_rows("path_tangents", checked["path_tangents"])
        try:   # n_path at the time nodes, as the NLP parameters take it (Planner._parameters)
            resample_directions(checked["path_tangents"], intervals)
        except ValueError as exc:
            raise InvalidProblem(f"path_tangents: {exc}") from exc
    if checked.get("path_tangents") is not None and checked.get("path_positions") is None:
        raise InvalidProblem("path_tangents need path_positions (J1, eq. 12, tracks both)")
    if weights.lambda1 > 0 and checked.get("path_positions") is None:
        raise InvalidProblem("lambda1 > 0 needs path_positions (the path r_path of J1, eq. 12)")
    if problem.reference_controls is not None:
        checked["reference_controls"] = check_controls("reference_controls", robot,
                                                       problem.reference_controls)
        if measure == VolumeMeasure.FTL_DEVIATION:
            _check_reference(robot, checked["reference_controls"])
    if checked["cone_half_angle"] > 0:
        if checked["cone_half_angle"] >= np.pi:
            raise InvalidProblem(f"cone_half_angle must be < pi, got {checked['cone_half_angle']}")
        checked["cone_axis"] = _required_unit("cone_axis", problem.cone_axis, 3)
    return PlanProblem(**checked)


def _scene(obstacles, clearance, robot) -> tuple[Scene, float]:
    """The request's Scene (a Scene or a list of obstacles, validated) and its clearance."""
    try:
        scene = obstacles if isinstance(obstacles, Scene) else Scene(obstacles or ())
    except (TypeError, ValueError) as exc:
        raise InvalidProblem(f"obstacles: {exc}") from exc
    clearance = _scalar("clearance", clearance)
    reach = clearance + float(robot.outer_radii.max())
    if scene.meshes and reach > MAX_MESH_CLEARANCE:
        raise InvalidProblem(f"clearance: with mesh obstacles clearance + outer tube radius must be "
                             f"<= {1e3 * MAX_MESH_CLEARANCE:g} mm, got {1e3 * reach:g} mm")
    return scene, clearance


def _check_reference(robot, reference: np.ndarray) -> None:
    """y_FTL, an NLP parameter of (13), must be a follow-the-leader configuration: the closed-form
    curve of ``FollowTheLeaderCurve`` holds only there (relative angles 0 or pi, notes item 5)."""
    try:
        check_follow_the_leader(robot, reference)
    except ValueError as exc:
        raise InvalidProblem(f"reference_controls: {exc}") from exc


def _required_unit(name: str, value, size: int) -> np.ndarray:
    if value is None:
        raise InvalidProblem(f"{name}: required by the chosen mode but missing")
    vector = _vector(name, value, size)
    _unit_rows(name, vector)
    return vector
