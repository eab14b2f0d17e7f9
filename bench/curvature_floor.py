"""The stability-curvature floor of the NLP Hessian (``ocp/nlp.py``, STABILITY_CURVATURE_FLOOR)
on guard-binding requests: each floor against the exact Hessian (floor -1: the curvature always
kept), in one process.

    .venv/bin/python bench/curvature_floor.py [--floors 1e-4 1e-2 1e30] [--random 8] [--seed 7]

Requests (high_curvature robot, m = 10, NLP in CasADi's VM: the same iterates as compiled): the
two turning requests of bench/stability.py through the snapping band at deltas 0.01-0.4, the
shipped high_curvature_turn example at deltas 0.05-0.4, and ``--random`` seeded random turns of
tube 2 in [2, 4.3] rad (delta 0.2). Prints per floor: how many requests end with the exact
Hessian's status, the largest |J difference| among those, the iterations and IPOPT's time
against the exact Hessian (sums), and every request whose status differs. A floor of 1e30 leaves the
curvature out always.
"""

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "bench")]

from machine import machine_line  # noqa: E402
from stability import turning_request  # noqa: E402

from ctcr_planner.model import load_robot  # noqa: E402
from ctcr_planner.ocp import Planner, PlanProblem, Weights, nlp  # noqa: E402
from ctcr_planner.ocp.examples import EXAMPLES_DIR, load_example  # noqa: E402


def requests(planner, count: int, seed: int) -> dict:
    """{label: PlanProblem} of the module docstring."""
    cases = {}
    for overlap, turn in ((0.12, 0.7), (0.11, 0.9)):
        for delta in (0.01, 0.05, 0.2, 0.4):
            cases[f"turn {overlap} m, pi -/+ {turn}, delta {delta}"] = dataclasses.replace(
                turning_request(planner, overlap, turn), stability_margin=delta)
    example = load_example(EXAMPLES_DIR / "high_curvature_turn.yaml").problem
    for delta in (0.05, 0.2, 0.4):
        cases[f"high_curvature_turn, delta {delta}"] = dataclasses.replace(
            example, stability_margin=delta)
    rng = np.random.default_rng(seed)
    for i in range(count):
        L = np.array([rng.uniform(0.02, 0.08), rng.uniform(0.08, 0.13)])
        y0 = np.concatenate([L, [0.0, rng.uniform(2.0, 4.3)]])
        y1 = np.concatenate([L + rng.uniform(-0.01, 0.01, 2),
                             [rng.uniform(-0.5, 0.5), rng.uniform(2.0, 4.3)]])
        cases[f"random {i}"] = PlanProblem(
            initial_controls=y0, target_position=planner.model.solve(y1).tip_position,
            weights=Weights(lambda0=100.0, lambda3=1.0), length_unit=0.1,
            position_tolerance=2e-3, stability_margin=0.2)
    return cases


def solve_all(floor: float, robot, count: int, seed: int) -> dict:
    """{label: result} with the NLP built for ``floor`` (a fresh transcription)."""
    nlp.STABILITY_CURVATURE_FLOOR = floor
    nlp._cached_transcription.cache_clear()
    planner = Planner(robot, 10)
    return {label: planner.solve(problem)
            for label, problem in requests(planner, count, seed).items()}


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--floors", type=float, nargs="+", default=[1e-4, 1e-2, 1e30])
    parser.add_argument("--random", type=int, default=8)
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args()
    print(machine_line())
    robot = load_robot(ROOT / "config" / "robots" / "high_curvature.yaml")
    exact = solve_all(-1.0, robot, args.random, args.seed)
    print(f"{len(exact)} requests, exact Hessian: statuses "
          f"{sorted({r.status.name for r in exact.values()})}")
    for floor in args.floors:
        got = solve_all(floor, robot, args.random, args.seed)
        same = [label for label in exact if got[label].status == exact[label].status]
        dJ = max((abs(got[k].objective - exact[k].objective) for k in same
                  if exact[k].status.has_plan), default=0.0)
        iterations = [sum(r.iterations for r in rows.values()) for rows in (got, exact)]
        seconds = [sum(r.solve_time for r in rows.values()) for rows in (got, exact)]
        print(f"floor {floor:g}: {len(same)} of {len(exact)} with the exact Hessian's status, "
              f"largest |J difference| {dJ:.1e}; iterations {iterations[0]} against "
              f"{iterations[1]}, IPOPT time {seconds[0]:.2f} against {seconds[1]:.2f} s "
              f"({seconds[1] / seconds[0]:.2f}x)")
        for label in exact:
            if label not in same:
                print(f"  {label}: {got[label].status.name} (exact: {exact[label].status.name}), "
                      f"J {got[label].objective:.4f} against {exact[label].objective:.4f}, "
                      f"iterations {got[label].iterations}")


if __name__ == "__main__":
    main()
