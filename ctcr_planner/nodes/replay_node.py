"""``ros2 run ctcr_planner replay_node --ros-args -p bag:=DIR``: republish a recorded bag.

Parameters: ``bag`` (bag directory or ``.mcap`` file, required), ``rate`` (speed factor),
``start_offset`` [s] (skip the bag's first seconds), ``topics`` (only these; default all),
``loop``, ``wait_for_subscribers`` [s] (bounded wait for subscribers of volatile topics). Exits
when playback ends, on SIGINT/SIGTERM, or with status 1 and a one-line error for a bad bag.
"""

from __future__ import annotations

import sys

import rclpy
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from ctcr_planner.bag.reader import BagError
from ctcr_planner.bag.replay import BagReplayer
from ctcr_planner.bag.spin import spin_until_stopped


class ReplayNode(Node):
    """A node that owns a :class:`BagReplayer` configured from its parameters."""

    def __init__(self, **kwargs):
        super().__init__("replay", **kwargs)
        self.declare_parameter("bag", "")
        self.declare_parameter("rate", 1.0)
        self.declare_parameter("start_offset", 0.0)
        self.declare_parameter("topics", Parameter.Type.STRING_ARRAY)
        self.declare_parameter("loop", False)
        self.declare_parameter("wait_for_subscribers", 5.0)
        param = self.get_parameter
        bag = param("bag").value
        if not bag:
            raise BagError("parameter 'bag' is required (--ros-args -p bag:=DIR)")
        self.replayer = BagReplayer(
            self, bag, rate=param("rate").value, start_offset=param("start_offset").value,
            topics=self.get_parameter_or("topics", Parameter("topics", value=[])).value,
            loop=param("loop").value, wait_for_subscribers=param("wait_for_subscribers").value)

    def destroy_node(self):
        self.replayer.stop()
        return super().destroy_node()


def run_replay(**node_kwargs) -> int:
    """Replay with a :class:`ReplayNode` in the initialised default context; the exit status."""
    try:
        node = ReplayNode(**node_kwargs)
    except (BagError, InvalidParameterTypeException) as exc:
        rclpy.logging.get_logger("replay").error(str(exc))
        return 1
    try:
        node.replayer.start()
        spin_until_stopped(node, done=node.replayer.done.is_set)
        return 1 if node.replayer.error else 0
    finally:
        node.destroy_node()


def main(args=None) -> int:
    """Replay a bag once (or looping until SIGINT/SIGTERM); returns the exit status."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    try:
        return run_replay()
    finally:
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
