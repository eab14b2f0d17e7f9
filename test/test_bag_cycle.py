"""A real plan-and-execute cycle (planner_node, sim_node and the recorder in one executor):
everything published is in the bag exactly once and decodes to the original values with rosbags
and mcap_ros2; replaying only the request makes a fresh planner produce the same plan again; the
plot verb turns the bag into the paper's figures.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from bag_traffic import deep_queue, same_values
from conftest import make_harness
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from ctcr_planner.__main__ import main as cli
from ctcr_planner.bag.cli import default_robot_file
from ctcr_planner.bag.plots import load_plan, plan_margins, tangent_target, tip_tangent_angles
from ctcr_planner.bag.reader import Bag
from ctcr_planner.bag.recorder import BagRecorder
from ctcr_planner.bag.replay import BagReplayer
from ctcr_planner.bag.schema import message_class
from ctcr_planner.msg import ExecutionStatus, PlanRequest, PlanResult
from ctcr_planner.nodes.planner_node import PlannerNode
from ctcr_planner.nodes.sim_node import PAPER_INITIAL_CONTROLS, SimNode
from ctcr_planner.nodes.topics import QOS

# Every test shares the ``cycle`` fixture: one xdist worker runs them all (conftest).
pytestmark = pytest.mark.xdist_group("bag_cycle")

PLANNER_PARAMS = [Parameter("intervals", value=5), Parameter("trajectory_duration", value=0.5)]
SOLVE_TIMEOUT = 60.0
# Topics published once per event (exactly equal in bag and subscriber) and periodic streams
# (the bag holds a contiguous run of them: it subscribes only after discovering the publisher).
EVENTS = ["/plan_request", "/plan_progress", "/plan_result", "/planned_trajectory",
          "/planned_backbone", "/execution_status"]
STREAMS = ["/joint_states", "/tip_pose", "/backbone"]
TYPES = {"/plan_request": "ctcr_planner/msg/PlanRequest",
         "/plan_progress": "ctcr_planner/msg/PlanProgress",
         "/plan_result": "ctcr_planner/msg/PlanResult",
         "/planned_trajectory": "trajectory_msgs/msg/JointTrajectory",
         "/planned_backbone": "visualization_msgs/msg/MarkerArray",
         "/execution_status": "ctcr_planner/msg/ExecutionStatus",
         "/joint_states": "sensor_msgs/msg/JointState", "/tip_pose": "geometry_msgs/msg/PoseStamped",
         "/backbone": "visualization_msgs/msg/MarkerArray"}


def tangent_request() -> PlanRequest:
    """Paper 6.1's target with a tip tangent target in the tangent form (11) of M1 (penalty mode:
    the tip ends within 2 cm, SUCCEEDED; as a reach constraint this tangent is 1.3 deg out of reach)."""
    request = PlanRequest(request_id="cycle", orientation_mode=PlanRequest.ORIENTATION_TANGENT,
                          lambda0=400.0, lambda2=50.0, lambda3=5.0, lambda_orientation=0.1,
                          intervals=5, length_unit=0.1, position_tolerance=0.02,
                          terminal_mode=PlanRequest.TERMINAL_PENALTY,
                          initial_controls=PAPER_INITIAL_CONTROLS, time_limit=60.0)
    request.header.frame_id = "ctcr_base"
    request.target_position.x, request.target_position.z = -0.04, 0.10
    request.target_tangent.x, request.target_tangent.z = -0.6, 0.8
    return request


class RawListener:
    """Raw subscriptions on the given topics (``deep_queue`` of the contract QoS: the depth-1
    /backbone stream dropped messages when the executor fell behind); the received bytes in order."""

    def __init__(self, node, topics):
        self.received = {t: [] for t in topics}
        for t in topics:
            node.create_subscription(message_class(TYPES[t]), t,
                                     lambda data, t=t: self.received[t].append(bytes(data)),
                                     deep_queue(QOS[t.lstrip("/")]), raw=True)

    def decoded(self, topic: str) -> list:
        return [deserialize_message(b, message_class(TYPES[topic])) for b in self.received[topic]]


def record_cycle(ros, bag_dir):
    """Run one request through planner and sim while recording; the listener and the result."""
    recorder = BagRecorder(ros.node("recorder"), bag_dir, discovery_period=0.05,
                           exclude=["^/rosout$", "^/parameter_events$", "^/diagnostics$"])
    user = ros.node("user")
    listener = RawListener(user, EVENTS + STREAMS)
    ros.add(PlannerNode(context=ros.context, parameter_overrides=PLANNER_PARAMS))
    ros.add(SimNode(context=ros.context, parameter_overrides=[Parameter("rate_hz", value=100.0)]))
    requests = user.create_publisher(PlanRequest, "plan_request", QOS["plan_request"])
    wanted = set(EVENTS + STREAMS)
    assert ros.spin_until(lambda: wanted <= set(recorder.counts())), recorder.counts()
    assert ros.spin_until(lambda: all(user.count_subscribers(t) >= 2 for t in wanted))
    requests.publish(tangent_request())
    results = listener.received["/plan_result"]
    assert ros.spin_until(lambda: results, SOLVE_TIMEOUT), "no plan_result"
    result = deserialize_message(results[0], PlanResult)
    assert result.status == PlanResult.STATUS_SUCCEEDED, result.message
    statuses = listener.received["/execution_status"]
    assert ros.spin_until(lambda: deserialize_message(statuses[-1], ExecutionStatus).state
                          == ExecutionStatus.STATE_SUCCEEDED, 10.0)
    ros.spin_for(0.3)
    recorder.close()
    ros.spin_for(0.2)   # the listener takes what was published before the close (the streams go on)
    return listener, result


@pytest.fixture(scope="module")
def cycle(tmp_path_factory):
    """(bag, listener, result) of one recorded plan-and-execute cycle, shared by this module."""
    bag = tmp_path_factory.mktemp("cycle") / "cycle"
    harness = make_harness()
    try:
        listener, result = record_cycle(harness, bag)
    finally:
        harness.close()
    return bag, listener, result


def _recorded_bytes(bag) -> dict[str, list[bytes]]:
    recorded = {}
    for message in Bag(bag).messages():
        recorded.setdefault(message.topic, []).append(message.data)
    return recorded


def _assert_contiguous(recorded: list[bytes], received: list[bytes], topic: str) -> None:
    """The bag holds a gap-free, duplicate-free run of what the subscriber received."""
    assert len(recorded) >= 5, topic
    start = received.index(recorded[0]) if recorded[0] in received else None
    if start is None:   # the listener matched later than the recorder: check the other way
        offset = recorded.index(received[0])
        assert received[:len(recorded) - offset] == recorded[offset:], topic
    else:
        assert received[start:start + len(recorded)] == recorded, topic


def test_cycle_bag_holds_every_message_exactly_once(cycle):
    bag, listener, _ = cycle
    recorded = _recorded_bytes(bag)
    assert set(recorded) == set(EVENTS + STREAMS)
    for topic in EVENTS:
        assert recorded[topic] == listener.received[topic], topic
    for topic in STREAMS:
        _assert_contiguous(recorded[topic], listener.received[topic], topic)
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in info["topics_with_message_count"]}
    assert counts == {t: len(v) for t, v in recorded.items()}
    assert info["message_count"] == sum(counts.values())


def _expected(listener, bag) -> dict[str, list]:
    """The listener's decoded messages that the bag holds (all events; the streams' run)."""
    recorded = _recorded_bytes(bag)
    return {t: [deserialize_message(b, message_class(TYPES[t])) for b in recorded[t]]
            for t in recorded} | {t: listener.decoded(t) for t in EVENTS}


def test_cycle_bag_decodes_to_the_original_values_with_rosbags(cycle):
    bag, listener, _ = cycle
    expected = _expected(listener, bag)
    got = {t: [] for t in expected}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == \
            {t: len(v) for t, v in expected.items()}
        for connection, _, raw in reader.messages():
            got[connection.topic].append(reader.deserialize(raw, connection.msgtype))
    for topic, originals in expected.items():
        assert len(got[topic]) == len(originals), topic
        assert all(same_values(o, d) for o, d in zip(originals, got[topic])), topic


def test_cycle_bag_decodes_to_the_original_values_with_mcap_ros2(cycle):
    bag, listener, _ = cycle
    expected = _expected(listener, bag)
    got = {t: [] for t in expected}
    with open(bag / "cycle_0.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, _, decoded in reader.iter_decoded_messages(log_time_order=True):
            got[channel.topic].append(decoded)
    for topic, originals in expected.items():
        assert len(got[topic]) == len(originals), topic
        assert all(same_values(o, d) for o, d in zip(originals, got[topic])), topic


def test_replaying_the_request_makes_the_same_plan(ros, cycle):
    bag, _, recorded_result = cycle
    ros.add(PlannerNode(context=ros.context, parameter_overrides=PLANNER_PARAMS))
    results = []
    ros.node("user").create_subscription(PlanResult, "plan_result", results.append,
                                         QOS["plan_result"])
    replayer = BagReplayer(ros.node("replay"), bag, topics=["/plan_request"])
    replayer.start()
    assert ros.spin_until(lambda: results, SOLVE_TIMEOUT), "no plan_result after replay"
    replayer.stop()
    result = results[0]
    assert result.request_id == recorded_result.request_id
    assert result.status == recorded_result.status
    assert result.objective == pytest.approx(recorded_result.objective, rel=1e-9)
    controls = [np.concatenate([p.segment_lengths, p.rotations]) for p in result.points]
    expected = [np.concatenate([p.segment_lengths, p.rotations]) for p in recorded_result.points]
    np.testing.assert_allclose(controls, expected, atol=1e-9)


def test_tangent_angle_of_the_figure_ends_at_the_planners_tip_tangent_error(cycle):
    bag, _, result = cycle
    data = load_plan(Bag(bag))
    target = tangent_target(data)
    np.testing.assert_allclose(target, [-0.6, 0.0, 0.8])
    angles = tip_tangent_angles(data.result, default_robot_file(), target)
    assert len(angles) == len(result.points)
    assert angles[-1] == pytest.approx(result.tip_tangent_error, abs=1e-3)
    assert angles[0] > angles[-1] + 0.1   # the plan turns the tip towards the target


def test_the_margins_the_sim_reported_follow_the_plans_margins(cycle):
    """The execution_status of the executed plan carries the simulator's stability margin at its
    progress t; the margin figure's continuation of the planned controls agrees with it."""
    bag, _, result = cycle
    data = load_plan(Bag(bag))
    margins = plan_margins(data.result, default_robot_file())
    executed = [s for s in data.executed if s.state == ExecutionStatus.STATE_EXECUTING]
    assert len(executed) >= 3 and result.stability_margin > 0
    for status in executed:
        expected = np.interp(status.progress, margins.step_t, margins.steps,
                             left=margins.nodes[0])
        assert status.stability_margin == pytest.approx(expected, abs=0.01), status.progress
    assert min(margins.nodes) == pytest.approx(result.stability_margin, abs=0.01)


def test_plot_verb_writes_the_papers_figures_from_the_cycle_bag(cycle, tmp_path, capsys):
    import matplotlib.image

    bag, _, _ = cycle
    assert cli(["plot", str(bag), "-o", str(tmp_path)]) == 0
    names = {"backbone_evolution.png", "controls.png", "tip_tangent_angle.png",
             "stability_margin.png"}
    assert {p.name for p in tmp_path.glob("*.png")} == names
    assert set(capsys.readouterr().out.split()) == {str(tmp_path / n) for n in names}
    for name in names:
        image = matplotlib.image.imread(tmp_path / name)
        assert image.shape[0] >= 600 and image.shape[1] >= 1000, name
        rgb = np.round(image[..., :3] * 255).astype(np.uint32)
        colours = np.unique(rgb[..., 0] << 16 | rgb[..., 1] << 8 | rgb[..., 2])
        assert len(colours) > 50, name            # not a blank or single-colour canvas
        assert (image[..., :3] < 0.5).mean() > 0.005, name   # something is drawn
