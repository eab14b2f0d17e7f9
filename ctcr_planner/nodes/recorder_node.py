"""``ros2 run ctcr_planner recorder_node``: record all (or selected) topics into an MCAP bag.

Parameters: ``bag`` (output directory, default ``runs/<timestamp>``), ``include`` / ``exclude``
(regex lists), ``compression`` (``none`` | ``zstd``), ``chunk_size`` [bytes],
``discovery_period`` and ``flush_period`` [s], ``queue_depth``. SIGINT, SIGTERM or shutdown
finish the bag.
"""

from __future__ import annotations

import re
import sys
import time

import rclpy
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from ctcr_planner.bag.recorder import BagRecorder
from ctcr_planner.bag.spin import spin_until_stopped


def default_bag_dir() -> str:
    """``runs/<local time>``, e.g. ``runs/2025_01_31-14_05_09`` (rosbag2's naming)."""
    return time.strftime("runs/%Y_%m_%d-%H_%M_%S")


class RecorderNode(Node):
    """A node that owns a :class:`BagRecorder` configured from its parameters."""

    def __init__(self, **kwargs):
        super().__init__("recorder", **kwargs)
        self.declare_parameter("bag", "")
        self.declare_parameter("compression", "none")
        self.declare_parameter("chunk_size", 1 << 20)
        self.declare_parameter("discovery_period", 1.0)
        self.declare_parameter("flush_period", 1.0)
        self.declare_parameter("queue_depth", 1000)
        param = self.get_parameter
        self.recorder = BagRecorder(
            self, param("bag").value or default_bag_dir(),
            include=self._string_list("include"), exclude=self._string_list("exclude"),
            compression=param("compression").value, chunk_size=param("chunk_size").value,
            discovery_period=param("discovery_period").value,
            flush_period=param("flush_period").value, queue_depth=param("queue_depth").value)

    def _string_list(self, name: str) -> list[str]:
        """A string-array parameter that defaults to the empty list."""
        self.declare_parameter(name, Parameter.Type.STRING_ARRAY)
        return self.get_parameter_or(name, Parameter(name, value=[])).value

    def destroy_node(self):
        self.recorder.close()
        return super().destroy_node()


def main(args=None) -> int:
    """Record until SIGINT/SIGTERM; returns the exit status (1: the bag could not be created)."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = RecorderNode()
    except (OSError, ValueError, re.error, InvalidParameterTypeException) as exc:
        rclpy.logging.get_logger("recorder").error(f"cannot record: {exc}")
        rclpy.try_shutdown()
        return 1
    try:
        spin_until_stopped(node)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
