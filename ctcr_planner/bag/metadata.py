"""rosbag2's BagMetadata (version 9) for an MCAP bag: ``metadata.yaml`` and the ``rosbag2`` record."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from .qos import dump_yaml, qos_to_dict

METADATA_FILE = "metadata.yaml"
METADATA_VERSION = 9


@dataclass
class TopicStats:
    """What a bag's metadata says about one topic."""

    name: str
    type: str
    offered_qos: list = field(default_factory=list)   # rclpy QoSProfile objects
    type_hash: str = ""
    message_count: int = 0


def bag_metadata(file_name: str, topics: list[TopicStats], start_ns: int, end_ns: int) -> dict:
    """The BagMetadata mapping (without the top-level key) in rosbag2's key order."""
    total = sum(t.message_count for t in topics)
    duration = max(end_ns - start_ns, 0) if total else 0
    start = start_ns if total else 0
    return {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": total,
        "topics_with_message_count": [
            {"topic_metadata": {"name": t.name, "type": t.type, "serialization_format": "cdr",
                                "offered_qos_profiles": [qos_to_dict(q) for q in t.offered_qos],
                                "type_description_hash": t.type_hash},
             "message_count": t.message_count}
            for t in topics],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [{"path": file_name, "starting_time": {"nanoseconds_since_epoch": start},
                   "duration": {"nanoseconds": duration}, "message_count": total}],
        "custom_data": None,
        "ros_distro": "jazzy",
    }


def write_metadata_file(bag_dir: Path, metadata: dict) -> None:
    """Write ``<bag>/metadata.yaml`` (atomically: a reader never sees half a file)."""
    tmp = bag_dir / (METADATA_FILE + ".tmp")
    tmp.write_text(dump_yaml({"rosbag2_bagfile_information": metadata}))
    tmp.replace(bag_dir / METADATA_FILE)
