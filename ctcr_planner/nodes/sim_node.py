"""sim_node: the simulated actuator driver of the concentric tube robot.

It holds the joint state (joint convention of ctcr_planner.model.joints), accepts a
``planned_trajectory`` (trajectory_msgs/JointTrajectory) at any time, checks it
(:mod:`.trajectory_input`: joint names, point sizes, finite values, increasing times, bounded
travel; otherwise a logged rejection and ExecutionStatus REJECTED) and integrates its commanded
joint velocities at a fixed rate ``rate_hz`` from its current state, clamped to the length bounds
of the robot YAML (a clamp is logged and reported). A trajectory starts at its ``header.stamp``
(zero or passed: on arrival) and replaces the one executing then, as ros2_control's
joint_trajectory_controller does (:mod:`.execution`); the state is continuous across it, and the
velocity jump that the two trajectories command is reported in its EXECUTING status.
The integration follows the clock (each step to the time of the tick, exactly for the
piecewise-constant velocities), and ``joint_states`` are stamped with the time of the state.

Velocity command: piecewise constant (zero-order hold): each point's velocity holds from its
time until the next point's (the first point's also before it), integrated exactly over every
step. The planner's trajectories carry at t_k the rate of the interval [t_k, t_{k+1}] (0 at the
last point), so the joint state passes through every planned point y(t_k) to rounding.

Elastic equilibrium (issue 16): the robot's backbone is followed by continuation from the
initial equilibrium (ctcr_planner.model.continuation: warm-started forward kinematics along the
joint path), so the sim stays on the stable branch the robot is on. Where that branch ends at a
fold the robot snaps to another stable equilibrium: a warning names the jump, and the status of
the trajectory counts it (``snap_count``, the largest tip jump ``snap_tip_jump``) next to the
current ``stability_margin``.

Publishes ``joint_states`` at ``rate_hz``; ``tip_pose``, ``backbone`` markers and a periodic
``execution_status`` at ``visualization_rate_hz``; the status also on every change (EXECUTING,
REJECTED, ABORTED when replaced; at the end SUCCEEDED only if every joint is within
REACHED_TOLERANCE of the last point, else ABORTED with the deviation and its cause, e.g. a clamp).
Every status carries ``min_clearance``: the smallest clearance between the robot's surface and
the latest ``obstacles`` set over the trajectory's followed states and its end (issue 21;
``ocp.collision.backbone_clearance``).
"""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from ctcr_planner.model import KinematicsError, load_robot, shared_model
from ctcr_planner.model.continuation import Snap, follow
from ctcr_planner.model.joints import (clamp_joints, controls_to_joints, joint_names,
                                       joints_to_controls)
from ctcr_planner.msg import ExecutionStatus
from ctcr_planner.ocp import InvalidProblem
from ctcr_planner.ocp.collision import backbone_clearance

from .common import (DEFAULT_ROBOT_FILE, ParamSpec, declare_parameters, resolve_robot_file,
                     run_node, usage_text)
from .diagnostics import Diagnostics, SimDiagnostics
from .execution import NS, Execution, VelocityProfile, ns_stamp, stamp_ns
from .markers import robot_markers
from .obstacles import ObstacleInput
from .topics import EXECUTED_TRAJECTORY_QOS, QOS
from .trajectory_input import TrajectoryRejected, parse_trajectory

# Paper section 6.1's y(0): L = (0.04, 0.06, 0.05) m (note 10: unit 0.1 m), theta = (0.5, 3.64, 3.84).
PAPER_INITIAL_CONTROLS = [0.04, 0.06, 0.05, 0.5, 3.64, 3.84]
START_MISMATCH_WARNING = 1e-3   # [m or rad] first point vs current state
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
    ("publishes", "/diagnostics", "diagnostic_msgs/DiagnosticArray (1 Hz)"),
)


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
        self._queued: list[Execution] = []   # trajectories waiting for their start, in order
        self._state_time = self._now()        # [ns] the time of the joint state held
        self._backbone = None   # the equilibrium followed to the joint state (continuation)
        self.obstacles = ObstacleInput(self, lambda: self.frame_id)
        self._follow(None)

        self._joint_pub = self.create_publisher(JointState, "joint_states", QOS["joint_states"])
        self._tip_pub = self.create_publisher(PoseStamped, "tip_pose", QOS["tip_pose"])
        self._marker_pub = self.create_publisher(MarkerArray, "backbone", QOS["backbone"])
        self._status_pub = self.create_publisher(ExecutionStatus, "execution_status",
                                                 QOS["execution_status"])
        # raw: the sim reads the serialised message itself (parse_trajectory), since rclpy's
        # deserialisation of 100,000 points stalled joint_states for 2.6 s
        self.create_subscription(JointTrajectory, "planned_trajectory", self._on_trajectory,
                                 EXECUTED_TRAJECTORY_QOS, raw=True)
        self.create_timer(self.step, self._integrate)
        self.create_timer(1.0 / value("visualization_rate_hz"), self._visualize)
        self._diagnostics = SimDiagnostics()
        Diagnostics(self, "driver", self.robot.name, self._diagnostics.status)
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
        """A serialised JointTrajectory: rejected, or queued to start at its stamp (at once if
        zero or passed); it drops the queued ones that would start at or after it (execution.py)."""
        try:
            stamp, times, positions, velocities = parse_trajectory(data, self.n_tubes)
        except TrajectoryRejected as exc:
            self.get_logger().error(f"trajectory rejected: {exc}")
            self._publish_status(ExecutionStatus.STATE_REJECTED, f"rejected: {exc}",
                                 stamp=exc.stamp)
            return
        now = self._now()
        trajectory = Execution(VelocityProfile(times, velocities), stamp, positions[-1],
                               start=max(stamp_ns(stamp), now), first_positions=positions[0])
        for dropped in [queued for queued in self._queued if queued.start >= trajectory.start]:
            self._publish_status(ExecutionStatus.STATE_ABORTED, "replaced before its start by a "
                                 "trajectory starting earlier", stamp=dropped.stamp)
        self._queued = [queued for queued in self._queued if queued.start < trajectory.start]
        self._queued.append(trajectory)
        if trajectory.start > now:
            self.get_logger().debug(f"a trajectory of {len(times)} points starts in "
                                    f"{(trajectory.start - now) / NS:.3f} s")
        self._start_due(now)

    def _start_due(self, now: int) -> None:
        """Start the queued trajectories whose start has come, each once the one executing has
        run exactly up to that start."""
        while self._queued and self._queued[0].start <= now:
            trajectory = self._queued.pop(0)
            if self.execution is not None:
                self._advance(self.execution, (trajectory.start - self.execution.start) / NS)
            self._begin(trajectory)

    def _begin(self, trajectory: Execution) -> None:
        """Execute ``trajectory`` from the state held (the one executing ends ABORTED, replaced);
        a start elsewhere is logged, a replacement's velocity jump reported."""
        velocities = trajectory.profile.velocity(0.0)
        replaced, jump = self.execution, np.abs(velocities - self.velocities)
        message = "executing"
        if replaced is not None:
            summary = replaced.snap_summary
            self._publish_status(ExecutionStatus.STATE_ABORTED, "replaced by a newer trajectory"
                                 + (f"; {summary}" if summary else ""), replaced)
            message += (f"; replaced a trajectory at its t = {replaced.elapsed:.3f} s, velocity "
                        f"jump {jump.max():.3g} ({joint_names(self.n_tubes)[int(np.argmax(jump))]}; "
                        "as the two trajectories command)")
        start_error = np.abs(trajectory.first_positions - self.joints).max()
        if start_error > START_MISMATCH_WARNING:
            self.get_logger().warning(
                f"trajectory starts {start_error:.3g} away from the current joint state; "
                "integrating its rates from the current state")
        self.execution, self.velocities = trajectory, velocities
        self.get_logger().info(f"{message}: {len(trajectory.profile.times)} points over "
                               f"{trajectory.profile.duration:.3g} s")
        self._publish_status(ExecutionStatus.STATE_EXECUTING, message, trajectory)

    def _integrate(self) -> None:
        """Start what is due, integrate the execution to the clock, then joint_states stamped
        with the time of the state."""
        now = self._now()
        self._start_due(now)
        self._state_time = now
        if self.execution is not None:
            self._advance(self.execution, (now - self.execution.start) / NS)
        self._joint_pub.publish(JointState(
            header=Header(stamp=ns_stamp(self._state_time),
                          frame_id=self.frame_id),
            name=joint_names(self.n_tubes), position=self.joints.tolist(),
            velocity=self.velocities.tolist()))

    def _advance(self, execution: Execution, t: float) -> None:
        """Integrate ``execution`` from its elapsed time to ``t`` (at most its end, which finishes
        it). A step whose state would not be finite (validation prevents it) aborts the
        trajectory and keeps the last state."""
        t0, t1 = execution.elapsed, min(t, execution.profile.duration)
        with np.errstate(over="ignore", invalid="ignore"):
            moved = self.joints + execution.profile.displacement(t0, t1)
            velocities = execution.profile.velocity(t1)
        if np.all(np.isfinite(moved)) and np.all(np.isfinite(velocities)):
            self.joints, names = clamp_joints(self.robot, moved)
            self.velocities = velocities
            execution.elapsed = t1
            self._state_time = execution.start + round(t1 * NS)
            self._report_clamps(execution, names)
            if t1 >= execution.profile.duration:
                self._finish(execution)
        else:
            self._stop(execution, f"the integration left the finite range at t = {t1:.3f} s; "
                       "holding the last finite state")

    def _now(self) -> int:
        return self.get_clock().now().nanoseconds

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
        self._follow(execution)
        snaps = f" ({execution.snap_summary})" if execution.snap_jumps else ""
        deviation = np.abs(self.joints - execution.final_positions)
        error = float(deviation.max())
        if error <= REACHED_TOLERANCE:
            message = f"trajectory completed{snaps}; max deviation from its last point {error:.3g}"
            (self.get_logger().warning if snaps else self.get_logger().info)(message)
            self._publish_status(ExecutionStatus.STATE_SUCCEEDED, message, execution)
            return
        joint = joint_names(self.n_tubes)[int(np.argmax(deviation))]
        cause = (f"clamped {sorted(execution.clamped)}" if execution.clamped
                 else "it did not start at the current state")
        message = (f"trajectory ended {error:.3g} away from its last point ({joint}; {cause}): "
                   f"not reached (tolerance {REACHED_TOLERANCE:g}){snaps}")
        self.get_logger().warning(message)
        self._publish_status(ExecutionStatus.STATE_ABORTED, message, execution)

    # ---- outputs ---------------------------------------------------------------------------------

    def _header(self) -> Header:
        return Header(stamp=self.get_clock().now().to_msg(), frame_id=self.frame_id)

    def _publish_status(self, state: int, message: str, execution: Execution | None = None,
                        stamp: Time | None = None) -> None:
        """ExecutionStatus of ``execution`` (progress, clamps, snaps), or of the trajectory
        ``stamp``; the stability margin of the equilibrium followed to the current state."""
        self._follow(execution)
        status = ExecutionStatus(header=self._header(), state=state, message=message,
                                 stability_margin=(float("nan") if self._backbone is None
                                                   else self._backbone.stability_margin),
                                 min_clearance=float("inf"))
        if execution is not None:
            status.trajectory_stamp = execution.stamp
            status.progress = execution.progress
            status.clamped = bool(execution.clamped)
            status.clamped_joints = sorted(execution.clamped)
            status.snap_count = len(execution.snap_jumps)
            status.snap_tip_jump = max(execution.snap_jumps, default=0.0)
            lowest = min(execution.lowest_margin, status.stability_margin)
            status.lowest_stability_margin = lowest if math.isfinite(lowest) else float("nan")
            status.min_clearance = execution.min_clearance
        elif stamp is not None:
            status.trajectory_stamp = stamp
        self._status_pub.publish(status)
        self._diagnostics.observe(status)

    def _visualize(self) -> None:
        """tip_pose and backbone markers of the current state; periodic status while executing."""
        execution = self.execution
        self._follow(execution)   # first, so that a snap is in this status
        if execution is not None:
            summary = execution.snap_summary
            self._publish_status(ExecutionStatus.STATE_EXECUTING,
                                 "executing" + (f"; {summary}" if summary else ""), execution)
        if self._backbone is None:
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

    def _follow(self, execution: Execution | None) -> None:
        """Follow the equilibrium from the last one to the current joint state by continuation
        (model.continuation.follow); each snap on the way is logged and counted in ``execution``.
        Without a last equilibrium (start, or forward kinematics failed): forward kinematics."""
        y = joints_to_controls(self.joints, self.n_tubes)
        if self._backbone is not None and np.array_equal(self._backbone.y, y):
            return
        try:
            if self._backbone is None:
                self._backbone = self.model.solve(y)
                self._track_clearance(execution)
                return
            followed = follow(self.model, self._backbone, y)
        except KinematicsError as exc:
            self.get_logger().warning(f"forward kinematics failed: {exc}",
                                      throttle_duration_sec=5.0)
            return
        self._backbone = followed.backbone
        if execution is not None:
            execution.lowest_margin = min(execution.lowest_margin, followed.lowest_margin)
        for snap in followed.snaps:
            self._report_snap(snap, execution)
        self._track_clearance(execution)

    def _track_clearance(self, execution: Execution | None) -> None:
        """During an execution, the followed backbone's clearance to the latest obstacle set."""
        try:
            scene = self.obstacles.current()
        except InvalidProblem:   # planner_node reports the invalid set
            return
        if execution is not None and len(scene):
            execution.min_clearance = min(execution.min_clearance, backbone_clearance(
                self.robot, scene, self._backbone).value)

    def _report_snap(self, snap: Snap, execution: Execution | None) -> None:
        when = "" if execution is None else f" at t = {execution.elapsed:.3f} s"
        self.get_logger().warning(
            f"snap{when}: the stable branch the robot was on ended (stability margin "
            f"{snap.before.stability_margin:.3g}) at y = {np.round(snap.controls, 4).tolist()}; "
            f"it jumped to another equilibrium (margin {snap.after.stability_margin:.3g}), the "
            f"tip by {snap.tip_jump:.3g} m")
        if execution is not None:
            execution.snap_jumps.append(snap.tip_jump)


def main(args=None) -> int:
    usage = usage_text("sim_node", __doc__.split("\n\n")[0], PARAMETERS, INTERFACES)
    return run_node(SimNode, usage, args)
