"""Read a bag (a rosbag2 directory or a bare ``.mcap`` file): raw messages, decoded messages, info.

Every problem with the input (missing path, not an MCAP file, a truncated file, a type that is not
installed) is raised as :class:`BagError` with a one-line message for the user.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import yaml
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, SeekingReader
from rclpy.serialization import deserialize_message

from .metadata import METADATA_FILE
from .schema import UnknownTypeError, message_class

MCAP_MAGIC = b"\x89MCAP0\r\n"
_READ_ERRORS = (McapError, struct.error, ValueError, EOFError, KeyError, OSError)


class BagError(Exception):
    """Bad, damaged or unusable bag input; the message is meant for the user."""


@dataclass(frozen=True)
class BagMessage:
    """One recorded message: raw CDR bytes, receive time (log_time) and send time [ns]."""

    topic: str
    type: str
    data: bytes
    log_time: int
    publish_time: int


@dataclass(frozen=True)
class BagTopic:
    """One channel of a bag."""

    name: str
    type: str
    offered_qos_profiles: str = ""
    type_hash: str = ""
    message_count: int = 0


def mcap_files(path) -> list[Path]:
    """The MCAP files of a bag directory (per its metadata.yaml, else all ``*.mcap``) or a file."""
    path = Path(path)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise BagError(f"no such bag: {path}")
    metadata = path / METADATA_FILE
    if metadata.is_file():
        try:
            info = yaml.safe_load(metadata.read_text())["rosbag2_bagfile_information"]
            files = [path / name for name in info["relative_file_paths"]]
        except (yaml.YAMLError, KeyError, TypeError) as exc:
            raise BagError(f"{metadata}: not a rosbag2 metadata file ({exc})") from None
    else:
        files = sorted(path.glob("*.mcap"))
    if not files:
        raise BagError(f"{path}: no .mcap file in the bag directory")
    missing = [str(f) for f in files if not f.is_file()]
    if missing:
        raise BagError(f"{path}: file listed in {METADATA_FILE} is missing: {missing[0]}")
    return files


class Bag:
    """A bag opened for reading.

    With ``recover=False`` each file must be complete (footer and summary: what a clean recorder
    stop leaves). With ``recover=True`` files are read front to back and a damaged tail (a
    recorder that was killed) ends the file quietly: every complete chunk is read.
    """

    def __init__(self, path, recover: bool = False):
        self.path = Path(path)
        self.files = mcap_files(path)
        self.recover = recover
        self.truncated = False
        self.topics: dict[str, BagTopic] = {}
        self.start_ns = self.end_ns = 0   # first and last log time
        if recover:
            self._scan_topics()
        else:
            self._read_summaries()

    def _read_summaries(self) -> None:
        counts: dict[str, int] = {}
        for file in self.files:
            if not _has_magic(file, at_end=False):
                raise BagError(f"{file}: not an MCAP file")
            if not _has_magic(file, at_end=True):
                raise BagError(f"{file}: truncated MCAP file (no footer: was the recorder "
                               "killed?); use --recover to read its complete chunks")
            with open(file, "rb") as stream:
                try:
                    summary = SeekingReader(stream).get_summary()
                except _READ_ERRORS as exc:
                    raise BagError(f"{file}: damaged MCAP file ({_reason(exc)})") from None
            if summary is None:
                raise BagError(f"{file}: MCAP file without a summary (not written by a "
                               "rosbag2-compatible recorder); use --recover to scan it")
            stats = summary.statistics.channel_message_counts if summary.statistics else {}
            if summary.statistics and summary.statistics.message_count:
                self._extend_span(summary.statistics.message_start_time,
                                  summary.statistics.message_end_time)
            for cid, channel in summary.channels.items():
                counts[channel.topic] = counts.get(channel.topic, 0) + stats.get(cid, 0)
                self._add_topic(channel, summary.schemas.get(channel.schema_id))
        self.topics = {n: _with_count(t, counts.get(n, 0)) for n, t in self.topics.items()}

    def _scan_topics(self) -> None:
        counts: dict[str, int] = {}
        for schema, channel, message in self._iter_file_records():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            self._extend_span(message.log_time, message.log_time)
            self._add_topic(channel, schema)
        self.topics = {n: _with_count(t, counts.get(n, 0)) for n, t in self.topics.items()}

    def _extend_span(self, start: int, end: int) -> None:
        self.start_ns = min(self.start_ns, start) if self.end_ns else start
        self.end_ns = max(self.end_ns, end)

    @property
    def duration(self) -> float:
        """Seconds between the first and the last message."""
        return (self.end_ns - self.start_ns) / 1e9

    def _add_topic(self, channel, schema) -> None:
        if channel.topic in self.topics:
            return
        self.topics[channel.topic] = BagTopic(
            channel.topic, schema.name if schema else "",
            channel.metadata.get("offered_qos_profiles", ""),
            channel.metadata.get("topic_type_hash", ""))

    def _iter_file_records(self, topics=None):
        for file in self.files:
            with open(file, "rb") as stream:
                if self.recover:
                    yield from self._iter_recovering(file, stream, topics)
                else:
                    try:
                        yield from SeekingReader(stream).iter_messages(topics=topics,
                                                                       log_time_order=True)
                    except _READ_ERRORS as exc:
                        raise BagError(f"{file}: damaged MCAP file ({_reason(exc)})") from None

    def _iter_recovering(self, file, stream, topics):
        try:
            reader = NonSeekingReader(stream, validate_crcs=True)
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                if topics is None or channel.topic in topics:
                    yield schema, channel, message
        except _READ_ERRORS:
            self.truncated = True

    @property
    def message_count(self) -> int:
        """Messages in the bag (per the summaries, or as scanned)."""
        return sum(t.message_count for t in self.topics.values())

    def messages(self, topics=None) -> Iterator[BagMessage]:
        """Raw messages in log-time order (per file), optionally only of the given topics."""
        wanted = None if topics is None else set(topics)
        for schema, channel, message in self._iter_file_records(wanted):
            yield BagMessage(channel.topic, schema.name if schema else "", bytes(message.data),
                             message.log_time, message.publish_time)

    def decoded(self, topics=None) -> Iterator[tuple[BagMessage, object]]:
        """(raw message, deserialized rclpy message) pairs, in log-time order."""
        for raw in self.messages(topics):
            yield raw, deserialize(raw)

    def last(self, topic: str):
        """The last message on ``topic`` decoded, or None if the topic has none."""
        found = None
        for raw in self.messages([topic]):
            found = raw
        return None if found is None else deserialize(found)


def deserialize(raw: BagMessage):
    """The rclpy message of one raw bag message (its type must be installed)."""
    try:
        cls = message_class(raw.type)
    except UnknownTypeError as exc:
        raise BagError(f"topic {raw.topic}: {exc}") from None
    try:
        return deserialize_message(raw.data, cls)
    except Exception as exc:  # rclpy raises plain exceptions for malformed CDR
        raise BagError(f"topic {raw.topic}: cannot decode a {raw.type} message ({exc})") from None


def _has_magic(file: Path, at_end: bool) -> bool:
    """Whether the file begins (or ends) with the MCAP magic bytes."""
    with open(file, "rb") as stream:
        if at_end:
            if stream.seek(0, 2) < 2 * len(MCAP_MAGIC):
                return False
            stream.seek(-len(MCAP_MAGIC), 2)
        return stream.read(len(MCAP_MAGIC)) == MCAP_MAGIC


def _with_count(topic: BagTopic, count: int) -> BagTopic:
    return BagTopic(topic.name, topic.type, topic.offered_qos_profiles, topic.type_hash, count)


def _reason(exc: Exception) -> str:
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
