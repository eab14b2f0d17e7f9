"""CLI verbs on bags: ``plot BAG -o DIR``, ``bag-info BAG`` (``replay BAG`` starts a node:
:mod:`ctcr_planner.nodes.cli`).

Bad input (missing or damaged bag, unknown type, empty bag) prints one ``error:`` line on stderr
and exits with status 1.
"""

from __future__ import annotations

import sys

from ctcr_planner import config

from .reader import Bag, BagError


def default_robot_file() -> str:
    """The shipped Table 1 robot (``config/robots/table1.yaml``, see :mod:`ctcr_planner.config`)."""
    return str(config.default_robot_file())


def add_bag_parsers(subparsers) -> None:
    """Register the ``plot`` and ``bag-info`` verbs."""
    p = subparsers.add_parser("plot", help="paper-style PNG figures from a recorded bag")
    p.add_argument("bag", help="bag directory or .mcap file")
    p.add_argument("-o", "--output", default="plots", help="output directory (default: plots)")
    p.add_argument("--robot", default=None, help="robot YAML for the FK (default: Table 1)")
    p.add_argument("--recover", action="store_true",
                   help="read the complete chunks of a truncated bag (killed recorder)")
    p.set_defaults(func=run_plot)

    p = subparsers.add_parser("bag-info", help="topics, types, counts and time span of a bag")
    p.add_argument("bag", help="bag directory or .mcap file")
    p.add_argument("--recover", action="store_true", help="scan a truncated bag")
    p.set_defaults(func=run_bag_info)


def _fail(verb: str, exc: Exception) -> int:
    print(f"ctcr_planner {verb}: error: {exc}", file=sys.stderr)
    return 1


def run_plot(args) -> int:
    """``plot``: write the figures and print their paths."""
    from .plots import plot_bag
    try:
        robot = args.robot or default_robot_file()
        for path in plot_bag(args.bag, args.output, robot, recover=args.recover):
            print(path)
    except (BagError, OSError, ValueError) as exc:
        return _fail("plot", exc)
    return 0


def run_bag_info(args) -> int:
    """``bag-info``: print a table of the bag's topics."""
    try:
        bag = Bag(args.bag, recover=args.recover)
    except BagError as exc:
        return _fail("bag-info", exc)
    print(f"bag:      {bag.path}{'  (truncated: complete chunks only)' if bag.truncated else ''}")
    print(f"files:    {', '.join(f.name for f in bag.files)}")
    print(f"messages: {bag.message_count}   duration: {bag.duration:.3f} s")
    width = max((len(n) for n in bag.topics), default=5)
    for name, topic in sorted(bag.topics.items()):
        print(f"  {name:<{width}}  {topic.message_count:>7}  {topic.type}")
    return 0
