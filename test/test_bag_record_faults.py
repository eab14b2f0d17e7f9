"""Recording under faults: topics whose types have no ``.msg`` (an ``.idl``-only package, packages
not on the ament path) are recorded from the definition that exists or skipped with a warning
each, and never cost a message of the good topics; a fault in one topic's callback leaves the
others recording; over a thousand messages none is lost; and the bag's times are rosbag2's
(publish_time = the publisher's send time, log_time = the receive time)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest
from bag_traffic import EXCLUDE, TOPICS, make_message, qos, record_traffic, same_values
from builtin_interfaces.msg import Time
from lifecycle_msgs.msg import State
from mcap.reader import make_reader
from rcl_interfaces.msg import Log
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from unique_identifier_msgs.msg import UUID

from ctcr_planner.bag.recorder import BagRecorder

IDL_ONLY = "unique_identifier_msgs"              # its share directory keeps only the .idl files
OFF_THE_PATH = ("rosgraph_msgs", "lifecycle_msgs")  # installed, but not on AMENT_PREFIX_PATH
BAD_TOPICS = {"uuid": (UUID, qos(10)), "clock": (Clock, qos(10)),
              "lifecycle_state": (State, qos(10, latched=True))}
MANY = 1200   # > 1000: a recorder dropping one message in 1000 loses at least one


def bad_message(topic: str, i: int):
    if topic == "uuid":
        return UUID(uuid=[(i + k) % 256 for k in range(16)])
    if topic == "clock":
        return Clock(clock=Time(sec=i, nanosec=7 * i))
    if topic == "lifecycle_state":
        return State(id=i % 256, label=f"state {i}")
    return make_message(topic, i)


@pytest.fixture
def broken_ament_path(tmp_path, monkeypatch):
    """AMENT_PREFIX_PATH = one prefix holding the venv's packages (linked) except OFF_THE_PATH,
    with IDL_ONLY's ``msg/`` reduced to its ``.idl`` files."""
    venv, prefix = Path(sys.prefix), tmp_path / "prefix"
    index = Path("share", "ament_index", "resource_index", "packages")
    (prefix / index).mkdir(parents=True)
    for marker in (venv / index).iterdir():
        package = marker.name
        if package in OFF_THE_PATH:
            continue
        (prefix / index / package).write_text("")
        if package == IDL_ONLY:
            (prefix / "share" / package / "msg").mkdir(parents=True)
            for idl in (venv / "share" / package / "msg").glob("*.idl"):
                (prefix / "share" / package / "msg" / idl.name).symlink_to(idl)
        elif (venv / "share" / package).exists():
            (prefix / "share" / package).symlink_to(venv / "share" / package)
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(prefix))


def rosout_warnings(ros) -> list[str]:
    """The texts of the warnings logged on /rosout from now on (filled while spinning)."""
    texts = []
    latched = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    ros.node("log_reader").create_subscription(
        Log, "/rosout", lambda m: texts.append(m.msg) if m.level >= Log.WARN else None, latched)
    return texts


def read_back(bag: Path) -> tuple[dict[str, list], dict[str, str]]:
    """Decoded messages per topic (rosbags, which reads ros2msg and ros2idl schemas) and each
    topic's schema encoding."""
    got, encodings = {}, {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for connection in reader.connections:
            encodings[connection.topic.lstrip("/")] = connection.msgdef.format.name
        for connection, _, raw in reader.messages():
            got.setdefault(connection.topic.lstrip("/"), []).append(
                reader.deserialize(raw, connection.msgtype))
    return got, encodings


@pytest.mark.parametrize("type_descriptions", [True, False],
                         ids=["type_descriptions", "files_only"])
def test_topics_without_msg_files_cost_no_message_of_the_good_topics(
        ros, tmp_path, broken_ament_path, type_descriptions):
    """With its type description service (the Jazzy default) the recorder has the .msg text of
    every type from its type support, also of those off the ament path or without .msg files.
    Without it, the idl-only type gets a ros2idl schema, and each topic off the path is skipped
    with its own warning. Either way every message of every other topic is in the bag, values
    intact."""
    warnings = rosout_warnings(ros)
    node = ros.node("recorder", parameter_overrides=[
        Parameter("start_type_description_service", value=type_descriptions)])
    bag = tmp_path / "faults"
    sent = record_traffic(ros, bag, topics={**TOPICS, **BAD_TOPICS}, message=bad_message,
                          recorder_node=node)
    skipped = set() if type_descriptions else {"clock", "lifecycle_state"}
    assert set(sent) == set(TOPICS) | set(BAD_TOPICS) - skipped
    got, encodings = read_back(bag)
    assert {t: len(v) for t, v in got.items()} == {t: len(v) for t, v in sent.items()}
    for topic, originals in sent.items():
        assert all(same_values(o, d) for o, d in zip(originals, got[topic])), topic
    assert encodings["uuid"] == ("MSG" if type_descriptions else "IDL")   # its .msg lives on there
    assert {encodings[t] for t in set(sent) - {"uuid"}} == {"MSG"}
    for topic in skipped:
        assert ros.spin_until(lambda: any(f"not recording /{topic}:" in w for w in warnings)), \
            warnings


def test_a_fault_in_one_topics_callback_leaves_the_others_recording(ros, tmp_path, monkeypatch):
    warnings = rosout_warnings(ros)
    recorder = BagRecorder(ros.node("recorder"), tmp_path / "fault", exclude=EXCLUDE,
                           discovery_period=0.05)
    register = recorder._register_channel

    def register_but_not_broken(topic):
        if topic.stats.name == "/broken":
            raise RuntimeError("planted fault")
        return register(topic)
    monkeypatch.setattr(recorder, "_register_channel", register_but_not_broken)
    user = ros.node("user")
    publishers = [user.create_publisher(String, name, 10) for name in ("broken", "fine")]
    assert ros.spin_until(lambda: len(recorder.counts()) == 2)
    for pub in publishers:
        assert ros.wait_for_subscribers(pub)
    for i in range(5):
        for pub in publishers:
            pub.publish(String(data=str(i)))
            ros.executor.spin_once(timeout_sec=0)
    assert ros.spin_until(lambda: recorder.counts()["/fine"] == 5
                          and any("cannot record /broken" in w for w in warnings)), warnings
    recorder.close()
    assert recorder.counts() == {"/broken": 0, "/fine": 5}


def bag_messages(bag: Path) -> list:
    with open(bag / f"{bag.name}_0.mcap", "rb") as f:
        return [message for _, _, message in make_reader(f).iter_messages(log_time_order=False)]


def test_none_of_1200_messages_is_lost_and_each_has_its_send_time(ros, tmp_path):
    """Every message, in order; publish_time within its publish call, log_time after it."""
    bag = tmp_path / "many"
    recorder = BagRecorder(ros.node("recorder"), bag, include=["^/many$"], discovery_period=0.05)
    pub = ros.node("user").create_publisher(String, "many", 1000)
    assert ros.spin_until(lambda: "/many" in recorder.counts()) and ros.wait_for_subscribers(pub)
    windows = []
    for i in range(MANY):
        before = time.time_ns()
        pub.publish(String(data=str(i)))
        windows.append((before, time.time_ns()))
        ros.executor.spin_once(timeout_sec=0)
    assert ros.spin_until(lambda: recorder.message_count >= MANY), recorder.counts()
    end = time.time_ns()
    recorder.close()
    messages = bag_messages(bag)
    assert [int(deserialize_message(m.data, String).data) for m in messages] == list(range(MANY))
    for (before, after), m in zip(windows, messages):
        assert before <= m.publish_time <= after and m.publish_time <= m.log_time <= end


def test_a_latched_message_keeps_its_send_time_and_is_logged_when_received(ros, tmp_path):
    """A transient_local message published before the recorder exists: rosbag2 writes the
    publisher's send time as publish_time and the (later) receive time as log_time."""
    pub = ros.node("user").create_publisher(String, "latched", qos(1, latched=True))
    before = time.time_ns()
    pub.publish(String(data="early"))
    published = time.time_ns()
    ros.spin_until(lambda: time.time_ns() > published)   # the clock has moved on
    started = time.time_ns()
    bag = tmp_path / "latched"
    recorder = BagRecorder(ros.node("recorder"), bag, include=["^/latched$"],
                           discovery_period=0.05)
    assert ros.spin_until(lambda: recorder.message_count == 1)
    recorder.close()
    [message] = bag_messages(bag)
    assert before <= message.publish_time <= published < started <= message.log_time
