"""The ``plan``, ``ik`` and ``paper-tables`` verbs of ``python -m ctcr_planner``.

``plan EXAMPLE.yaml [--set key=value ...] [--json]`` solves one example problem and prints the
result (exit status 0 with a plan, SUCCEEDED or UNREACHABLE; 1 otherwise).
``ik X Y Z [--tangent TX TY TZ | --quaternion QX QY QZ QW] [--start L1..LN TH1..THN]`` prints, as
one JSON line, the joint configurations whose tip reaches the pose (the planner's own multi-start
inverse kinematics, ``Planner.inverse_kinematics``), nearest the start first, or the nearest
reachable pose (exit status 0 if the target is reached, 1 otherwise).
``paper-tables`` re-solves the section 6.1 examples for the lambda2 values of the paper's Tables 2
and 3 and prints the paper's values next to this implementation's.
"""

from __future__ import annotations

import json
import math
import sys

import numpy as np

from ctcr_planner.config import default_robot_file
from ctcr_planner.model import load_robot

from .examples import EXAMPLES_DIR, find_example, load_example
from .planner import Planner
from .problem import InvalidProblem, OrientationMode, PlanProblem

# Paper section 6.1's y(0) = [L (m), theta (rad)] (notes items 9, 10): the ik verb's default start.
PAPER_START = np.array([0.04, 0.06, 0.05, 0.5, 3.64, 3.84])

PAPER_TABLE_FILES = ("6_1_ftl_deviation.yaml", "6_1_swept_area.yaml")

CONVENTIONS = """\
Conventions behind our values (the paper leaves them open, paper-notes note 11):
  * lengths in units of 0.1 m (note 10); M1, J2 in (0.1 m)^2, J3 in (0.1 m or rad)^2 per pseudo-time;
  * J3 = int |v|^2 dt = (1/m) sum_k |v_k+1/2|^2 (the 1/m of the trapezoid included);
  * J2 (13): inner integral int_0^l1(t) d ds not normalised by l1, distance smoothed
    sqrt(d^2 + eps^2) - eps with eps = 1e-4 (0.1 m); trapezoid in s over the backbone samples;
  * J2 (15): area of the surface swept by the backbone, |d_s r x d_t r| integrated over
    quadrilaterals between consecutive nodes (smoothed with eps = 1e-6 (0.1 m)^2);
  * sign of eq. (5) as in note 3; m = 10 intervals; one local optimum from the paper's initial guess.
The trends of the tables (J2 falls and J rises with lambda2) are reproduced; the absolute values are
not (note 11: Table 3 is not self-consistent, and J3's scaling changes J by a large factor)."""


def add_parsers(subparsers) -> None:
    """Register ``plan`` and ``paper-tables`` on an argparse subparsers object."""
    plan = subparsers.add_parser("plan", help="solve an example problem (config/examples/*.yaml)")
    plan.add_argument("example", help="example YAML file, or the name of a shipped example "
                                       "(e.g. 6_3_reorient)")
    plan.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                      help="override a key of the file (YAML value); weights: lambda0..lambda3, lambda")
    plan.add_argument("--json", action="store_true", help="print the result as JSON")
    plan.set_defaults(func=run_plan)
    tables = subparsers.add_parser("paper-tables", help="the paper's Tables 2 and 3 next to ours")
    tables.set_defaults(func=run_paper_tables)
    ik = subparsers.add_parser("ik", help="joint configurations that reach a tip pose (SI units)")
    for axis in "xyz":
        ik.add_argument(axis, type=float, help=f"tip position {axis} [m]")
    orientation = ik.add_mutually_exclusive_group()
    orientation.add_argument("--tangent", nargs=3, type=float, metavar=("TX", "TY", "TZ"),
                             help="tip tangent target (normalised)")
    orientation.add_argument("--quaternion", nargs=4, type=float, metavar=("QX", "QY", "QZ", "QW"),
                             help="tip orientation target (normalised)")
    ik.add_argument("--start", nargs="+", type=float, default=None,
                    help="start configuration [L (m), theta (rad)] (default: paper 6.1's y(0))")
    ik.add_argument("--robot", default=None, help="robot YAML (default: the shipped Table 1 robot)")
    ik.add_argument("--position-tolerance", type=float, default=1e-3, help="[m] (default 1 mm)")
    ik.add_argument("--orientation-tolerance", type=float, default=math.radians(1.0),
                    help="[rad] (default 1 degree)")
    ik.set_defaults(func=run_ik)


def _json_safe(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    return value


def run_plan(args) -> int:
    try:
        example = load_example(find_example(args.example), args.set)
    except (OSError, KeyError, ValueError) as exc:
        print(f"error: {args.example}: {exc}", file=sys.stderr)
        return 1
    result = Planner(example.robot, example.intervals).solve(example.problem)
    summary = result.summary()
    if args.json:
        print(json.dumps(_json_safe(summary)))
    else:
        print(f"{example.name}: {summary['status']}: {summary['message']}")
        keys = ("objective", "M1", "J1", "J2", "J3", "tip_position_error", "tip_tangent_error_deg",
                "iterations", "solve_time_s") + (("min_clearance",) if example.problem.obstacles else ())
        for key in keys:
            print(f"  {key:22s} {summary[key]}")
        print(f"  y(t_k) [L (m), theta (rad)]:")
        for t, y in zip(summary["t"], summary["y"]):
            print(f"    t = {t:.2f}  " + " ".join(f"{v:9.5f}" for v in y))
    return 0 if result.status.has_plan else 1


def _ik_problem(args, robot) -> PlanProblem:
    """The PlanProblem whose target and start the ``ik`` arguments give."""
    n = robot.n_tubes
    start = PAPER_START if args.start is None else np.asarray(args.start, float)
    if start.size != 2 * n:
        raise InvalidProblem(f"--start needs {2 * n} values [L (m), theta (rad)], got {start.size}")
    mode, tangent, quaternion = OrientationMode.NONE, None, None
    if args.tangent is not None:
        mode, tangent = OrientationMode.TANGENT, np.asarray(args.tangent) / np.linalg.norm(args.tangent)
    if args.quaternion is not None:
        mode = OrientationMode.FULL
        quaternion = np.asarray(args.quaternion) / np.linalg.norm(args.quaternion)
    return PlanProblem(start, np.array([args.x, args.y, args.z]), orientation_mode=mode,
                       target_tangent=tangent, target_quaternion=quaternion,
                       position_tolerance=args.position_tolerance,
                       orientation_tolerance=args.orientation_tolerance)


def run_ik(args) -> int:
    """Print the IK solutions of the target as JSON; 0 if one reaches it, 1 otherwise."""
    try:
        robot = load_robot(args.robot or default_robot_file())
        problem = _ik_problem(args, robot)
        solutions = Planner(robot, intervals=1).inverse_kinematics(problem)
    except (OSError, ValueError) as exc:   # InvalidProblem is a ValueError
        print(f"ctcr_planner ik: error: {exc}", file=sys.stderr)
        return 1
    n = robot.n_tubes
    reached = any(s.reaches(problem.position_tolerance, problem.orientation_tolerance)
                  for s in solutions)
    print(json.dumps({"reached": reached, "solutions": [{
        "L": s.controls[:n].tolist(), "theta": s.controls[n:].tolist(),
        "tip_position": s.tip_position.tolist(), "tip_tangent": s.tip_tangent.tolist(),
        "position_error": s.position_error, "orientation_error": s.orientation_error,
        "distance_from_start": s.distance} for s in solutions]}))
    return 0 if reached else 1


def paper_table_rows(file_name: str):
    """(example data, [(lambda2, paper J2, paper J, our result)]) for one section 6.1 file."""
    path = EXAMPLES_DIR / file_name
    base = load_example(path)
    planner = Planner(base.robot, base.intervals)
    rows, previous = [], None
    for lambda2, paper_J2, paper_J in base.data["paper_table"]["rows"]:
        example = load_example(path, [f"lambda2={lambda2}"], model=planner.model)
        result = planner.solve(example.problem, warm_start=previous)
        if not result.status.has_plan:
            result = planner.solve(example.problem)
        previous = result if result.status.has_plan else None
        rows.append((lambda2, paper_J2, paper_J, result))
    return base.data, rows


def run_paper_tables(args) -> int:
    ok = True
    for file_name in PAPER_TABLE_FILES:
        try:
            data, rows = paper_table_rows(file_name)
        except (InvalidProblem, OSError, KeyError, ValueError) as exc:
            print(f"error: {file_name}: {exc}", file=sys.stderr)
            return 1
        print(data["paper_table"]["caption"] + f"  [{file_name}]")
        print(f"{'lambda2':>8} | {'J2 paper':>9} {'J2 ours':>9} | {'J paper':>9} {'J ours':>9} | "
              f"{'tip err mm':>10} {'iter':>5} {'time s':>7}  status")
        for lambda2, paper_J2, paper_J, r in rows:
            ok &= r.status.has_plan
            print(f"{lambda2:>8g} | {paper_J2:9.4f} {r.J2:9.4f} | {paper_J:9.4f} {r.objective:9.4f} | "
                  f"{1e3 * r.tip_position_error:10.3f} {r.iterations:5d} {r.solve_time:7.3f}  "
                  f"{r.status.name}")
        print()
    print(CONVENTIONS)
    return 0 if ok else 1
