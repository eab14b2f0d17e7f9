"""The demo node's endpoints: the plan_request and obstacles publishers and the subscriptions whose
messages the demo follows (solver progress, result, trajectory, execution status, the recorder's
status, the planner's obstacle markers), counting what arrives on each topic."""

from __future__ import annotations

from dataclasses import dataclass, field

from .domain import RECORDER_NAME


@dataclass
class Observed:
    """What the demo node received: the messages it uses, and how many arrived on each topic."""

    progress: list = field(default_factory=list)
    result: object = None
    trajectory: object = None
    statuses: list = field(default_factory=list)
    recording: object = None        # the recorder's latest RecordingStatus
    obstacle_markers: object = None  # the planner's latest obstacle markers (it took the scene)
    counts: dict = field(default_factory=dict)   # topic -> messages received


def unrecorded_topics(received: dict[str, int], recording) -> list[str]:
    """Topics of ``received`` (name -> messages the demo got) on which the recorder's
    RecordingStatus ``recording`` (None: none yet) counts fewer messages. The demo and the recorder
    subscribe before any of the nodes' publishers exist, so the recorder must get at least as many."""
    recorded = dict(zip(recording.topics, recording.message_counts)) if recording is not None else {}
    return [topic for topic, count in sorted(received.items())
            if recorded.get("/" + topic, 0) < count]


def same_stamp(a, b) -> bool:
    return a.sec == b.sec and a.nanosec == b.nanosec


class DemoEndpoints:
    """Publisher and subscriptions of the demo node, filling :attr:`observed`. Only the PlanResult
    of :attr:`request_id` (set before the request is sent) is kept."""

    def __init__(self, node):
        from trajectory_msgs.msg import JointTrajectory

        from visualization_msgs.msg import MarkerArray

        from ctcr_planner.msg import (ExecutionStatus, ObstacleSet, PlanProgress, PlanRequest,
                                      PlanResult, RecordingStatus)
        from ctcr_planner.nodes.topics import QOS, RECORDING_STATUS_TOPIC

        self.observed = obs = Observed()
        self.request_id: str | None = None
        recording_status = f"/{RECORDER_NAME}/{RECORDING_STATUS_TOPIC.removeprefix('~/')}"
        self.request_publisher = node.create_publisher(PlanRequest, "plan_request",
                                                       QOS["plan_request"])
        self.obstacle_publisher = node.create_publisher(ObstacleSet, "obstacles", QOS["obstacles"])
        self.obstacle_markers = node.create_subscription(
            MarkerArray, "obstacle_markers", lambda msg: setattr(obs, "obstacle_markers", msg),
            QOS["obstacle_markers"])

        def create(msg_type, topic, callback):
            def counted(msg):
                obs.counts[topic] = obs.counts.get(topic, 0) + 1
                callback(msg)
            return node.create_subscription(msg_type, topic, counted, QOS[topic])

        self.subscriptions = {
            "plan_progress": create(PlanProgress, "plan_progress", obs.progress.append),
            "plan_result": create(PlanResult, "plan_result", self._on_result),
            "planned_trajectory": create(JointTrajectory, "planned_trajectory", self._on_trajectory),
            "execution_status": create(ExecutionStatus, "execution_status", obs.statuses.append),
            "recording_status": node.create_subscription(
                RecordingStatus, recording_status,
                lambda msg: setattr(obs, "recording", msg), QOS["recording_status"]),
        }

    def _on_result(self, msg) -> None:
        if self.observed.result is None and msg.request_id == self.request_id:
            self.observed.result = msg

    def _on_trajectory(self, msg) -> None:
        self.observed.trajectory = msg
