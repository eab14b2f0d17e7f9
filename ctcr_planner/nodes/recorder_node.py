"""recorder_node: records all (or selected) topics into a rosbag2-compatible MCAP bag.

The bag is ``<bag>/<bag>_0.mcap`` plus ``metadata.yaml`` (ctcr_planner.bag.recorder). Topics are
discovered at start and every ``discovery_period``; SIGINT, SIGTERM or shutdown finish the bag.
The node reports the messages recorded per topic on ``~/status`` (RecordingStatus, not recorded
itself), so whoever stops the publishers can first see that their last messages are in the bag.
"""

from __future__ import annotations

import re
import sys
import time

from rclpy.node import Node

from ctcr_planner.bag.recorder import BagRecorder
from ctcr_planner.msg import RecordingStatus

from .common import (STARTUP_ERRORS, ParamSpec, declare_parameters, run_node, array_parameter,
                     usage_text)
from .diagnostics import Diagnostics, recorder_status
from .topics import QOS, RECORDING_STATUS_TOPIC

PARAMETERS = (
    ParamSpec("bag", "", "output bag directory, must not exist (default: runs/<local time>)"),
    ParamSpec("include", (), "regular expressions: record only topics matching one (default: all)"),
    ParamSpec("exclude", (), "regular expressions: do not record topics matching one"),
    ParamSpec("compression", "none", "chunk compression", choices=("none", "zstd")),
    ParamSpec("chunk_size", 1 << 20, "chunk size [bytes]", (1, 1 << 30)),
    ParamSpec("discovery_period", 1.0, "period of the search for new topics [s]", (0.01, 3600.0)),
    ParamSpec("flush_period", 1.0,
              "an open chunk is written at least this often [s]; 0: only when full", (0.0, 3600.0)),
    ParamSpec("queue_depth", 1000, "history depth of the recording subscriptions", (1, 1 << 20)),
    ParamSpec("status_period", 0.2, "~/status is published at most this often [s] (when the "
              "counts changed)", (0.01, 3600.0)),
)

INTERFACES = (("subscribes", "(every topic)", "raw CDR, QoS matched to the publishers"),
              ("publishes", "~/status", "ctcr_planner/RecordingStatus (latched)"),
              ("publishes", "/diagnostics", "diagnostic_msgs/DiagnosticArray (1 Hz)"))


def default_bag_dir() -> str:
    """``runs/<local time>``, e.g. ``runs/2025_01_31-14_05_09`` (rosbag2's naming)."""
    return time.strftime("runs/%Y_%m_%d-%H_%M_%S")


class RecorderNode(Node):
    """A node that owns a :class:`BagRecorder` configured from its parameters and publishes its
    RecordingStatus."""

    def __init__(self, **kwargs):
        super().__init__("recorder", **kwargs)
        declare_parameters(self, PARAMETERS)
        param = self.get_parameter
        self._status_pub = self.create_publisher(RecordingStatus, RECORDING_STATUS_TOPIC,
                                                 QOS["recording_status"])
        own_status = f"^{re.escape(self._status_pub.topic_name)}$"
        self.recorder = BagRecorder(
            self, param("bag").value or default_bag_dir(),
            include=array_parameter(self, "include"),
            exclude=[*array_parameter(self, "exclude"), own_status],
            compression=param("compression").value, chunk_size=param("chunk_size").value,
            discovery_period=param("discovery_period").value,
            flush_period=param("flush_period").value, queue_depth=param("queue_depth").value)
        self._published_counts: dict[str, int] | None = None
        self._diagnostics = Diagnostics(self, "recorder", str(self.recorder.bag_dir),
                                        self._diagnostic_status)
        self.create_timer(param("status_period").value, self.publish_status)
        self.publish_status()

    def publish_status(self, finished: bool = False) -> None:
        """Publish the RecordingStatus if the counts changed since the last one (or ``finished``)."""
        counts = self.recorder.counts()
        if counts == self._published_counts and not finished:
            return
        self._published_counts = counts
        status = RecordingStatus(bag=str(self.recorder.bag_dir.absolute()), finished=finished,
                                 topics=list(counts), message_counts=list(counts.values()),
                                 message_count=self.recorder.message_count)
        status.header.stamp = self.get_clock().now().to_msg()
        self._status_pub.publish(status)

    def _diagnostic_status(self):
        recorder = self.recorder
        return recorder_status(recorder.message_count, recorder.dropped_count, recorder.skipped(),
                               len(recorder.counts()))

    def destroy_node(self):
        self.recorder.close()
        if self.context.ok():
            self.publish_status(finished=True)
        return super().destroy_node()


def main(args=None) -> int:
    """Record until SIGINT/SIGTERM; returns the exit status (1: the bag could not be created)."""
    usage = usage_text("recorder_node", __doc__.split("\n\n")[0], PARAMETERS, INTERFACES)
    return run_node(RecorderNode, usage, args,
                    startup_errors=(*STARTUP_ERRORS, re.error))


if __name__ == "__main__":
    sys.exit(main())
