"""Conversions between the planner's ROS messages and ctcr_planner.ocp (no node state here).

PlanRequest <-> :class:`~ctcr_planner.ocp.PlanProblem` (both directions: the planner node reads
requests, the main job writes them); ocp PlanResult -> PlanResult message and
JointTrajectory (joint convention of ctcr_planner.model.joints); SolveProgress -> PlanProgress.
ROS quaternions (x, y, z, w) are the paper's (q1, q2, q3, q4), q4 scalar.
"""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point, PoseStamped, Quaternion, Vector3
from nav_msgs.msg import Path
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from ctcr_planner.model.geometry import rotation_z_axis
from ctcr_planner.model.joints import controls_to_joints, joint_names
from ctcr_planner.msg import ControlPoint, PlanProgress, PlanRequest
from ctcr_planner.msg import PlanResult as PlanResultMsg
from ctcr_planner.ocp import (InvalidProblem, OrientationMode, PlanProblem, PlanResult, PlanStatus,
                              SolveProgress, TerminalMode, VolumeMeasure, Weights)
from ctcr_planner.ocp.grid import resample_directions, resample_in_time
from ctcr_planner.ocp.problem import DEFAULT_CLEARANCE, PAPER_DISTANCE_SMOOTHING

QUATERNION_NORM_TOLERANCE = 1e-3


def quaternion_array(name: str, q: Quaternion) -> np.ndarray:
    """(x, y, z, w) as a unit numpy vector; InvalidProblem if not finite or not of unit norm."""
    array = np.array([q.x, q.y, q.z, q.w], float)
    norm = np.linalg.norm(array)
    if not np.all(np.isfinite(array)) or abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise InvalidProblem(f"{name}: must be a finite unit quaternion, got {array.tolist()}")
    return array / norm


def z_axis(name: str, q: Quaternion) -> np.ndarray:
    """The z axis of the frame rotated by q (a tip tangent d3 target); InvalidProblem unless q is
    a finite unit quaternion."""
    return rotation_z_axis(*quaternion_array(name, q))


def position_array(point) -> np.ndarray:
    return np.array([point.x, point.y, point.z], float)


def path_positions(path: Path) -> np.ndarray:
    """Positions (P, 3) of the poses of a nav_msgs/Path."""
    return np.array([position_array(p.pose.position) for p in path.poses], float).reshape(-1, 3)


def path_tangents(path: Path) -> np.ndarray:
    """Tangents (P, 3) of a nav_msgs/Path: the z axes of its poses' orientations."""
    return np.array([z_axis(f"path pose {i} orientation", p.pose.orientation)
                     for i, p in enumerate(path.poses)], float).reshape(-1, 3)


def quaternion_with_z_axis(n) -> Quaternion:
    """The unit quaternion (x, y, z, w) of the shortest rotation taking e3 to the unit vector n
    (the inverse of :func:`z_axis` up to a rotation about n)."""
    x, y, z = (float(c) for c in n)
    if 1.0 + z < 1e-12:   # n = -e3: half a turn about e1
        return Quaternion(x=1.0, y=0.0, z=0.0, w=0.0)
    k = np.sqrt(2.0 + 2.0 * z)
    return Quaternion(x=-y / k, y=x / k, z=0.0, w=(1.0 + z) / k)


def _enum(kind, value, name: str):
    try:
        return kind(value)
    except ValueError as exc:
        raise InvalidProblem(f"{name}: unknown value {value} (allowed "
                             f"{[int(v) for v in kind]})") from exc


TERMINAL_MODES = {PlanRequest.TERMINAL_PENALTY: TerminalMode.PENALTY,
                  PlanRequest.TERMINAL_CONSTRAINT: TerminalMode.CONSTRAINT}


def _terminal_mode(value: int, default: TerminalMode) -> TerminalMode:
    """PlanRequest.terminal_mode as a TerminalMode (TERMINAL_DEFAULT: ``default``)."""
    if value == PlanRequest.TERMINAL_DEFAULT:
        return default
    if value not in TERMINAL_MODES:
        raise InvalidProblem(f"terminal_mode: unknown value {value} (allowed "
                             f"{[PlanRequest.TERMINAL_DEFAULT, *TERMINAL_MODES]})")
    return TERMINAL_MODES[value]


def problem_from_request(msg: PlanRequest, request_id: str, *, initial_controls,
                         reference_controls, position_tolerance: float, length_unit: float,
                         terminal_mode: TerminalMode = TerminalMode.PENALTY,
                         orientation_tolerance: float = float(np.radians(1.0)),
                         distance_smoothing: float = PAPER_DISTANCE_SMOOTHING,
                         obstacles=None, clearance: float = DEFAULT_CLEARANCE) -> PlanProblem:
    """The PlanProblem of a PlanRequest (SI). The keyword arguments are the planner's defaults:
    ``initial_controls`` is used when the request has none (the robot's joint state),
    ``reference_controls`` (None: derived by the planner) when it leaves them empty,
    ``terminal_mode`` for TERMINAL_DEFAULT, ``position_tolerance``, ``length_unit``,
    ``orientation_tolerance``, ``distance_smoothing`` and ``clearance`` when they are 0;
    ``obstacles`` is the scene (the latest ``obstacles`` set). The path's orientations are read only if
    ``path_has_tangents``. Raises InvalidProblem for malformed message fields."""
    mode = _enum(OrientationMode, msg.orientation_mode, "orientation_mode")
    reference = msg.reference_controls if len(msg.reference_controls) else reference_controls
    problem = PlanProblem(
        initial_controls=np.array(msg.initial_controls if len(msg.initial_controls) else
                                  initial_controls, float),
        target_position=position_array(msg.target_position),
        weights=Weights(msg.lambda0, msg.lambda1, msg.lambda2, msg.lambda3, msg.lambda_orientation),
        orientation_mode=mode,
        volume_measure=_enum(VolumeMeasure, msg.volume_measure, "volume_measure"),
        reference_controls=None if reference is None else np.array(reference, float),
        cone_half_angle=msg.cone_half_angle,
        length_unit=msg.length_unit or length_unit,
        position_tolerance=msg.position_tolerance or position_tolerance,
        terminal_mode=_terminal_mode(msg.terminal_mode, terminal_mode),
        orientation_tolerance=msg.orientation_tolerance or orientation_tolerance,
        distance_smoothing=msg.distance_smoothing or distance_smoothing,
        obstacles=obstacles, clearance=msg.clearance or clearance,
        request_id=request_id)
    if mode == OrientationMode.TANGENT:
        problem.target_tangent = np.array([msg.target_tangent.x, msg.target_tangent.y,
                                           msg.target_tangent.z], float)
    if mode == OrientationMode.FULL:
        problem.target_quaternion = quaternion_array("target_orientation", msg.target_orientation)
    if msg.path.poses:
        problem.path_positions = path_positions(msg.path)
        if msg.path_has_tangents:
            problem.path_tangents = path_tangents(msg.path)
    if msg.cone_half_angle > 0:
        problem.cone_axis = np.array([msg.cone_axis.x, msg.cone_axis.y, msg.cone_axis.z], float)
    return problem


def _vector3(v) -> Vector3:
    return Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _point(v) -> Point:
    return Point(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _path_message(problem: PlanProblem, intervals: int, frame_id: str) -> Path:
    """The problem's tip path as m + 1 poses at the time nodes (the planner interpolates a path
    linearly to the nodes, so the nodes' values carry it exactly); each pose's z axis is the path
    tangent there, or the identity orientation for a path without tangents."""
    path = Path()
    path.header.frame_id = frame_id
    positions = resample_in_time(np.asarray(problem.path_positions, float), intervals)
    tangents = (None if problem.path_tangents is None
                else resample_directions(np.asarray(problem.path_tangents, float), intervals))
    for k, position in enumerate(positions):
        pose = PoseStamped()
        pose.header.frame_id = frame_id
        pose.pose.position = _point(position)
        if tangents is not None:
            pose.pose.orientation = quaternion_with_z_axis(tangents[k])
        path.poses.append(pose)
    return path


def request_from_problem(problem: PlanProblem, intervals: int, frame_id: str) -> PlanRequest:
    """The PlanRequest message of an SI PlanProblem with m = ``intervals``, in ``frame_id``: the
    inverse of :func:`problem_from_request` (path tangents, if any, as the poses' z axes with
    ``path_has_tangents`` set; the path at the m + 1 time nodes, see :func:`_path_message`)."""
    w = problem.weights
    request = PlanRequest(
        request_id=problem.request_id, target_position=_point(problem.target_position),
        orientation_mode=int(problem.orientation_mode),
        lambda0=float(w.lambda0), lambda1=float(w.lambda1), lambda2=float(w.lambda2),
        lambda3=float(w.lambda3), lambda_orientation=float(w.orientation),
        volume_measure=int(problem.volume_measure), intervals=int(intervals),
        initial_controls=[float(v) for v in problem.initial_controls],
        reference_controls=([] if problem.reference_controls is None
                            else [float(v) for v in problem.reference_controls]),
        cone_half_angle=float(problem.cone_half_angle), length_unit=float(problem.length_unit),
        position_tolerance=float(problem.position_tolerance),
        terminal_mode={mode: value for value, mode in TERMINAL_MODES.items()}[problem.terminal_mode],
        orientation_tolerance=float(problem.orientation_tolerance),
        distance_smoothing=float(problem.distance_smoothing),
        clearance=float(problem.clearance))
    request.header.frame_id = frame_id
    if problem.target_tangent is not None:
        request.target_tangent = _vector3(problem.target_tangent)
    if problem.target_quaternion is not None:
        x, y, z, w_ = (float(c) for c in problem.target_quaternion)
        request.target_orientation = Quaternion(x=x, y=y, z=z, w=w_)
    if problem.cone_axis is not None and problem.cone_half_angle > 0:
        request.cone_axis = _vector3(problem.cone_axis)
    if problem.path_positions is not None:
        request.path = _path_message(problem, intervals, frame_id)
        request.path_has_tangents = problem.path_tangents is not None
    return request


def _control_points(result: PlanResult, n_tubes: int) -> list[ControlPoint]:
    """ControlPoints at the nodes; their rates are v(t_k) = the mean of the adjacent interval
    rates (PlanResult.rates_at_nodes), unlike the trajectory's (see :func:`trajectory_message`)."""
    if result.controls.shape[0] == 0:
        return []
    rates = result.rates_at_nodes()
    return [ControlPoint(t=float(t), segment_lengths=y[:n_tubes].tolist(),
                         rotations=y[n_tubes:].tolist(), segment_length_rates=v[:n_tubes].tolist(),
                         rotation_rates=v[n_tubes:].tolist())
            for t, y, v in zip(result.times, result.controls, rates)]


def result_message(result: PlanResult, header: Header, n_tubes: int) -> PlanResultMsg:
    """The PlanResult message; points for every status that carries controls (plans and the
    last iterate of TIME_LIMIT)."""
    return PlanResultMsg(
        request_id=result.request_id, header=header, status=int(result.status),
        message=result.message,
        objective=result.objective, m1=result.M1, j1=result.J1, j2=result.J2, j3=result.J3,
        tip_position_error=result.tip_position_error, tip_tangent_error=result.tip_tangent_error,
        final_tip_position=_point(result.final_tip_position),
        stability_margin=float(result.stability_margin),
        min_clearance=float(result.min_clearance),
        iterations=result.iterations, solve_time=result.solve_time, n_tubes=n_tubes,
        points=_control_points(result, n_tubes) if result.status in
        (PlanStatus.SUCCEEDED, PlanStatus.UNREACHABLE, PlanStatus.TIME_LIMIT) else [])


def _duration(seconds: float) -> Duration:
    nanoseconds = int(round(seconds * 1e9))
    return Duration(sec=nanoseconds // 10**9, nanosec=nanoseconds % 10**9)


def stamp_seconds(stamp) -> float:
    """Seconds of a builtin_interfaces Time or Duration (sec + nanosec)."""
    return stamp.sec + stamp.nanosec * 1e-9


def interval_velocities(result: PlanResult) -> np.ndarray:
    """(m + 1, 2N) velocities in pseudo-time of the trajectory points: at t_k (k < m) the rate
    v_{k+1/2} of the interval [t_k, t_{k+1}] starting there (y(t) is piecewise linear, eq. 18),
    and 0 at t_m (the motion ends). Held constant between points (zero-order hold), they carry the
    plan through every y(t_k) exactly."""
    rates = np.asarray(result.rates, float).reshape(-1, result.controls.shape[1])
    return np.vstack([rates, np.zeros((1, result.controls.shape[1]))])


def trajectory_message(result: PlanResult, header: Header, n_tubes: int,
                       duration: float) -> JointTrajectory:
    """The plan as a JointTrajectory: t_k -> time_from_start = t_k * duration, positions = joints
    of y(t_k), velocities = joint rates of :func:`interval_velocities` / duration: at point k < m
    the velocity of the interval starting there, 0 at the last point; a driver holds each point's
    velocity until the next point (zero-order hold, as sim_node does)."""
    points = [JointTrajectoryPoint(positions=controls_to_joints(y, n_tubes).tolist(),
                                   velocities=(controls_to_joints(v, n_tubes) / duration).tolist(),
                                   time_from_start=_duration(t * duration))
              for t, y, v in zip(result.times, result.controls, interval_velocities(result))]
    return JointTrajectory(header=header, joint_names=joint_names(n_tubes), points=points)


def progress_message(request_id: str, progress: SolveProgress) -> PlanProgress:
    return PlanProgress(request_id=request_id, iteration=progress.iteration,
                        objective=progress.objective,
                        constraint_violation=progress.constraint_violation,
                        elapsed=progress.elapsed)


def result_summary(message: PlanResultMsg) -> str:
    """One log line of a PlanResult: status, and the solve's numbers if it ran."""
    status = PlanStatus(message.status).name
    if message.iterations == 0:
        return f"{status}: {message.message}"
    return (f"{status} (J = {message.objective:.6g}, tip error "
            f"{1e3 * message.tip_position_error:.3f} mm, {message.iterations} iterations, solve "
            f"{message.solve_time:.3f} s): {message.message}")
