"""CLI verb ``replay BAG``: runs the replay_node with the verb's options as its parameters.

The verb lives with the node it starts (the bag layer below knows no nodes); the node module is
imported only when the verb runs, so other verbs do not pay for rclpy.
"""

from __future__ import annotations

import sys
from pathlib import Path


def add_replay_parser(subparsers) -> None:
    """Register the ``replay`` verb."""
    p = subparsers.add_parser("replay", help="republish a bag with its QoS and timing")
    p.add_argument("bag", help="bag directory or .mcap file")
    p.add_argument("--rate", type=float, default=1.0, help="speed factor (default 1)")
    p.add_argument("--start-offset", type=float, default=0.0, help="skip the first seconds")
    p.add_argument("--topics", nargs="+", default=[], help="only these topics")
    p.add_argument("--loop", action="store_true", help="repeat until interrupted")
    p.add_argument("--wait-for-subscribers", type=float, default=5.0,
                   help="bounded wait [s] for subscribers of volatile topics (default 5)")
    p.set_defaults(func=run_replay_verb)


def replay_ros_args(args) -> list[str]:
    """The replay_node's ``--ros-args`` for the verb's options."""
    parameters = {"bag": str(args.bag), "rate": float(args.rate),
                  "start_offset": float(args.start_offset), "loop": bool(args.loop),
                  "wait_for_subscribers": float(args.wait_for_subscribers)}
    if args.topics:
        parameters["topics"] = "[" + ",".join(args.topics) + "]"
    ros_args = ["--ros-args"]
    for name, value in parameters.items():
        text = str(value).lower() if isinstance(value, bool) else str(value)  # YAML booleans
        ros_args += ["-p", f"{name}:={text}"]
    return ros_args


def run_replay_verb(args) -> int:
    """``replay``: the replay_node, with the verb's options as its parameters."""
    if not Path(args.bag).exists():
        print(f"ctcr_planner replay: error: no such bag: {args.bag}", file=sys.stderr)
        return 1
    from .replay_node import main as replay_node_main

    return replay_node_main(["replay", *replay_ros_args(args)])
