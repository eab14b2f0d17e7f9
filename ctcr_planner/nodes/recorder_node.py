"""recorder_node: records all (or selected) topics into a rosbag2-compatible MCAP bag.

The bag is ``<bag>/<bag>_0.mcap`` plus ``metadata.yaml`` (ctcr_planner.bag.recorder). Topics are
discovered at start and every ``discovery_period``; SIGINT, SIGTERM or shutdown finish the bag.
"""

from __future__ import annotations

import re
import sys
import time

from rclpy.node import Node

from ctcr_planner.bag.recorder import BagRecorder

from .common import (STARTUP_ERRORS, ParamSpec, declare_parameters, run_node, string_list_parameter,
                     usage_text)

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
)

INTERFACES = (("subscribes", "(every topic)", "raw CDR, QoS matched to the publishers"),)


def default_bag_dir() -> str:
    """``runs/<local time>``, e.g. ``runs/2025_01_31-14_05_09`` (rosbag2's naming)."""
    return time.strftime("runs/%Y_%m_%d-%H_%M_%S")


class RecorderNode(Node):
    """A node that owns a :class:`BagRecorder` configured from its parameters."""

    def __init__(self, **kwargs):
        super().__init__("recorder", **kwargs)
        declare_parameters(self, PARAMETERS)
        param = self.get_parameter
        self.recorder = BagRecorder(
            self, param("bag").value or default_bag_dir(),
            include=string_list_parameter(self, "include"),
            exclude=string_list_parameter(self, "exclude"),
            compression=param("compression").value, chunk_size=param("chunk_size").value,
            discovery_period=param("discovery_period").value,
            flush_period=param("flush_period").value, queue_depth=param("queue_depth").value)

    def destroy_node(self):
        self.recorder.close()
        return super().destroy_node()


def main(args=None) -> int:
    """Record until SIGINT/SIGTERM; returns the exit status (1: the bag could not be created)."""
    usage = usage_text("recorder_node", __doc__.split("\n\n")[0], PARAMETERS, INTERFACES)
    return run_node(RecorderNode, usage, args,
                    startup_errors=(*STARTUP_ERRORS, re.error))


if __name__ == "__main__":
    sys.exit(main())
