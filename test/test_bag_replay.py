"""Replay: subscribers receive the recorded byte sequences per topic, in order, paced by the
recorded timing (scaled by the rate, checked on a stand-in clock), honouring start offset and
topic filter; bad bags are refused. How closely the real clock follows is bench/replay.py's."""

from __future__ import annotations

import functools
from types import SimpleNamespace

import pytest
from bag_traffic import TOPICS, deep_queue
from test_bag_record import record_traffic

from ctcr_planner.bag import replay
from ctcr_planner.bag.reader import Bag, BagError
from ctcr_planner.bag.replay import BagReplayer

GAP = 0.04               # s between published messages while recording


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


def test_replay_sends_the_same_bytes_in_order(ros, traffic_bag):
    topics = ["/" + t for t in TOPICS]
    recorded, sink, replayer = _play(ros, traffic_bag, topics, rate=2.0)
    for topic in topics:
        assert sink.received[topic] == [m.data for m in recorded[topic]], topic
    in_order = sorted((m for ms in recorded.values() for m in ms), key=lambda m: m.log_time)
    sent = sorted(sink.sent, key=lambda entry: entry[1])
    assert [t for t, _ in sent] == [m.topic for m in in_order]


class StandInClock:
    """The replayer's clock and stop event: time moves only by the replayer's waits and by
    ``publish_cost`` per publish (so a pacing that drifts by the time it spends shows)."""

    def __init__(self, publish_cost: float):
        self.now, self.publish_cost, self.sent = 1000.0, publish_cost, []

    def monotonic(self) -> float:
        return self.now

    def wait(self, seconds: float) -> bool:
        self.now += max(seconds, 0.0)
        return False   # never stopped

    def is_set(self) -> bool:
        return False

    def publisher(self, topic: str) -> SimpleNamespace:
        """A publisher of ``topic`` that notes (topic, data, time) of every publish."""
        def publish(data) -> None:
            self.sent.append((topic, data, self.now))
            self.now += self.publish_cost
        return SimpleNamespace(publish=publish)


def test_replay_sends_each_message_at_its_log_time_over_the_rate(ros, traffic_bag, monkeypatch):
    """Send time - first send time = (log time - first log time) / rate for every message, on a
    stand-in clock (no wall-clock bound)."""
    rate = 2.0
    clock = StandInClock(publish_cost=1e-3)   # below the recorded gaps over the rate
    replayer = BagReplayer(ros.node("replay"), traffic_bag, rate=rate)
    monkeypatch.setattr(replay, "time", clock)
    monkeypatch.setattr(replayer, "_stop", clock)
    replayer.publishers = {topic: clock.publisher(topic) for topic in replayer.publishers}
    recorded = list(Bag(traffic_bag).messages())
    assert replayer.play_once() == len(recorded)
    assert [(topic, data) for topic, data, _ in clock.sent] == [(m.topic, m.data) for m in recorded]
    sent = [at - clock.sent[0][2] for _, _, at in clock.sent]
    assert sent == pytest.approx([(m.log_time - recorded[0].log_time) / 1e9 / rate
                                  for m in recorded], abs=1e-9)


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
