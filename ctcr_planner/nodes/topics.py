"""Topic names and QoS of the ROS graph contract (doc/ARCHITECTURE.md), in one place.

Commands and streams are reliable + volatile, the planner's requests (topics and service) KEEP_ALL
(none is dropped); the planner's outputs and the execution status are
reliable + transient_local, so a late subscriber (RViz, a recorder) gets the last plan.
"""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def _profile(depth: int, latched: bool = False) -> QoSProfile:
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


def _requests() -> QoSProfile:
    """The planner's requests: reliable, volatile, KEEP_ALL. The middleware drops none of them (a
    full reader makes the writer resend later), so every one reaches the planner and gets its
    PlanResult; with depth 10, 188 of a burst of 200 were lost unanswered."""
    return QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


QOS = {
    "target_pose": _requests(),
    "target_path": _requests(),
    "plan_request": _requests(),
    "compute_plan": _requests(),   # the service (its requests and responses)
    "plan_progress": _profile(50),
    "plan_result": _profile(10, latched=True),
    "planned_trajectory": _profile(1, latched=True),
    "planned_backbone": _profile(1, latched=True),
    "joint_states": _profile(10),
    "backbone": _profile(1),
    "tip_pose": _profile(10),
    "execution_status": _profile(10, latched=True),
    "recording_status": _profile(1, latched=True),
    "diagnostics": _profile(10),   # /diagnostics, as diagnostic_updater publishes it
    "obstacles": _profile(1, latched=True),          # the latest scene (issue 21)
    "obstacle_markers": _profile(1, latched=True),
}

# recorder_node's RecordingStatus, private to the node: /recorder/status under its default name.
RECORDING_STATUS_TOPIC = "~/status"

# sim_node must not execute a stale plan when it starts: it subscribes the latched trajectory
# topic volatile (a volatile subscription matches a transient_local publisher). Depth 10: it takes
# every trajectory of a stream (streaming mode sends one per solve), since one that starts earlier
# than the next runs until that one starts, as the planner predicts.
EXECUTED_TRAJECTORY_QOS = _profile(10)

COMPUTE_PLAN_SERVICE = "compute_plan"
PLAN_ACTION = "plan"
