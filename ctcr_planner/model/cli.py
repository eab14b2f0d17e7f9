"""The ``fk`` verb: ``python -m ctcr_planner fk CONFIGS.json [--robot ROBOT.yaml]``.

CONFIGS.json is a JSON list of {"L": [...] (m), "theta": [...] (rad)}. Prints a JSON list with,
per configuration, tip_position, stability_margin (min_s det G(s) of the Jacobi criterion, issue
16: > 0 stable, 1 uncoupled; FK returns a stable equilibrium whenever it finds one),
tip_quaternion (q1..q4, q4 scalar), tip_tangent (d3) and backbone {s, r} at the discretisation
samples. Errors: message on stderr, exit status 1. A reader
that closes the pipe early (``| head -1``) ends the output quietly with exit status 141
(128 + SIGPIPE, as for a program stopped by SIGPIPE).
"""

from __future__ import annotations

import json
import os
import signal
import sys
from pathlib import Path

import numpy as np

from ctcr_planner.config import default_robot_file


def add_fk_parser(subparsers) -> None:
    """Register the ``fk`` subcommand on an argparse subparsers object."""
    p = subparsers.add_parser("fk", help="forward kinematics of configurations from a JSON file")
    p.add_argument("configs", help='JSON list of {"L": [...], "theta": [...]} (SI units)')
    p.add_argument("--robot", default=None,
                   help="robot YAML (default: the shipped Table 1 robot, config/robots/table1.yaml)")
    p.set_defaults(func=run_fk)


def _read_configs(path: str, n_tubes: int) -> list[np.ndarray]:
    data = json.loads(Path(path).read_text())
    if not isinstance(data, list):
        raise ValueError(f"{path}: expected a JSON list of configurations")
    ys = []
    for i, c in enumerate(data):
        try:
            L, th = np.asarray(c["L"], dtype=float), np.asarray(c["theta"], dtype=float)
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{path}: configuration {i} needs numeric 'L' and 'theta'") from exc
        if L.shape != (n_tubes,) or th.shape != (n_tubes,):
            raise ValueError(f"{path}: configuration {i} needs {n_tubes} values in L and theta")
        ys.append(np.concatenate([L, th]))
    return ys


def run_fk(args) -> int:
    """Solve every configuration and print the JSON result; returns the exit status."""
    from . import KinematicsError, KinematicsModel, load_robot

    try:
        robot = load_robot(args.robot or default_robot_file())
        ys = _read_configs(args.configs, robot.n_tubes)
        solutions = KinematicsModel(robot).solve_many(np.reshape(ys, (-1, 2 * robot.n_tubes)))
        out = [{"tip_position": b.tip_position.tolist(), "stability_margin": b.stability_margin,
                "tip_quaternion": b.tip_quaternion.tolist(), "tip_tangent": b.tip_tangent.tolist(),
                "backbone": {"s": b.s.tolist(), "r": b.r.tolist()}} for b in solutions]
    except (OSError, ValueError, KinematicsError) as exc:
        print(f"ctcr_planner fk: error: {exc}", file=sys.stderr)
        return 1
    return _print_json(out)


def _print_json(value) -> int:
    """Write ``value`` as one JSON line to stdout; exit status 0, or 141 if the reader went away."""
    try:
        json.dump(value, sys.stdout)
        sys.stdout.write("\n")
        sys.stdout.flush()
    except BrokenPipeError:
        # Python flushes stdout again at exit and would report the broken pipe there: discard it.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + signal.SIGPIPE
    return 0
