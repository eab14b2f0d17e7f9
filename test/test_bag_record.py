"""Recording: every message of every project topic type lands in the bag exactly once, decodes to
the original values with two independent readers (rosbags, mcap_ros2), and the bag is laid out as
rosbag2's MCAP storage writes it (schemas, channel metadata, metadata.yaml v9)."""

from __future__ import annotations

import pytest
import yaml
from bag_traffic import EXCLUDE, TOPICS, make_message, record_traffic, same_values
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from ctcr_planner.bag.recorder import BagRecorder, TopicFilter
from ctcr_planner.bag.schema import message_schema

@pytest.fixture
def recorded(ros, tmp_path):
    """(bag directory, messages sent per topic) of one recording of the contract traffic."""
    bag = tmp_path / "traffic"
    return bag, record_traffic(ros, bag)


def test_rosbags_reads_every_message_once_with_original_values(recorded):
    bag, sent = recorded
    got = {t: [] for t in sent}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for connection, _, raw in reader.messages():
            got[connection.topic.lstrip("/")].append(reader.deserialize(raw, connection.msgtype))
    for topic, originals in sent.items():
        assert len(got[topic]) == len(originals), topic
        for original, decoded in zip(originals, got[topic]):
            assert same_values(original, decoded), topic


def test_mcap_ros2_decodes_every_message_once_with_original_values(recorded):
    bag, sent = recorded
    got = {t: [] for t in sent}
    with open(bag / "traffic_0.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            got[channel.topic.lstrip("/")].append((message, decoded))
    for topic, originals in sent.items():
        assert len(got[topic]) == len(originals), topic
        for original, (message, decoded) in zip(originals, got[topic]):
            assert message.publish_time <= message.log_time
            assert same_values(original, decoded), topic


def test_metadata_yaml_counts_and_topics_match(recorded):
    bag, sent = recorded
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["traffic_0.mcap"]
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert set(topics) == {"/" + t for t in sent}
    for topic, originals in sent.items():
        entry = topics["/" + topic]
        assert entry["message_count"] == len(originals)
        meta = entry["topic_metadata"]
        assert meta["type"] == TOPICS[topic][0].__module__.split(".")[0] + "/msg/" + \
            TOPICS[topic][0].__name__
        assert meta["type_description_hash"].startswith("RIHS01_")
        expected = "transient_local" if TOPICS[topic][1].durability.name == "TRANSIENT_LOCAL" \
            else "volatile"
        assert [q["durability"] for q in meta["offered_qos_profiles"]] == [expected]
    assert info["message_count"] == sum(len(v) for v in sent.values())
    assert info["files"][0]["message_count"] == info["message_count"]


def test_mcap_layout_is_rosbag2s(recorded):
    bag, sent = recorded
    with open(bag / "traffic_0.mcap", "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        header, summary = reader.get_header(), reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert header.profile == "ros2"
    assert summary.chunk_indexes, "chunked"
    schemas = {s.name: s for s in summary.schemas.values()}
    for schema in schemas.values():
        assert (schema.encoding, schema.data.decode()) == \
            ("ros2msg", message_schema(schema.name).text)
    assert "MSG: ctcr_planner/ControlPoint\n" in schemas["ctcr_planner/msg/PlanResult"].data.decode()
    for channel in summary.channels.values():
        assert channel.message_encoding == "cdr"
        assert yaml.safe_load(channel.metadata["offered_qos_profiles"])[0]["reliability"] == \
            "reliable"
        assert channel.metadata["topic_type_hash"].startswith("RIHS01_")
    stored = yaml.safe_load(metadata["rosbag2"]["serialized_metadata"])
    assert stored["message_count"] == sum(len(v) for v in sent.values())


def test_zstd_bag_reads_back(ros, tmp_path):
    bag = tmp_path / "zstd"
    sent = record_traffic(ros, bag, per_topic=1, compression="zstd", chunk_size=4096)
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        assert sum(1 for _ in reader.messages()) == len(sent)
        assert all(c.msgcount == 1 for c in reader.connections)


def test_topic_filter():
    keep = TopicFilter(include=["^/plan_"], exclude=["progress"])
    assert keep("/plan_result") and keep("/plan_request")
    assert not keep("/plan_progress") and not keep("/joint_states")
    assert TopicFilter()("/anything")
    assert not TopicFilter()("/plan/_action/feedback")   # hidden, as rosbag2 without
    assert TopicFilter(include=["_action"])("/plan/_action/feedback")   # --include-hidden-topics


def test_recorder_subscribes_late_topics_and_gets_latched_messages(ros, tmp_path):
    recorder = BagRecorder(ros.node("recorder"), tmp_path / "late", exclude=EXCLUDE,
                           discovery_period=0.05)
    ros.spin_for(0.2)
    cls, qos = TOPICS["plan_result"]
    pub = ros.node("late").create_publisher(cls, "plan_result", qos)
    pub.publish(make_message("plan_result", 7))  # before the recorder knows the topic
    assert ros.spin_until(lambda: recorder.counts().get("/plan_result") == 1)
    recorder.close()


def test_existing_bag_directory_is_refused(ros, tmp_path):
    with pytest.raises(FileExistsError):
        BagRecorder(ros.node("recorder"), tmp_path)


def test_recorder_node_reports_its_counts_on_its_status_topic_and_does_not_record_it(ros, tmp_path):
    """RecordingStatus on /recorder/status follows the messages written per topic, is latched
    (a late subscriber gets the last one), is not itself in the bag, and says finished at the end."""
    from rclpy.parameter import Parameter
    from std_msgs.msg import String

    from ctcr_planner.msg import RecordingStatus
    from ctcr_planner.nodes.recorder_node import RecorderNode
    from ctcr_planner.nodes.topics import QOS

    bag = tmp_path / "bag"
    recorder = ros.add(RecorderNode(context=ros.context, parameter_overrides=[
        Parameter("bag", value=str(bag)), Parameter("discovery_period", value=0.05),
        Parameter("status_period", value=0.05), Parameter("exclude", value=EXCLUDE)]))
    user = ros.node("user")
    chatter = user.create_publisher(String, "chatter", 10)
    assert ros.spin_until(lambda: "/chatter" in recorder.recorder.counts())
    assert ros.wait_for_subscribers(chatter)
    for i in range(4):
        chatter.publish(String(data=f"m{i}"))
    assert ros.spin_until(lambda: recorder.recorder.message_count == 4)
    statuses = []   # subscribed only now: the latched status arrives all the same
    user.create_subscription(RecordingStatus, "/recorder/status", statuses.append,
                             QOS["recording_status"])
    assert ros.spin_until(lambda: statuses and statuses[-1].message_count == 4), statuses
    last = statuses[-1]
    assert dict(zip(last.topics, last.message_counts)) == {"/chatter": 4}
    assert last.bag == str(bag) and not last.finished
    count = len(statuses)
    ros.spin_for(0.3)   # nothing new recorded, no new status (a recorded status would be news)
    assert len(statuses) == count, [s.message_count for s in statuses]
    assert "/recorder/status" not in recorder.recorder.counts()
    ros.executor.remove_node(recorder)
    ros.nodes.remove(recorder)
    recorder.destroy_node()
    assert ros.spin_until(lambda: len(statuses) > count), "no final status"
    assert statuses[-1].finished and statuses[-1].message_count == 4
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert [t["topic_metadata"]["name"] for t in info["topics_with_message_count"]] == ["/chatter"]
