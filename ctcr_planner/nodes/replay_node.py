"""replay_node: republishes a recorded bag with its original QoS and timing.

Exits when playback ends, on SIGINT/SIGTERM, or with status 1 and a one-line error for a bad bag
or bad parameters (ctcr_planner.bag.replay).
"""

from __future__ import annotations

import sys

from rclpy.node import Node

from ctcr_planner.bag.reader import BagError
from ctcr_planner.bag.replay import BagReplayer

from .common import (STARTUP_ERRORS, ParamSpec, declare_parameters, run_node, array_parameter,
                     usage_text)

PARAMETERS = (
    ParamSpec("bag", "", "bag directory or .mcap file (required)"),
    ParamSpec("rate", 1.0, "playback speed factor (2.0: twice as fast)"),
    ParamSpec("start_offset", 0.0, "skip the bag's first seconds [s]"),
    ParamSpec("topics", (), "replay only these topics (default: all)"),
    ParamSpec("loop", False, "repeat until interrupted"),
    ParamSpec("wait_for_subscribers", 5.0,
              "bounded wait [s] for subscribers of volatile topics before sending"),
)

INTERFACES = (("publishes", "(every recorded topic)", "raw CDR with the recorded QoS"),)


class ReplayNode(Node):
    """A node that owns a :class:`BagReplayer` configured from its parameters; playback starts
    when the node is created."""

    def __init__(self, **kwargs):
        super().__init__("replay", **kwargs)
        declare_parameters(self, PARAMETERS)
        param = self.get_parameter
        bag = param("bag").value
        if not bag:
            raise BagError("parameter 'bag' is required (--ros-args -p bag:=DIR)")
        self.replayer = BagReplayer(
            self, bag, rate=param("rate").value, start_offset=param("start_offset").value,
            topics=array_parameter(self, "topics") or None, loop=param("loop").value,
            wait_for_subscribers=param("wait_for_subscribers").value)
        self.replayer.start()

    def destroy_node(self):
        self.replayer.stop()
        return super().destroy_node()


def main(args=None) -> int:
    """Replay a bag once (or looping until SIGINT/SIGTERM); returns the exit status."""
    usage = usage_text("replay_node", __doc__.split("\n\n")[0], PARAMETERS, INTERFACES)
    return run_node(ReplayNode, usage, args, startup_errors=(*STARTUP_ERRORS, BagError),
                    done=lambda node: node.replayer.done.is_set(),
                    exit_status=lambda node: 1 if node.replayer.error else 0)


if __name__ == "__main__":
    sys.exit(main())
