"""Bench of the planner's stability guard (issue 16): 6.1 guarded against unguarded (solve time,
goal <= 2x, and the J difference, must be <= 1e-6), the margins of high-curvature requests
(unguarded they pass an unstable state, guarded every node and continuation step keeps >= delta),
and a sweep of delta (``PlanProblem.stability_margin``) on the shipped high_curvature_turn example
and the turning requests: status, the lowest margin of the nodes and of the continuation steps
(``PlanResult.stability_margin``) and the solve time, for the default's choice.

    python bench/stability.py [--repeats 5] [--deltas 0.01 0.02 0.05 0.1 0.2 0.4]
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
from ctcr_planner.model.continuation import follow  # noqa: E402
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
    parser.add_argument("--deltas", type=float, nargs="+", default=[0.01, 0.02, 0.05, 0.1, 0.2, 0.4])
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
    requests = {f"turn {overlap} m, pi -/+ {turn}": turning_request(planner, overlap, turn)
                for overlap, turn in ((0.12, 0.7), (0.11, 0.9))}
    for name, problem in requests.items():
        for guard in (False, True):
            result = planner.solve(dataclasses.replace(problem, stability_guard=guard))
            print(f"high_curvature {name}: guard={'on ' if guard else 'off'} "
                  f"{result.status.name:12s} margin {result.stability_margin:+.4f} (delta "
                  f"{problem.stability_margin}), J = {result.objective:.4f}, solve "
                  f"{result.solve_time:.3f} s: {result.message[:110]}")
    requests["high_curvature_turn example"] = load_example(EXAMPLES_DIR / "high_curvature_turn.yaml").problem
    fold, distances = fold_distances(planner.model, args.deltas)
    print(f"high_curvature at 0.12 m overlap, the branch of pi - 1 turned up to its fold at pi + "
          f"{fold:.5f} (planner's model): margin = delta this far before the fold: "
          + ", ".join(f"{d:g}: {1e3 * r:.2f} mrad" for d, r in zip(args.deltas, distances)))
    print("delta sweep (guard on): status, lowest margin of nodes and continuation steps, solve time")
    for name, problem in requests.items():
        for delta in args.deltas:
            result = planner.solve(dataclasses.replace(problem, stability_margin=delta))
            print(f"  {name:28s} delta {delta:<5g} {result.status.name:12s} lowest margin "
                  f"{result.stability_margin:+.4f}, tip error {1e3 * result.tip_position_error:6.2f} "
                  f"mm, solve {result.solve_time:.3f} s")


def fold_distances(model, deltas, scan=0.1, step=2e-5):
    """(x*, [x* - x(delta)]): the fold pi + x* of the branch of pi - 1 at full overlap (tube 2
    turned by continuation), and how far before it [rad] the margin falls to each delta (a scan in
    ``step`` of the last ``scan`` rad, Newton warm-started)."""
    y = np.array([0.05, 0.12, 0.0, np.pi - 1.0])
    followed = follow(model, model.solve(y), y + [0, 0, 0, 2.0])
    fold = followed.snaps[0].controls[3] - np.pi
    backbone = follow(model, model.solve(y), [0.05, 0.12, 0.0, np.pi + fold - scan]).backbone
    xs, margins = [], []
    for x in np.arange(fold - scan, fold, step):
        backbone = model.newton([0.05, 0.12, 0.0, np.pi + x], model.beta0(backbone))
        if backbone is None or not backbone.stable:
            break
        xs.append(x)
        margins.append(backbone.stability_margin)
    xs, margins = np.array(xs), np.array(margins)
    return fold, [fold - xs[margins >= d].max() for d in deltas]


def turning_request(planner, overlap, turn) -> PlanProblem:
    """Turn tube 2 from pi - turn towards the tip of pi + turn (tube 1 at 0.05 m): the snapping
    band around pi (test_stability_guard)."""
    y0 = np.array([0.05, overlap, 0.0, np.pi - turn])
    target = planner.model.solve(np.array([0.05, overlap, 0.0, np.pi + turn])).tip_position
    return PlanProblem(initial_controls=y0, target_position=target,
                       weights=Weights(lambda0=100.0, lambda3=1.0), length_unit=0.1,
                       position_tolerance=2e-3)


if __name__ == "__main__":
    main()
