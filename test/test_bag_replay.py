"""Replay: subscribers receive the recorded byte sequences per topic, in order, with the recorded
timing (scaled by the rate), honouring start offset and topic filter; bad bags are refused."""

from __future__ import annotations

import functools
import statistics

import pytest
from bag_traffic import TOPICS, deep_queue
from test_bag_record import record_traffic

from ctcr_planner.bag.reader import Bag, BagError
from ctcr_planner.bag.replay import BagReplayer

GAP = 0.04               # s between published messages while recording
# Send time (the replayer's publish stamp) relative to the first message, against the bag's log
# time relative to its first, divided by the rate: the median error must be within
# TIMING_TOLERANCE, every error within LOAD_TOLERANCE (a replay thread starved by a loaded
# machine may be late now and then; a wrong rate or an accumulating delay is off by 0.4 s at the end).
TIMING_TOLERANCE = 0.025  # s
LOAD_TOLERANCE = 0.2      # s


class RawSink:
    """Raw subscriptions on the contract topics (``deep_queue`` of the contract QoS): the bytes per
    topic, and (topic, send time [s]) of every message (its source timestamp: when the replayer
    published it)."""

    def __init__(self, node, topics):
        self.received = {t: [] for t in topics}
        self.sent = []
        self._subs = [node.create_subscription(TOPICS[t.lstrip("/")][0], t,
                                               functools.partial(self._on, t),
                                               deep_queue(TOPICS[t.lstrip("/")][1]), raw=True)
                      for t in topics]

    def _on(self, topic, data, info):
        self.received[topic].append(bytes(data))
        self.sent.append((topic, info["source_timestamp"] / 1e9))

    @property
    def count(self) -> int:
        return len(self.sent)


def _record(ros, bag, **options):
    record_traffic(ros, bag, **options)
    contract = {"/" + t for t in TOPICS}
    for node in ros.nodes:   # the recorded publishers must not answer the replay's subscribers
        for pub in [p for p in node.publishers if p.topic_name in contract]:
            node.destroy_publisher(pub)
    return bag


@pytest.fixture
def traffic_bag(ros, tmp_path):
    """A bag of the contract traffic, twice per topic, GAP seconds between messages."""
    return _record(ros, tmp_path / "traffic", per_topic=2, gap=GAP)


@pytest.fixture
def small_bag(ros, tmp_path):
    """A bag of the contract traffic, once per topic, sent at once."""
    return _record(ros, tmp_path / "small", per_topic=1)


def _play(ros, bag, sink_topics, **options):
    recorded = {}
    for message in Bag(bag).messages():
        recorded.setdefault(message.topic, []).append(message)
    sink = RawSink(ros.node("sink"), sink_topics)
    replayer = BagReplayer(ros.node("replay"), bag, **options)
    replayer.start()
    assert ros.spin_until(replayer.done.is_set)
    ros.spin_until(lambda: sink.count >= replayer.published, timeout=2)
    replayer.stop()
    return recorded, sink, replayer


def test_replay_sends_the_same_bytes_in_order_with_the_recorded_timing(ros, traffic_bag):
    topics = ["/" + t for t in TOPICS]
    recorded, sink, replayer = _play(ros, traffic_bag, topics, rate=2.0)
    for topic in topics:
        assert sink.received[topic] == [m.data for m in recorded[topic]], topic
    in_order = sorted((m for ms in recorded.values() for m in ms), key=lambda m: m.log_time)
    sent = sorted(sink.sent, key=lambda entry: entry[1])
    assert [t for t, _ in sent] == [m.topic for m in in_order]
    errors = [(sent[k][1] - sent[0][1]) - (m.log_time - in_order[0].log_time) / 1e9 / 2.0
              for k, m in enumerate(in_order)]
    assert statistics.median(abs(e) for e in errors) < TIMING_TOLERANCE, errors
    assert max(abs(e) for e in errors) < LOAD_TOLERANCE, errors


def test_replay_topic_filter_and_start_offset(ros, traffic_bag):
    start = Bag(traffic_bag).start_ns
    skip = 0.5 * len(TOPICS) * GAP   # about the first half of the first round
    recorded, sink, replayer = _play(ros, traffic_bag, ["/target_pose", "/joint_states"],
                                     topics=["target_pose"], start_offset=skip, rate=4.0)
    expected = [m.data for m in recorded["/target_pose"] if m.log_time >= start + skip * 1e9]
    assert 0 < len(expected) < len(recorded["/target_pose"])
    assert sink.received["/target_pose"] == expected
    assert sink.received["/joint_states"] == []
    assert replayer.published == len(expected)


def test_replay_republishes_latched_topics_latched(ros, small_bag):
    replayer = BagReplayer(ros.node("replay"), small_bag, topics=["/plan_result"])
    replayer.start()
    assert ros.spin_until(replayer.done.is_set)
    late = RawSink(ros.node("late"), ["/plan_result"])   # joins after playback
    assert ros.spin_until(lambda: late.count == 1)


@pytest.mark.parametrize("options, message", [
    ({"topics": ["/nope"]}, "no messages on /nope"),
    ({"rate": 0.0}, "rate must be positive"),
    ({"start_offset": -1.0}, "start_offset"),
])
def test_replay_refuses_bad_options(ros, small_bag, options, message):
    with pytest.raises(BagError, match=message):
        BagReplayer(ros.node("replay"), small_bag, **options)
