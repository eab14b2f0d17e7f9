"""Conversions between the planner's ROS messages and ctcr_planner.ocp (no node state here).

PlanRequest -> :class:`~ctcr_planner.ocp.PlanProblem`; ocp PlanResult -> PlanResult message and
JointTrajectory (joint convention of ctcr_planner.model.joints); SolveProgress -> PlanProgress.
ROS quaternions (x, y, z, w) are the paper's (q1, q2, q3, q4), q4 scalar.
"""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Quaternion
from nav_msgs.msg import Path
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from ctcr_planner.model.joints import controls_to_joints, joint_names
from ctcr_planner.msg import ControlPoint, PlanProgress, PlanRequest
from ctcr_planner.msg import PlanResult as PlanResultMsg
from ctcr_planner.ocp import (InvalidProblem, OrientationMode, PlanProblem, PlanResult, PlanStatus,
                              SolveProgress, VolumeMeasure, Weights)

QUATERNION_NORM_TOLERANCE = 1e-3


def quaternion_array(name: str, q: Quaternion) -> np.ndarray:
    """(x, y, z, w) as a unit numpy vector; InvalidProblem if not finite or not of unit norm."""
    array = np.array([q.x, q.y, q.z, q.w], float)
    norm = np.linalg.norm(array)
    if not np.all(np.isfinite(array)) or abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise InvalidProblem(f"{name}: must be a finite unit quaternion, got {array.tolist()}")
    return array / norm


def z_axis(name: str, q: Quaternion) -> np.ndarray:
    """The z axis of the frame rotated by q (a tip tangent d3 target)."""
    x, y, z, w = quaternion_array(name, q)
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


def position_array(point) -> np.ndarray:
    return np.array([point.x, point.y, point.z], float)


def path_arrays(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Positions (P, 3) and tangents (P, 3, the poses' z axes) of a nav_msgs/Path."""
    positions = np.array([position_array(p.pose.position) for p in path.poses], float).reshape(-1, 3)
    tangents = np.array([z_axis(f"path pose {i} orientation", p.pose.orientation)
                         for i, p in enumerate(path.poses)], float).reshape(-1, 3)
    return positions, tangents


def _enum(kind, value, name: str):
    try:
        return kind(value)
    except ValueError as exc:
        raise InvalidProblem(f"{name}: unknown value {value} (allowed "
                             f"{[int(v) for v in kind]})") from exc


def problem_from_request(msg: PlanRequest, request_id: str, initial_controls, reference_controls,
                         position_tolerance: float) -> PlanProblem:
    """The PlanProblem of a PlanRequest (SI). ``initial_controls`` is used when the request has
    none (the robot's joint state), ``reference_controls`` / ``position_tolerance`` when the
    request leaves them empty / 0. Raises InvalidProblem for malformed message fields."""
    mode = _enum(OrientationMode, msg.orientation_mode, "orientation_mode")
    problem = PlanProblem(
        initial_controls=np.array(msg.initial_controls if len(msg.initial_controls) else
                                  initial_controls, float),
        target_position=position_array(msg.target_position),
        weights=Weights(msg.lambda0, msg.lambda1, msg.lambda2, msg.lambda3, msg.lambda_orientation),
        orientation_mode=mode,
        volume_measure=_enum(VolumeMeasure, msg.volume_measure, "volume_measure"),
        reference_controls=np.array(msg.reference_controls if len(msg.reference_controls) else
                                    reference_controls, float),
        cone_half_angle=msg.cone_half_angle,
        length_unit=msg.length_unit or 1.0,
        position_tolerance=msg.position_tolerance or position_tolerance,
        request_id=request_id)
    if mode == OrientationMode.TANGENT:
        problem.target_tangent = np.array([msg.target_tangent.x, msg.target_tangent.y,
                                           msg.target_tangent.z], float)
    if mode == OrientationMode.FULL:
        problem.target_quaternion = quaternion_array("target_orientation", msg.target_orientation)
    if msg.path.poses:
        problem.path_positions, problem.path_tangents = path_arrays(msg.path)
    if msg.cone_half_angle > 0:
        problem.cone_axis = np.array([msg.cone_axis.x, msg.cone_axis.y, msg.cone_axis.z], float)
    return problem


def _control_points(result: PlanResult, n_tubes: int) -> list[ControlPoint]:
    if result.controls.shape[0] == 0:
        return []
    rates = result.rates_at_nodes()
    return [ControlPoint(t=float(t), segment_lengths=y[:n_tubes].tolist(),
                         rotations=y[n_tubes:].tolist(), segment_length_rates=v[:n_tubes].tolist(),
                         rotation_rates=v[n_tubes:].tolist())
            for t, y, v in zip(result.times, result.controls, rates)]


def result_message(result: PlanResult, header: Header, n_tubes: int) -> PlanResultMsg:
    """The PlanResult message; points for every status that carries controls (plans and the
    last iterate of TIME_LIMIT). ocp's CANCELLED (a stop at shutdown) is reported as PREEMPTED."""
    status = PlanStatus.PREEMPTED if result.status == PlanStatus.CANCELLED else result.status
    return PlanResultMsg(
        request_id=result.request_id, header=header, status=int(status), message=result.message,
        objective=result.objective, m1=result.M1, j1=result.J1, j2=result.J2, j3=result.J3,
        tip_position_error=result.tip_position_error, tip_tangent_error=result.tip_tangent_error,
        iterations=result.iterations, solve_time=result.solve_time, n_tubes=n_tubes,
        points=_control_points(result, n_tubes) if status in
        (PlanStatus.SUCCEEDED, PlanStatus.UNREACHABLE, PlanStatus.TIME_LIMIT) else [])


def _duration(seconds: float) -> Duration:
    nanoseconds = int(round(seconds * 1e9))
    return Duration(sec=nanoseconds // 10**9, nanosec=nanoseconds % 10**9)


def trajectory_message(result: PlanResult, header: Header, n_tubes: int,
                       duration: float) -> JointTrajectory:
    """The plan as a JointTrajectory: t_k -> time_from_start = t_k * duration, positions = joints
    of y(t_k), velocities = joint rates of v(t_k) / duration (v(t_k): the mean of the adjacent
    interval rates, one-sided at both ends, as in the PlanResult's ControlPoints)."""
    rates = result.rates_at_nodes()
    points = [JointTrajectoryPoint(positions=controls_to_joints(y, n_tubes).tolist(),
                                   velocities=(controls_to_joints(v, n_tubes) / duration).tolist(),
                                   time_from_start=_duration(t * duration))
              for t, y, v in zip(result.times, result.controls, rates)]
    return JointTrajectory(header=header, joint_names=joint_names(n_tubes), points=points)


def progress_message(request_id: str, progress: SolveProgress) -> PlanProgress:
    return PlanProgress(request_id=request_id, iteration=progress.iteration,
                        objective=progress.objective,
                        constraint_violation=progress.constraint_violation,
                        elapsed=progress.elapsed)
