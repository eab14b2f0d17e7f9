"""Record ROS 2 topics as raw CDR into a rosbag2-compatible MCAP bag.

A bag is a directory ``<bag>/`` holding ``<bag>_0.mcap`` and ``metadata.yaml``, written as Jazzy's
rosbag2 MCAP storage writes them: profile ``ros2``, one ``ros2msg`` schema per type (``ros2idl``
where the type has no ``.msg``, see schema.py), one ``cdr`` channel per topic with
``offered_qos_profiles`` and ``topic_type_hash``, receive time as log time, send time as publish
time, and the ``rosbag2`` metadata record.

One topic cannot stop the others: a topic whose type has no Python class or no definition is
skipped with a warning naming it (each such topic, again if its types change), and a message
that cannot be written is counted and logged for its topic while every other topic goes on.

Durability: every byte the MCAP writer emits goes straight to the operating system, and the
writer emits a chunk only when it closes (full, or ``flush_period`` old). A recorder that is
killed loses at most its open chunk; ``Bag(path, recover=True)`` (ctcr_planner.bag.reader) or
any non-seeking MCAP reader reads the complete ones. Subscriptions keep ``queue_depth`` messages
(keep-last) so that bursts are not dropped on the reader side.
"""

from __future__ import annotations

import functools
import re
import threading
from dataclasses import dataclass
from pathlib import Path

from mcap.writer import CompressionType, Writer
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .metadata import TopicStats, bag_metadata, write_metadata_file
from .qos import dump_yaml, qos_list_yaml
from .schema import (UnknownTypeError, first_source, message_class, message_schema,
                     node_type_sources, share_source)

COMPRESSION = {"none": CompressionType.NONE, "zstd": CompressionType.ZSTD}
LIBRARY = "ctcr_planner recorder (mcap-python)"


class _ImmediateFile:
    """A binary file whose writes reach the operating system at once (the writer sees no buffer)."""

    def __init__(self, path: Path):
        self._file = open(path, "xb")

    def write(self, data) -> int:
        written = self._file.write(data)
        self._file.flush()
        return written

    def tell(self) -> int:
        return self._file.tell()

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        self._file.close()


class TopicFilter:
    """Which topics to record: matching any ``include`` regex (all if none), and no ``exclude``;
    hidden topics (a name part starting with ``_``, e.g. an action's ``/plan/_action/feedback``)
    only if an ``include`` names them, as rosbag2 records without ``--include-hidden-topics``."""

    def __init__(self, include=(), exclude=()):
        self._include = [re.compile(p) for p in include if p]
        self._exclude = [re.compile(p) for p in exclude if p]

    def __call__(self, topic: str) -> bool:
        if self._include and not any(p.search(topic) for p in self._include):
            return False
        if not self._include and any(part.startswith("_") for part in topic.split("/")):
            return False
        return not any(p.search(topic) for p in self._exclude)


@dataclass
class _Topic:
    stats: TopicStats
    subscription: object
    schema_id: int
    channel_id: int | None = None
    failed: int = 0   # messages that could not be written


def subscription_qos(offered: list[QoSProfile], depth: int) -> QoSProfile:
    """A QoS that matches every offered publisher QoS and gets latched messages where all latch."""
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth)
    reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
    latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    qos.reliability = ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT
    qos.durability = DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE
    return qos


class BagRecorder:
    """Records the topics a node sees into a new bag directory, until :meth:`close`.

    The node is the caller's (it must be spun by an executor); the recorder adds subscriptions
    and timers to it. Topics are discovered at once and then every ``discovery_period`` seconds;
    only topics with at least one publisher and a single type are subscribed.
    """

    def __init__(self, node, bag_dir, *, include=(), exclude=(), compression: str = "none",
                 chunk_size: int = 1 << 20, discovery_period: float = 1.0,
                 flush_period: float = 1.0, queue_depth: int = 1000):
        if compression not in COMPRESSION:
            raise ValueError(f"compression must be one of {sorted(COMPRESSION)}, not {compression!r}")
        self.node = node
        self.bag_dir = Path(bag_dir)
        self.mcap_path = self.bag_dir / f"{self.bag_dir.name}_0.mcap"
        self._filter = TopicFilter(include, exclude)
        self._depth = queue_depth
        self._topics: dict[str, _Topic] = {}
        self._skipped: dict[str, tuple[str, ...]] = {}   # topic -> its types when skipped
        self._schemas: dict[str, int] = {}
        self._lock = threading.Lock()
        self._first_ns = self._last_ns = 0
        self._count = 0
        self._unflushed = False
        self._closed = False
        self._log = node.get_logger()
        self.bag_dir.mkdir(parents=True, exist_ok=False)
        self._file = _ImmediateFile(self.mcap_path)
        self._writer = Writer(self._file, chunk_size=chunk_size,
                              compression=COMPRESSION[compression])
        self._writer.start(profile="ros2", library=LIBRARY)
        self._timers = [node.create_timer(discovery_period, self.discover)]
        if flush_period > 0:
            self._timers.append(node.create_timer(flush_period, self.flush))
        self._log.info(f"recording to {self.mcap_path} (compression {compression}, "
                       f"chunk size {chunk_size} B)")
        self.discover()

    @property
    def message_count(self) -> int:
        """Messages written so far, all topics."""
        return self._count

    @property
    def dropped_count(self) -> int:
        """Messages received but not written (their write failed), all topics."""
        return sum(t.failed for t in self._topics.values())

    def counts(self) -> dict[str, int]:
        """Messages written so far per subscribed topic."""
        return {name: t.stats.message_count for name, t in self._topics.items()}

    def skipped(self) -> list[str]:
        """Topics left out (no single type, or a type without a class or definition)."""
        return list(self._skipped)

    def discover(self) -> None:
        """Subscribe to every wanted topic of the graph that is not subscribed yet."""
        if self._closed:
            return
        for topic, types in self.node.get_topic_names_and_types():
            types = tuple(types)
            if topic in self._topics or self._skipped.get(topic) == types or \
                    not self._filter(topic):
                continue
            if len(types) != 1:
                self._skip(topic, types, f"several types {list(types)}")
                continue
            publishers = self.node.get_publishers_info_by_topic(topic)
            if publishers:
                self._subscribe(topic, types[0], publishers)

    def _skip(self, topic: str, types: tuple[str, ...], reason: str) -> None:
        """Leave ``topic`` out until its types change, with a warning."""
        self._skipped[topic] = types
        self._log.warning(f"not recording {topic}: {reason}")

    def _subscribe(self, topic: str, type_name: str, publishers) -> None:
        try:
            msg_type = message_class(type_name)
        except UnknownTypeError as exc:
            self._skip(topic, (type_name,), str(exc))
            return
        qos = subscription_qos([i.qos_profile for i in publishers], self._depth)
        # subscribed first: the node's type description service then holds the type's sources
        sub = self.node.create_subscription(
            msg_type, topic, functools.partial(self._on_message, topic), qos, raw=True)
        try:
            schema_id = self._schema_id(type_name, str(publishers[0].topic_type_hash))
        except UnknownTypeError as exc:
            self.node.destroy_subscription(sub)
            self._skip(topic, (type_name,), str(exc))
            return
        self._topics[topic] = _Topic(TopicStats(topic, type_name), sub, schema_id)
        self._skipped.pop(topic, None)
        self._log.info(f"recording {topic} [{type_name}] ({qos.reliability.name.lower()}, "
                       f"{qos.durability.name.lower()})")

    def _schema_id(self, type_name: str, type_hash: str) -> int:
        """The MCAP schema of ``type_name`` (registered once per type)."""
        if type_name not in self._schemas:
            source = first_source(share_source,
                                  node_type_sources(self.node, type_name, type_hash))
            schema = message_schema(type_name, source)
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding=schema.encoding, data=schema.text.encode("utf-8"))
        return self._schemas[type_name]

    def _register_channel(self, topic: _Topic) -> int:
        stats = topic.stats
        infos = self.node.get_publishers_info_by_topic(stats.name)
        stats.offered_qos = [i.qos_profile for i in infos]
        stats.type_hash = str(infos[0].topic_type_hash) if infos else ""
        return self._writer.register_channel(
            topic=stats.name, message_encoding="cdr", schema_id=topic.schema_id,
            metadata={"offered_qos_profiles": qos_list_yaml(stats.offered_qos),
                      "topic_type_hash": stats.type_hash})

    def _on_message(self, topic_name: str, data: bytes, info) -> None:
        with self._lock:
            if self._closed:
                return
            topic = self._topics[topic_name]
            try:
                self._write(topic, data, info)
            except Exception as exc:   # one topic's fault must not end the spin of all
                topic.failed += 1
                if topic.failed == 1:
                    self._log.error(f"cannot record {topic_name}: {exc!r} (its further "
                                    "failures are counted; the other topics go on)")

    def _write(self, topic: _Topic, data: bytes, info) -> None:
        """Write one message: log time = receive time, publish time = the publisher's send time
        (rmw MessageInfo, as rosbag2's recorder takes them)."""
        if topic.channel_id is None:
            topic.channel_id = self._register_channel(topic)
        received = info["received_timestamp"]
        self._writer.add_message(channel_id=topic.channel_id, log_time=received,
                                 publish_time=info["source_timestamp"], data=bytes(data))
        self._first_ns = min(self._first_ns, received) if self._count else received
        self._last_ns = max(self._last_ns, received)
        self._count += 1
        topic.stats.message_count += 1
        self._unflushed = True

    def flush(self) -> None:
        """Close the open chunk now (a crash after this loses nothing written so far)."""
        with self._lock:
            if self._unflushed and not self._closed:
                self._writer.flush()
                self._unflushed = False

    def metadata(self) -> dict:
        """The bag's rosbag2 metadata as of now."""
        stats = [t.stats for t in self._topics.values()]
        return bag_metadata(self.mcap_path.name, stats, self._first_ns, self._last_ns)

    def close(self) -> None:
        """Stop recording and finish the bag (MCAP summary, metadata record, metadata.yaml)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        for timer in self._timers:
            self.node.destroy_timer(timer)
        for topic in self._topics.values():
            self.node.destroy_subscription(topic.subscription)
        metadata = self.metadata()
        self._writer.add_metadata("rosbag2", {"serialized_metadata": dump_yaml(metadata)})
        self._writer.finish()
        self._file.close()
        write_metadata_file(self.bag_dir, metadata)
        per_topic = ", ".join(f"{n}: {c}" for n, c in self.counts().items()) or "no topics"
        failed = "".join(f"; {t.stats.name}: {t.failed} messages could not be written"
                         for t in self._topics.values() if t.failed)
        skipped = f"; not recorded: {', '.join(self._skipped)}" if self._skipped else ""
        self._log.info(f"stopped recording {self.bag_dir}: {metadata['message_count']} messages "
                       f"({per_topic}){failed}{skipped}")
