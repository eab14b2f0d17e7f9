"""Test traffic for the bag tests: one publisher per topic of the ROS graph contract
(doc/ARCHITECTURE.md, with its types and QoS), messages with distinct values, a recording of
them, and a comparison of decoded messages (rclpy, rosbags or mcap_ros2 objects) field by field
against the originals.
"""

from __future__ import annotations

import copy
import math
import numbers
from collections.abc import Callable, Sequence
from pathlib import Path as FilePath

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion, Vector3
from nav_msgs.msg import Path
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Header
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from ctcr_planner.bag.recorder import BagRecorder
from ctcr_planner.msg import ControlPoint, ExecutionStatus, PlanProgress, PlanRequest, PlanResult

N_TUBES = 3


REFERENCE_DEPTH = 1000   # the recorder's queue depth


def deep_queue(profile: QoSProfile, depth: int = REFERENCE_DEPTH) -> QoSProfile:
    """``profile`` (reliability, durability) with a queue as deep as the recorder's: a reference
    subscriber must not drop messages when its executor falls behind (a depth-1 topic would)."""
    profile = copy.copy(profile)
    profile.depth = depth
    return profile


def qos(depth: int, latched: bool = False) -> QoSProfile:
    """Reliable QoS of the contract; transient_local for the latched topics."""
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


def _header(i: int) -> Header:
    return Header(stamp=Time(sec=100 + i, nanosec=1000 * i), frame_id="ctcr_base")


def _pose(i: int) -> Pose:
    return Pose(position=Point(x=0.01 * i, y=-0.02, z=0.1 + 1e-3 * i),
                orientation=Quaternion(x=0.0, y=math.sin(0.1 * i), z=0.0, w=math.cos(0.1 * i)))


def control_points(m: int, i: int = 0) -> list[ControlPoint]:
    """m + 1 control points of a smooth plan (3 tubes, lengths within Table 1's limits)."""
    points = []
    for k in range(m + 1):
        t = k / m
        points.append(ControlPoint(
            t=t, segment_lengths=[0.03 + 0.04 * t, 0.05 + 0.01 * i, 0.06 - 0.02 * t],
            rotations=[0.5 * t, -0.4 * t + 0.1 * i, 0.3 * t * t],
            segment_length_rates=[0.04, 0.0, -0.02], rotation_rates=[0.5, -0.4, 0.6 * t]))
    return points


def _marker_array(i: int) -> MarkerArray:
    markers = [Marker(header=_header(i), action=Marker.DELETEALL)]
    for k in range(12):  # a MarkerArray of planner size: LINE_STRIPs of 60 points
        marker = Marker(header=_header(i), ns="backbone", id=k, type=Marker.LINE_STRIP,
                        color=ColorRGBA(r=0.85, g=0.1, b=0.1, a=0.35), lifetime=Duration(sec=0))
        marker.points = [Point(x=1e-3 * j, y=1e-4 * k, z=1e-3 * i) for j in range(60)]
        markers.append(marker)
    return MarkerArray(markers=markers)


def make_message(topic: str, i: int):
    """The i-th test message of ``topic`` (every field that matters differs between i)."""
    if topic in ("target_pose", "tip_pose"):
        return PoseStamped(header=_header(i), pose=_pose(i))
    if topic == "target_path":
        return Path(header=_header(i), poses=[PoseStamped(header=_header(j), pose=_pose(j))
                                              for j in range(i + 2)])
    if topic == "plan_request":
        return PlanRequest(request_id=f"req-{i}", header=_header(i),
                           target_position=Point(x=0.02, y=0.01 * i, z=0.2),
                           orientation_mode=PlanRequest.ORIENTATION_TANGENT,
                           target_tangent=Vector3(x=0.0, y=0.6, z=0.8), lambda0=1.0,
                           lambda3=1e-3 * (i + 1), intervals=10, initial_controls=[0.03, 0.05,
                           0.06, 0.0, 0.1, 0.0], time_limit=5.0 + i)
    if topic == "plan_progress":
        return PlanProgress(request_id=f"req-{i}", iteration=i, objective=1.0 / (i + 1),
                            constraint_violation=1e-6 * i, elapsed=0.01 * i)
    if topic == "plan_result":
        return PlanResult(request_id=f"req-{i}", header=_header(i), status=PlanResult.STATUS_SUCCEEDED,
                          message="ok", objective=0.5 + i, iterations=17 + i, solve_time=0.3,
                          n_tubes=N_TUBES, points=control_points(10, i))
    if topic == "planned_trajectory":
        return JointTrajectory(header=_header(i), joint_names=["tube1_extension", "tube1_rotation"],
                               points=[JointTrajectoryPoint(positions=[0.1 * j, 0.2 + i],
                                                            velocities=[0.1, 0.0],
                                                            time_from_start=Duration(sec=j))
                                       for j in range(4)])
    if topic in ("planned_backbone", "backbone"):
        return _marker_array(i)
    if topic == "joint_states":
        return JointState(header=_header(i), name=["tube1_extension", "tube1_rotation"],
                          position=[0.1 + i, -0.3], velocity=[0.0, 0.01 * i])
    if topic == "execution_status":
        return ExecutionStatus(header=_header(i), state=ExecutionStatus.STATE_EXECUTING,
                               message=f"step {i}", trajectory_stamp=Time(sec=i), progress=0.1 * i,
                               clamped=bool(i % 2), clamped_joints=["tube2_rotation"] * (i % 2))
    raise KeyError(topic)


# topic -> (type, QoS) as in doc/ARCHITECTURE.md's ROS graph table
TOPICS = {
    "target_pose": (PoseStamped, qos(10)),
    "target_path": (Path, qos(10)),
    "plan_request": (PlanRequest, qos(10)),
    "plan_progress": (PlanProgress, qos(50)),
    "plan_result": (PlanResult, qos(10, latched=True)),
    "planned_trajectory": (JointTrajectory, qos(1, latched=True)),
    "planned_backbone": (MarkerArray, qos(1, latched=True)),
    "joint_states": (JointState, qos(10)),
    "backbone": (MarkerArray, qos(1)),
    "tip_pose": (PoseStamped, qos(10)),
    "execution_status": (ExecutionStatus, qos(10, latched=True)),
}

MESSAGES_PER_TOPIC = 3
EXCLUDE = ["^/rosout$", "^/parameter_events$", "^/diagnostics$"]


def record_traffic(ros, bag_dir: FilePath, per_topic: int = MESSAGES_PER_TOPIC, gap: float = 0.0,
                   topics: dict = TOPICS, message: Callable = make_message, recorder_node=None,
                   **recorder_options) -> dict[str, list]:
    """Publish ``per_topic`` messages (``message(topic, i)``) on every topic of ``topics`` into a
    recorder (on ``recorder_node``, default a new node) once it has subscribed or skipped each;
    returns the messages sent per topic of those it subscribed, after they are all written."""
    user = ros.node("user")
    publishers = {t: user.create_publisher(cls, t, q) for t, (cls, q) in topics.items()}
    recorder = BagRecorder(recorder_node or ros.node("recorder"), bag_dir, exclude=EXCLUDE,
                           discovery_period=0.05, **recorder_options)

    def decided() -> set[str]:
        return {t for t in topics if "/" + t in {*recorder.counts(), *recorder.skipped()}}
    assert ros.spin_until(lambda: decided() == set(topics)), recorder.counts()
    publishers = {t: p for t, p in publishers.items() if "/" + t in recorder.counts()}
    for pub in publishers.values():
        assert ros.wait_for_subscribers(pub), pub.topic_name
    sent = {t: [] for t in publishers}
    for i in range(per_topic):
        for topic, pub in publishers.items():
            msg = message(topic, i)
            pub.publish(msg)
            sent[topic].append(msg)
            ros.spin_for(gap) if gap else ros.executor.spin_once(timeout_sec=0)
    total = per_topic * len(publishers)
    assert ros.spin_until(lambda: recorder.message_count >= total), recorder.counts()
    recorder.close()
    return sent


def as_received(msg):
    """``msg`` as any subscriber receives it (float32 fields rounded to single precision)."""
    return deserialize_message(serialize_message(msg), type(msg))


def same_values(original, decoded) -> bool:
    """Whether a reader's decoded object holds exactly the values ``original`` was sent with."""
    reference = as_received(original)
    return plain(reference, decoded) == plain(reference, reference)


def plain(reference, other):
    """``other`` (any reader's decoded object) as plain Python data, shaped by the rclpy
    ``reference`` message's fields; compare with ``plain(reference, reference)``."""
    if hasattr(reference, "get_fields_and_field_types"):
        return {name: plain(getattr(reference, name), getattr(other, name))
                for name in reference.get_fields_and_field_types()}
    if isinstance(reference, str):
        return str(other)
    if isinstance(reference, (bool, np.bool_)):
        return bool(other)
    if isinstance(reference, numbers.Integral):
        return int(other)
    if isinstance(reference, numbers.Real):
        return float(other)
    if isinstance(reference, (bytes, bytearray)):
        return list(bytes(other))
    if isinstance(reference, (Sequence, np.ndarray)) or hasattr(reference, "tolist"):
        ref_list, other_list = list(reference), list(other)
        if len(ref_list) != len(other_list):
            return ("length", len(other_list))
        return [plain(r, o) for r, o in zip(ref_list, other_list)]
    return other
