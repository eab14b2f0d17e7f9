"""Bench of the planner's stability guard (issue 16): 6.1 guarded against unguarded (solve time,
goal <= 2x, and the J difference, must be <= 1e-6), and the margins of the high-curvature example
(unguarded it passes an unstable state, guarded every node and continuation step keeps >= delta).

    python bench/stability.py [--repeats 5]
"""

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import machine_line  # noqa: E402

from ctcr_planner.model import load_robot  # noqa: E402
from ctcr_planner.ocp import Planner, PlanProblem, Weights  # noqa: E402
from ctcr_planner.ocp.examples import EXAMPLES_DIR, load_example  # noqa: E402


def median_solve(planner, problem, repeats):
    times, result = [], None
    for _ in range(repeats):
        tic = time.process_time()
        result = planner.solve(problem)
        times.append((time.process_time() - tic, result.solve_time))
    cpu, wall = np.median(np.array(times), axis=0)
    return result, cpu, wall


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    print(machine_line())
    example = load_example(EXAMPLES_DIR / "6_1_ftl_deviation.yaml")
    planner = Planner(example.robot, intervals=10)
    rows = {}
    for guard in (False, True):
        problem = dataclasses.replace(example.problem, stability_guard=guard)
        tic = time.process_time()
        planner.solve(problem)   # build
        build = time.process_time() - tic
        result, cpu, wall = median_solve(planner, problem, args.repeats)
        rows[guard] = result
        print(f"6.1 guard={'on ' if guard else 'off'}: {result.status.name} J = {result.objective:.12f} "
              f"iterations {result.iterations}, IPOPT solve {wall:.3f} s, request CPU {cpu:.3f} s "
              f"(incl. verification and continuation), first request CPU {build:.3f} s, "
              f"margin {result.stability_margin:.4f}")
        rows[guard, "t"] = wall
    print(f"6.1 guarded / unguarded IPOPT solve time: {rows[True, 't'] / rows[False, 't']:.2f}x "
          f"(goal <= 2x); |J_on - J_off| = {abs(rows[True].objective - rows[False].objective):.3g}")

    robot = load_robot("config/robots/high_curvature.yaml")
    planner = Planner(robot, intervals=10)
    for overlap, turn in ((0.12, 0.7), (0.11, 0.9)):
        y0 = np.array([0.05, overlap, 0.0, np.pi - turn])
        target = planner.model.solve(np.array([0.05, overlap, 0.0, np.pi + turn])).tip_position
        for guard in (False, True):
            problem = PlanProblem(initial_controls=y0, target_position=target,
                                  weights=Weights(lambda0=100.0, lambda3=1.0), length_unit=0.1,
                                  position_tolerance=2e-3, stability_guard=guard)
            result = planner.solve(problem)
            print(f"high_curvature overlap {overlap} m, turn pi -/+ {turn}: guard="
                  f"{'on ' if guard else 'off'} {result.status.name:12s} margin "
                  f"{result.stability_margin:+.4f} (delta {problem.stability_margin}), J = "
                  f"{result.objective:.4f}, solve {result.solve_time:.3f} s: {result.message[:110]}")


if __name__ == "__main__":
    main()
