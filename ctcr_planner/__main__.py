"""Command line: ``python -m ctcr_planner VERB ...``. Each verb registers from its own module."""

import argparse
import sys

from ctcr_planner.bag.cli import add_bag_parsers
from ctcr_planner.demo import add_demo_parser
from ctcr_planner.model.cli import add_fk_parser
from ctcr_planner.nodes.cli import add_replay_parser
from ctcr_planner.ocp.cli import add_parsers as add_ocp_parsers


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ctcr_planner")
    sub = parser.add_subparsers(dest="verb", required=True)
    add_fk_parser(sub)
    add_ocp_parsers(sub)
    add_bag_parsers(sub)
    add_replay_parser(sub)
    add_demo_parser(sub)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
