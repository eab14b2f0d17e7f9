"""The ``demo`` verb's command line, and the example it runs (the options applied)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .errors import DemoError

DEFAULT_EXAMPLE = "6_1_ftl_deviation"
DEFAULT_DURATION = 5.0
SHORT_INTERVALS = 4
SHORT_DURATION = 1.0


def add_demo_parser(subparsers) -> None:
    """Register the ``demo`` verb."""
    p = subparsers.add_parser(
        "demo", help="run planner, simulated robot and recorder on a paper example (the main job)",
        description="Start sim_node, planner_node and recorder_node (separate processes, private ROS "
                    "domain), plan and execute the example's motion, record everything to a bag, "
                    "print a summary and write the plots into one run folder.")
    p.add_argument("--example", default=DEFAULT_EXAMPLE, metavar="FILE",
                   help="example YAML: a path, or the name of a shipped one in config/examples "
                        f"(default: {DEFAULT_EXAMPLE}, the paper's example 6.1)")
    p.add_argument("--target", nargs=3, type=float, metavar=("X", "Y", "Z"),
                   help="target tip position [m] in the robot base frame (replaces the example's)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                   help="override an example key, as in the plan verb (e.g. lambda2=100); repeatable")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="run folder (default: runs/<UTC time>-<example>/); must not exist")
    p.add_argument("--domain-id", type=int, metavar="ID",
                   help="ROS domain id, 0..101; it must have no other nodes (default: a random "
                        "free one in 1..100, reserved for the run with ROS 2's domain_coordinator)")
    p.add_argument("--intervals", type=int, metavar="M", help="number m of pseudo-time intervals")
    p.add_argument("--duration", type=float, metavar="S",
                   help=f"trajectory_duration: execution time of the plan [s] (default "
                        f"{DEFAULT_DURATION:g}, {SHORT_DURATION:g} with --short)")
    p.add_argument("--time-limit", type=float, default=0.0, metavar="S",
                   help="planning time limit [s] (default: the planner's)")
    p.add_argument("--short", action="store_true",
                   help=f"quick mode for tests: m = {SHORT_INTERVALS} and duration "
                        f"{SHORT_DURATION:g} s unless given")
    p.add_argument("--startup-timeout", type=float, default=120.0, metavar="S",
                   help="wait at most this long for the nodes to come up (default 120)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.set_defaults(func=run_demo)


def run_demo(args) -> int:
    """Entry point of the verb; returns the exit status."""
    from .run import Demo

    return Demo(args).run()


def main(argv=None) -> int:
    """``python -m ctcr_planner.demo [OPTIONS]``: the verb without the verb's name."""
    parser = argparse.ArgumentParser(prog="python -m ctcr_planner.demo")
    add_demo_parser(parser.add_subparsers(dest="verb", required=True))
    args = parser.parse_args(["demo", *(sys.argv[1:] if argv is None else argv)])
    return args.func(args)


# ---- the example -------------------------------------------------------------------------------

def trajectory_duration(args) -> float:
    """``--duration``, else the default of the mode (``--short`` or not)."""
    if args.duration is not None:
        return args.duration
    return SHORT_DURATION if args.short else DEFAULT_DURATION


def resolve_example(name: str) -> Path:
    """An example file from a path or the name of a shipped example (with or without .yaml)."""
    from ctcr_planner.ocp.examples import find_example

    try:
        return find_example(name).resolve()
    except FileNotFoundError as exc:
        raise DemoError(f"example {name!r} not found: {exc}") from exc


def example_overrides(args, length_unit: float | None = None) -> list[str]:
    """``key=value`` overrides for :func:`ctcr_planner.ocp.examples.load_example` from the options;
    ``--target`` (SI) needs the example's ``length_unit`` (its lengths are in that unit)."""
    overrides = list(args.overrides)
    if args.target is not None:
        if length_unit is None:
            raise ValueError("--target needs the example's length_unit")
        overrides.append("target_position=["
                         + ", ".join(repr(c / length_unit) for c in args.target) + "]")
    intervals = args.intervals if args.intervals is not None else (SHORT_INTERVALS if args.short else None)
    if intervals is not None:
        overrides.append(f"intervals={int(intervals)}")
    return overrides


def load_demo_example(path: Path, args):
    """The example of ``path`` with the options applied (``--set`` included, so a
    ``length_unit=`` override is the unit ``--target`` is converted to)."""
    from ctcr_planner.ocp.examples import load_example

    example = load_example(path, example_overrides(args) if args.target is None else list(args.overrides))
    if args.target is not None:   # again, with the target in the loaded example's length unit
        example = load_example(path, example_overrides(args, example.problem.length_unit))
    return example


def plan_status(code: int):
    """The ctcr_planner.ocp PlanStatus of a PlanResult message's status (None if unknown)."""
    from ctcr_planner.ocp import PlanStatus
    try:
        return PlanStatus(code)
    except ValueError:
        return None
