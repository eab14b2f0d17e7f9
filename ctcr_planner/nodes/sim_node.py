"""sim_node: the simulated actuator driver of the concentric tube robot.

It holds the joint state (joint convention of ctcr_planner.model.joints), accepts a
``planned_trajectory`` (trajectory_msgs/JointTrajectory) at any time, checks it (joint names,
point sizes, finite values, increasing times, each joint's travel at most MAX_TRAVEL so that the
state stays finite; otherwise a logged rejection and ExecutionStatus REJECTED; the serialised
message is read with numpy, so 100,000 points do not stall joint_states) and integrates its commanded joint velocities at a fixed rate ``rate_hz`` from its
current state, clamped to the length bounds of the robot YAML (a clamp is logged and reported).

Velocity command: piecewise constant (zero-order hold): each point's velocity holds from its
time until the next point's (the first point's also before it), integrated exactly over every
step. The planner's trajectories carry at t_k the rate of the interval [t_k, t_{k+1}] (0 at the
last point), so the joint state passes through every planned point y(t_k) to rounding.

Publishes ``joint_states`` at ``rate_hz``; ``tip_pose``, ``backbone`` markers (forward kinematics
of ctcr_planner.model) and a periodic ``execution_status`` at ``visualization_rate_hz``; the
status also on every change (EXECUTING, REJECTED, ABORTED when replaced; at the end SUCCEEDED
only if every joint is within REACHED_TOLERANCE of the last point, else ABORTED with the
deviation and its cause, e.g. a clamp). Every status carries ``min_clearance``: the smallest
clearance between the robot's surface and the latest ``obstacles`` set over the trajectory's
visualised states and its end (issue 21; ``ocp.collision.backbone_clearance``).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from operator import attrgetter

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from ctcr_planner.model import KinematicsError, load_robot, shared_model
from ctcr_planner.model.joints import (clamp_joints, controls_to_joints, joint_names,
                                       joints_to_controls, order_by_name)
from ctcr_planner.msg import ExecutionStatus
from ctcr_planner.ocp import InvalidProblem
from ctcr_planner.ocp.collision import backbone_clearance

from .common import (DEFAULT_ROBOT_FILE, ParamSpec, declare_parameters, resolve_robot_file,
                     run_node, usage_text)
from .markers import robot_markers
from .obstacles import ObstacleInput
from .topics import EXECUTED_TRAJECTORY_QOS, QOS

# Paper section 6.1's y(0): L = (0.04, 0.06, 0.05) m (note 10: unit 0.1 m), theta = (0.5, 3.64, 3.84).
PAPER_INITIAL_CONTROLS = [0.04, 0.06, 0.05, 0.5, 3.64, 3.84]
START_MISMATCH_WARNING = 1e-3   # [m or rad] first point vs current state
# [m or rad] the largest travel (integral of |v|) of a joint in one trajectory: beyond it the
# trajectory is rejected, so the integrated state stays finite (1.7e308 rad/s overflowed to NaN).
MAX_TRAVEL = 1e6
# [m or rad] SUCCEEDED: every joint ends within this of the trajectory's last point (the
# integration passes through the points to rounding; a clamp or a start elsewhere ends farther).
REACHED_TOLERANCE = 1e-6

PARAMETERS = (
    ParamSpec("robot_file", DEFAULT_ROBOT_FILE,
              "robot YAML: absolute, relative to the working directory or to "
              "share/ctcr_planner/config", read_only=True),
    ParamSpec("frame_id", "ctcr_base", "frame of tip_pose and backbone markers", read_only=True),
    ParamSpec("rate_hz", 100.0, "integration and joint_states rate [Hz]", (1.0, 2000.0),
              read_only=True),
    ParamSpec("visualization_rate_hz", 20.0,
              "rate of tip_pose, backbone markers and periodic execution_status [Hz]",
              (0.1, 200.0), read_only=True),
    ParamSpec("initial_controls", PAPER_INITIAL_CONTROLS,
              "initial y = [L_1..L_N (m), theta_1..theta_N (rad)] (default: paper 6.1's y(0))",
              read_only=True),
)

INTERFACES = (
    ("subscribes", "planned_trajectory", "trajectory_msgs/JointTrajectory (volatile)"),
    ("publishes", "joint_states", "sensor_msgs/JointState"),
    ("publishes", "tip_pose", "geometry_msgs/PoseStamped"),
    ("publishes", "backbone", "visualization_msgs/MarkerArray"),
    ("subscribes", "obstacles", "ctcr_planner/ObstacleSet (transient_local; for min_clearance)"),
    ("publishes", "execution_status", "ctcr_planner/ExecutionStatus (transient_local)"),
)


class TrajectoryRejected(ValueError):
    """A JointTrajectory the driver refuses to execute (the message is the reason; ``stamp``: its
    header stamp when it could be read)."""

    def __init__(self, reason: str, stamp: Time | None = None):
        super().__init__(reason)
        self.stamp = stamp


@dataclass
class VelocityProfile:
    """Joint velocities piecewise constant (zero-order hold): point i's velocity from t_i until
    t_{i+1} (times (P,), velocities (P, 2N)), the first point's also before t_0, the last point's
    at t_{P-1} (where the execution ends); :meth:`displacement` integrates it exactly."""

    times: np.ndarray
    velocities: np.ndarray
    _integral: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        steps = np.diff(self.times)[:, None]
        pieces = self.velocities[:-1] * steps
        self._integral = np.vstack([np.zeros((1, self.velocities.shape[1])), np.cumsum(pieces, 0)])

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def _segment(self, t: float) -> int:
        """Index i of the point whose velocity holds at t (t_i <= t < t_{i+1}; 0 before t_0)."""
        return max(int(np.searchsorted(self.times, t, side="right")) - 1, 0)

    def velocity(self, t: float) -> np.ndarray:
        return self.velocities[self._segment(t)].copy()

    def _antiderivative(self, t: float) -> np.ndarray:
        """int_{t_0}^t v (negative before t_0, where v is the first point's velocity)."""
        if t <= self.times[0]:
            return (t - self.times[0]) * self.velocities[0]
        i = min(self._segment(t), len(self.times) - 1)
        return self._integral[i] + self.velocities[i] * (t - self.times[i])

    def displacement(self, t0: float, t1: float) -> np.ndarray:
        """int_{t0}^{t1} v(t) dt for 0 <= t0 <= t1 <= duration."""
        return self._antiderivative(t1) - self._antiderivative(t0)


def _ordering(names: list[str], n_tubes: int) -> np.ndarray:
    """Column of each robot joint (y order) in a trajectory with joint names ``names``."""
    expected = joint_names(n_tubes)
    unknown = sorted(set(names) - set(expected))
    if unknown:
        raise TrajectoryRejected(f"unknown joint names {unknown} (expected {expected})")
    try:
        return order_by_name(names, range(len(names)), n_tubes).astype(int)
    except ValueError as exc:
        raise TrajectoryRejected(str(exc)) from exc


def _check_sizes(position_sizes: np.ndarray, velocity_sizes: np.ndarray, width: int) -> None:
    """The first point whose positions or velocities are not one per joint name: rejected."""
    for kind, sizes in (("position", position_sizes), ("velocity", velocity_sizes)):
        wrong = np.flatnonzero(sizes != width)
        if wrong.size:
            i = int(wrong[0])
            raise TrajectoryRejected(f"point {i}: {width} joint names but {int(sizes[i])} {kind} "
                                     "values (positions and velocities needed)")


def _check_values(order: np.ndarray, times: np.ndarray, positions: np.ndarray,
                  velocities: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(times, positions, velocities) in the robot's joint order, after the value checks: finite,
    times >= 0 and increasing, and an integration that stays in range (every joint's travel, the
    integral of |v| over the execution, at most MAX_TRAVEL: the state stays finite)."""
    positions, velocities = positions[:, order], velocities[:, order]
    if not (np.all(np.isfinite(positions)) and np.all(np.isfinite(velocities))):
        raise TrajectoryRejected("positions or velocities contain NaN or inf")
    if times[0] < 0:
        raise TrajectoryRejected(f"time_from_start must be >= 0, got {times[0]} s")
    steps = np.diff(times)
    if np.any(steps <= 0):
        i = int(np.flatnonzero(steps <= 0)[0])
        raise TrajectoryRejected("time_from_start must increase strictly, got "
                                 f"{times[i]} s then {times[i + 1]} s at points {i}, {i + 1}")
    with np.errstate(over="ignore", invalid="ignore"):
        # the first point's velocity also holds over [0, t_0]; the last one's at t_{P-1} only
        travel = np.abs(velocities[0]) * times[0] + np.sum(np.abs(velocities[:-1]) * steps[:, None], 0)
    if not np.all(travel <= MAX_TRAVEL):   # also NaN and inf (overflow)
        joint = int(np.argmax(np.where(np.isfinite(travel), travel, np.inf)))
        raise TrajectoryRejected(
            f"the integration leaves the finite range: {joint_names(len(order) // 2)[joint]} would "
            f"travel {travel[joint]:.3g} (at most {MAX_TRAVEL:g} m or rad)")
    return times, positions, velocities


def check_trajectory(msg: JointTrajectory, n_tubes: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(times (P,), positions (P, 2N), velocities (P, 2N)) in the robot's joint order, or
    TrajectoryRejected with the reason. Vectorised: no Python code of this package runs per point
    (100,000 points in well under a second, not 2.9 s)."""
    names = list(msg.joint_names)
    order = _ordering(names, n_tubes)
    points = msg.points
    if not points:
        raise TrajectoryRejected("trajectory has no points")
    count, width = len(points), len(names)
    position_lists = list(map(_POSITIONS, points))
    velocity_lists = list(map(_VELOCITIES, points))
    _check_sizes(np.fromiter(map(len, position_lists), int, count),
                 np.fromiter(map(len, velocity_lists), int, count), width)
    durations = list(map(_TIME_FROM_START, points))
    times = (np.fromiter(map(_SEC, durations), float, count)
             + np.fromiter(map(_NANOSEC, durations), float, count) * 1e-9)
    positions = np.frombuffer(b"".join(position_lists), float).reshape(count, width)
    velocities = np.frombuffer(b"".join(velocity_lists), float).reshape(count, width)
    return _check_values(order, times, positions, velocities)


_POSITIONS, _VELOCITIES = attrgetter("positions"), attrgetter("velocities")
_TIME_FROM_START, _SEC, _NANOSEC = attrgetter("time_from_start"), attrgetter("sec"), attrgetter("nanosec")


# ---- the serialised message (CDR), read without building 100,000 Python points -----------------

def _align(offset, alignment: int):
    return (offset + alignment - 1) // alignment * alignment


def _point_layout(offset: int, counts) -> tuple[list[int], list[int], int, int]:
    """CDR layout of a JointTrajectoryPoint at body ``offset`` whose four float64 sequences
    (positions, velocities, accelerations, effort) have ``counts`` elements: (offsets of the
    counts, offsets of the first elements, offset of time_from_start, end)."""
    count_offsets, data_offsets = [], []
    for n in counts:
        offset = _align(offset, 4)
        count_offsets.append(offset)
        offset += 4
        if n:
            offset = _align(offset, 8)   # an empty sequence has no padding
        data_offsets.append(offset)
        offset += 8 * n
    offset = _align(offset, 4)
    return count_offsets, data_offsets, offset, offset + 8


def parse_uniform_cdr(data: bytes):
    """(stamp, joint names, times, positions, velocities) read with numpy from a serialised
    JointTrajectory (plain CDR, either byte order) whose points all have the sizes of the first
    one (the planner's and any sane trajectory), or None (another layout: deserialise it)."""
    if len(data) < 12 or data[0] != 0 or data[1] not in (0, 1):
        return None
    order = "<" if data[1] == 1 else ">"
    body = bytes(data[4:])
    u32 = struct.Struct(order + "I")
    sec, nanosec = struct.unpack_from(order + "iI", body, 0)
    offset = 8 + 4 + u32.unpack_from(body, 8)[0]                 # frame_id
    offset = _align(offset, 4)
    names = []
    name_count = u32.unpack_from(body, offset)[0]
    offset += 4
    if name_count > 1000:
        return None
    for _ in range(name_count):
        offset = _align(offset, 4)
        size = u32.unpack_from(body, offset)[0]
        names.append(body[offset + 4:offset + 4 + max(size - 1, 0)].decode())
        offset += 4 + size
    offset = _align(offset, 4)
    count = u32.unpack_from(body, offset)[0]
    offset += 4
    stamp = Time(sec=sec, nanosec=nanosec)
    if count == 0:
        return stamp, names, np.zeros(0), np.zeros((0, len(names))), np.zeros((0, len(names)))
    counts = [u32.unpack_from(body, offset)[0]]
    for _ in range(3):   # the first point's sizes (each after the previous sequence)
        layout = _point_layout(offset, counts + [0] * (4 - len(counts)))
        counts.append(u32.unpack_from(body, layout[0][len(counts)])[0])
    if 8 * sum(counts) * count > len(body):
        return None
    # A point's layout depends on its offset modulo 8 only; offsets 0 and 4 modulo 8 alternate or
    # settle after the first point, so points 1, 3, 5, ... and 2, 4, 6, ... are evenly spaced.
    relative = {phase: _point_layout(phase, counts) for phase in (0, 4)}
    first = [offset]
    for _ in range(3):
        first.append(first[-1] - first[-1] % 8 + relative[first[-1] % 8][3])
    k = np.arange(count)
    offsets = np.empty(count, np.int64)
    offsets[0] = first[0]
    if count > 1:
        j = k[1:] - 1
        offsets[1:] = np.where(j % 2 == 0, first[1], first[2]) + (j // 2) * (first[3] - first[1])
    phase = offsets % 8
    base = offsets - phase
    last = int(base[-1] + relative[int(phase[-1])][3])
    if last > len(body):
        return None

    def field(i: int) -> tuple[np.ndarray, np.ndarray]:
        """(count offsets, data offsets) of sequence i of every point."""
        return tuple(base + np.where(phase == 0, relative[0][part][i], relative[4][part][i])
                     for part in (0, 1))

    words = np.frombuffer(body, order + "u4", len(body) // 4)
    doubles = np.frombuffer(body, order + "f8", len(body) // 8)
    for i, n in enumerate(counts):
        if np.any(words[field(i)[0] // 4] != n):
            return None   # not uniform after all
    time_offsets = base + np.where(phase == 0, relative[0][2], relative[4][2])
    times = (words[time_offsets // 4].view(order + "i4").astype(float)
             + words[time_offsets // 4 + 1].astype(float) * 1e-9)

    def values(i: int) -> np.ndarray:
        return doubles[field(i)[1][:, None] // 8 + np.arange(counts[i])].astype(float)

    return stamp, names, times, values(0), values(1)


def parse_trajectory(data: bytes, n_tubes: int) -> tuple[Time, np.ndarray, np.ndarray, np.ndarray]:
    """(stamp, times, positions, velocities) of a serialised JointTrajectory, checked like
    :func:`check_trajectory` (TrajectoryRejected carries the stamp). Uniform points are read with
    numpy (100,000 in tens of ms); others are deserialised by rclpy (2.6 s for 100,000 points)."""
    parsed = parse_uniform_cdr(data)
    if parsed is None:
        try:
            msg = deserialize_message(data, JointTrajectory)
        except Exception as exc:   # noqa: BLE001 (rclpy raises several kinds)
            raise TrajectoryRejected(f"cannot deserialise the message: {exc}") from exc
        try:
            return (msg.header.stamp, *check_trajectory(msg, n_tubes))
        except TrajectoryRejected as exc:
            exc.stamp = msg.header.stamp
            raise
    stamp, names, times, positions, velocities = parsed
    try:
        order = _ordering(names, n_tubes)
        if not len(times):
            raise TrajectoryRejected("trajectory has no points")
        _check_sizes(np.array([positions.shape[1]]), np.array([velocities.shape[1]]), len(names))
        return (stamp, *_check_values(order, times, positions, velocities))
    except TrajectoryRejected as exc:
        exc.stamp = stamp
        raise


@dataclass
class Execution:
    """A trajectory being executed: its profile, stamp, sim time elapsed, clamped joints, the
    smallest clearance to the obstacles so far [m]."""

    profile: VelocityProfile
    stamp: Time
    final_positions: np.ndarray
    elapsed: float = 0.0
    clamped: set = field(default_factory=set)
    min_clearance: float = float("inf")

    @property
    def progress(self) -> float:
        return 1.0 if self.profile.duration == 0 else min(self.elapsed / self.profile.duration, 1.0)


class SimNode(Node):
    """Simulated actuator driver; see the module docstring. ``**kwargs`` go to rclpy's Node."""

    def __init__(self, **kwargs):
        super().__init__("sim_node", **kwargs)
        declare_parameters(self, PARAMETERS)
        value = self._parameter
        self.robot = load_robot(resolve_robot_file(value("robot_file")))
        self.n_tubes = self.robot.n_tubes
        self.model = shared_model(self.robot)   # one per process and robot (composed nodes)
        self.frame_id = value("frame_id")
        self.step = 1.0 / value("rate_hz")
        self.joints = self._initial_joints(value("initial_controls"))
        self.velocities = np.zeros(2 * self.n_tubes)
        self.execution: Execution | None = None
        self._backbone = None   # forward kinematics of the last visualised joint state

        self._joint_pub = self.create_publisher(JointState, "joint_states", QOS["joint_states"])
        self._tip_pub = self.create_publisher(PoseStamped, "tip_pose", QOS["tip_pose"])
        self._marker_pub = self.create_publisher(MarkerArray, "backbone", QOS["backbone"])
        self._status_pub = self.create_publisher(ExecutionStatus, "execution_status",
                                                 QOS["execution_status"])
        # raw: the sim reads the serialised message itself (parse_trajectory), since rclpy's
        # deserialisation of 100,000 points stalled joint_states for 2.6 s
        self.create_subscription(JointTrajectory, "planned_trajectory", self._on_trajectory,
                                 EXECUTED_TRAJECTORY_QOS, raw=True)
        self.obstacles = ObstacleInput(self, lambda: self.frame_id)
        self.create_timer(self.step, self._integrate)
        self.create_timer(1.0 / value("visualization_rate_hz"), self._visualize)
        self._publish_status(ExecutionStatus.STATE_IDLE, "holding the initial state")
        self.get_logger().info(
            f"simulating {self.robot.name!r} ({self.n_tubes} tubes) at {1 / self.step:g} Hz "
            f"from joints {np.round(self.joints, 4).tolist()}")

    def _parameter(self, name: str):
        return self.get_parameter(name).value

    def _initial_joints(self, controls) -> np.ndarray:
        joints = controls_to_joints(np.asarray(controls, float), self.n_tubes)
        clamped, names = clamp_joints(self.robot, joints)
        if names or not np.all(np.isfinite(joints)):
            raise ValueError(f"initial_controls {list(controls)} violate the robot's joint "
                             f"limits ({names}) or are not finite")
        return clamped

    # ---- trajectories ---------------------------------------------------------------------------

    def _on_trajectory(self, data: bytes) -> None:
        """A serialised JointTrajectory: rejected, or executed from the current state."""
        try:
            stamp, times, positions, velocities = parse_trajectory(data, self.n_tubes)
        except TrajectoryRejected as exc:
            self.get_logger().error(f"trajectory rejected: {exc}")
            self._publish_status(ExecutionStatus.STATE_REJECTED, f"rejected: {exc}",
                                 stamp=exc.stamp)
            return
        if self.execution is not None:
            self._publish_status(ExecutionStatus.STATE_ABORTED, "replaced by a newer trajectory",
                                 self.execution)
        start_error = np.abs(positions[0] - self.joints).max()
        if start_error > START_MISMATCH_WARNING:
            self.get_logger().warning(
                f"trajectory starts {start_error:.3g} away from the current joint state; "
                "integrating its rates from the current state")
        self.execution = Execution(VelocityProfile(times, velocities), stamp, positions[-1])
        self.get_logger().info(f"executing a trajectory of {len(times)} points over "
                               f"{self.execution.profile.duration:.3g} s")
        self._publish_status(ExecutionStatus.STATE_EXECUTING, "executing", self.execution)

    def _integrate(self) -> None:
        """One fixed step of the integration, then joint_states. A step whose state would not be
        finite (validation prevents it) aborts the trajectory and keeps the last state."""
        execution = self.execution
        if execution is not None:
            t0 = execution.elapsed
            t1 = min(t0 + self.step, execution.profile.duration)
            with np.errstate(over="ignore", invalid="ignore"):
                moved = self.joints + execution.profile.displacement(t0, t1)
                velocities = execution.profile.velocity(t1)
            if np.all(np.isfinite(moved)) and np.all(np.isfinite(velocities)):
                self.joints, names = clamp_joints(self.robot, moved)
                self.velocities = velocities
                execution.elapsed = t1
                self._report_clamps(execution, names)
                if t1 >= execution.profile.duration:
                    self._finish(execution)
            else:
                self._stop(execution, f"the integration left the finite range at t = {t1:.3f} s; "
                           "holding the last finite state")
        self._joint_pub.publish(JointState(header=self._header(), name=joint_names(self.n_tubes),
                                           position=self.joints.tolist(),
                                           velocity=self.velocities.tolist()))

    def _report_clamps(self, execution: Execution, names: list[str]) -> None:
        new = [name for name in names if name not in execution.clamped]
        if new:
            execution.clamped.update(new)
            self.get_logger().warning(f"joint limits clamp {new} at t = {execution.elapsed:.3f} s")

    def _stop(self, execution: Execution, message: str) -> None:
        self.execution = None
        self.velocities = np.zeros(2 * self.n_tubes)
        self.get_logger().error(message)
        self._publish_status(ExecutionStatus.STATE_ABORTED, message, execution)

    def _finish(self, execution: Execution) -> None:
        """SUCCEEDED if every joint ended within REACHED_TOLERANCE of the last point, else ABORTED
        naming the farthest joint (a clamp, or a trajectory that did not start here)."""
        self.execution = None
        self.velocities = np.zeros(2 * self.n_tubes)
        self._track_clearance(execution)
        deviation = np.abs(self.joints - execution.final_positions)
        error = float(deviation.max())
        if error <= REACHED_TOLERANCE:
            message = f"trajectory completed; max deviation from its last point {error:.3g}"
            self.get_logger().info(message)
            self._publish_status(ExecutionStatus.STATE_SUCCEEDED, message, execution)
            return
        joint = joint_names(self.n_tubes)[int(np.argmax(deviation))]
        cause = (f"clamped {sorted(execution.clamped)}" if execution.clamped
                 else "it did not start at the current state")
        message = (f"trajectory ended {error:.3g} away from its last point ({joint}; {cause}): "
                   f"not reached (tolerance {REACHED_TOLERANCE:g})")
        self.get_logger().warning(message)
        self._publish_status(ExecutionStatus.STATE_ABORTED, message, execution)

    # ---- outputs ---------------------------------------------------------------------------------

    def _header(self) -> Header:
        return Header(stamp=self.get_clock().now().to_msg(), frame_id=self.frame_id)

    def _publish_status(self, state: int, message: str, execution: Execution | None = None,
                        stamp: Time | None = None) -> None:
        """ExecutionStatus of ``execution`` (progress, clamps), or of the trajectory ``stamp``."""
        status = ExecutionStatus(header=self._header(), state=state, message=message,
                                 min_clearance=float("inf"))
        if execution is not None:
            status.trajectory_stamp = execution.stamp
            status.progress = execution.progress
            status.clamped = bool(execution.clamped)
            status.clamped_joints = sorted(execution.clamped)
            status.min_clearance = execution.min_clearance
        elif stamp is not None:
            status.trajectory_stamp = stamp
        self._status_pub.publish(status)

    def _visualize(self) -> None:
        """tip_pose and backbone markers of the current state; periodic status while executing."""
        if self.execution is not None:
            self._publish_status(ExecutionStatus.STATE_EXECUTING, "executing", self.execution)
        if not self._track_clearance(self.execution):
            return
        header = self._header()
        pose = PoseStamped(header=header)
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = (
            float(c) for c in self._backbone.tip_position)
        q = self._backbone.tip_quaternion   # (q1, q2, q3, q4), q4 scalar = ROS (x, y, z, w)
        pose.pose.orientation.x, pose.pose.orientation.y = float(q[0]), float(q[1])
        pose.pose.orientation.z, pose.pose.orientation.w = float(q[2]), float(q[3])
        self._tip_pub.publish(pose)
        self._marker_pub.publish(robot_markers(header, self._backbone, self.n_tubes))

    def _track_clearance(self, execution: Execution | None) -> bool:
        """The current state's backbone (False if its forward kinematics fails) and, during an
        execution, its clearance to the latest obstacle set."""
        try:
            self._backbone = self._forward_kinematics()
        except KinematicsError as exc:
            self.get_logger().warning(f"forward kinematics failed: {exc}",
                                      throttle_duration_sec=5.0)
            return False
        try:
            scene = self.obstacles.current()
        except InvalidProblem:   # planner_node reports the invalid set
            return True
        if execution is not None and len(scene):
            execution.min_clearance = min(execution.min_clearance, backbone_clearance(
                self.robot, scene, self._backbone).value)
        return True

    def _forward_kinematics(self):
        y = joints_to_controls(self.joints, self.n_tubes)
        if self._backbone is not None and np.array_equal(self._backbone.y, y):
            return self._backbone
        warm = None if self._backbone is None else self._backbone.X
        return self.model.solve(y, warm)


def main(args=None) -> int:
    usage = usage_text("sim_node", __doc__.split("\n\n")[0], PARAMETERS, INTERFACES)
    return run_node(SimNode, usage, args)
