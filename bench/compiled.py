"""Compiled against interpreted numerics (issue 17), in one process: forward kinematics.

    .venv/bin/python bench/compiled.py [--configs 40] [--rounds 7] [--opt-levels]

Prints the CPU line; the one-off build of the forward-kinematics library for N = 2..4 (generated C,
compile time, then the cache hit of a second build) into a fresh cache directory; then, per N,
``KinematicsModel.solve`` through the public API, cold (beta(0) = 0) and warm (X0 of the solution
at a neighbouring configuration), ``solve_many`` (batch) and the bare library call
(``Function.buffer``), compiled against the interpreted VM, with the tip error against the scipy
reference. Times are CPU per solve, the best of ``--rounds`` interleaved rounds (the machine is
shared). ``--opt-levels`` also compiles the Table 1 library at -O0..-O3 and times its calls.
"""

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "test"), str(ROOT / "bench")]

from ctcr_planner.model import KinematicsModel, load_robot  # noqa: E402
from ctcr_planner.model import compiled  # noqa: E402
from ctcr_planner.model.fk_function import fk_function  # noqa: E402
from machine import machine_line  # noqa: E402
from reference_bvp import reference_solve  # noqa: E402

ROBOTS = {2: "two_tubes", 3: "table1", 4: "four_tubes"}


def configurations(robot, count, rng):
    """Lengths 2-7 cm per segment within the bounds (9), rotations in [-pi, pi] (bench/fk.py)."""
    ys = []
    while len(ys) < count:
        L = rng.uniform(0.02, 0.07, robot.n_tubes)
        if robot.lengths_feasible(L):
            ys.append(np.concatenate([L, rng.uniform(-np.pi, np.pi, robot.n_tubes)]))
    return np.array(ys)


def cpu_per_item(fn, items, rounds):
    """Best over ``rounds`` of the CPU time per item of ``fn`` over all items."""
    best = np.inf
    for _ in range(rounds):
        start = time.process_time()
        for item in items:
            fn(item)
        best = min(best, (time.process_time() - start) / len(items))
    return best


def interleaved(cases: dict, items, rounds) -> dict:
    """cpu_per_item of every case, the cases interleaved round by round."""
    best = dict.fromkeys(cases, np.inf)
    for _ in range(rounds):
        for name, fn in cases.items():
            best[name] = min(best[name], cpu_per_item(fn, items, 1))
    return best


def one_off_builds(directory: Path):
    """Build the N = 2..4 libraries into an empty cache, then load them again (cache hit)."""
    print(f"one-off build into an empty cache ({' '.join(compiled.FLAGS)}, CC={compiled.compiler()[0]}):")
    for n, name in ROBOTS.items():
        model = KinematicsModel(load_robot(ROOT / "config" / "robots" / f"{name}.yaml"))
        function = fk_function(model.grid, model.tol, model.max_iter, for_c=True)
        size = len(compiled.generated_c(function)) / 1e3
        before = os.times()
        built = compiled.compile_function(function, directory)[1]
        cpu = sum(os.times()[2:4]) - sum(before[2:4])
        start = time.perf_counter()
        again = compiled.compile_function(function, directory)[1]
        load = time.perf_counter() - start
        print(f"  N = {n}: {size:5.0f} kB of C, compiled in {built.compile_seconds:5.2f} s "
              f"(compiler CPU {cpu:5.2f} s); second build: cache hit = {again.cache_hit}, "
              f"{load * 1e3:.0f} ms (generate C, hash, load)")


def forward_kinematics(n, count, rounds):
    robot = load_robot(ROOT / "config" / "robots" / f"{ROBOTS[n]}.yaml")
    models = {"compiled": KinematicsModel(robot, compiled=True),
              "interpreted": KinematicsModel(robot, compiled=False)}
    fast, vm = models.values()
    rng = np.random.default_rng(0)
    ys = configurations(robot, count, rng)
    near = [(y + 1e-3 * rng.standard_normal(2 * n), fast.solve(y).X) for y in ys]
    err = max(np.abs(fast.solve(y).tip_position - reference_solve(robot, y)["tip_position"]).max()
              for y in ys[:5])
    gap = max(np.abs(fast.solve(y).tip_position - vm.solve(y).tip_position).max() for y in ys)
    zero = np.zeros(n - 1)
    rows = {
        "solve, cold": interleaved({k: m.solve for k, m in models.items()}, ys, rounds),
        "solve, warm": interleaved({k: lambda a, m=m: m.solve(a[0], X0=a[1])
                                    for k, m in models.items()}, near, rounds),
        "solve_many (batch)": {k: cpu_per_item(m.solve_many, [ys], rounds) / count
                               for k, m in models.items()},
        "bare Function call": interleaved({k: lambda y, m=m: m._fk_call(y, zero)
                                           for k, m in models.items()}, ys, rounds),
    }
    if n == 2:   # high_curvature in its snapping band: every solve searches the equilibria
        hc = load_robot(ROOT / "config" / "robots" / "high_curvature.yaml")
        band = [np.array([0.05, 0.12, 0.0, t]) for t in np.linspace(2.8, 3.5, 6)]
        rows["snapping band (search)"] = interleaved(
            {k: KinematicsModel(hc, compiled=k == "compiled").solve for k in models}, band,
            max(1, rounds // 3))
    print(f"\nN = {n} ({robot.name}), {count} configurations, 1 interval x 8 RK4 steps per "
          f"segment; tip error vs scipy {err:.1e} m, compiled vs interpreted {gap:.1e} m")
    print(f"  {'CPU per solve':24s} {'compiled [us]':>14s} {'interpreted [us]':>17s} {'ratio':>7s}")
    for label, t in rows.items():
        print(f"  {label:24s} {t['compiled'] * 1e6:14.1f} {t['interpreted'] * 1e6:17.1f} "
              f"{t['interpreted'] / t['compiled']:6.1f}x")


def opt_levels(rounds):
    """The Table 1 library at -O0..-O3: compile time against call time (why FLAGS has -O1)."""
    model = KinematicsModel(load_robot(ROOT / "config" / "robots" / "table1.yaml"))
    function = fk_function(model.grid, model.tol, model.max_iter, for_c=True)
    ys = configurations(model.robot, 30, np.random.default_rng(1))
    calls, builds = {}, {}
    flags = compiled.FLAGS
    try:
        for level in ("-O0", "-O1", "-O2", "-O3"):
            compiled.FLAGS = (level, *flags[1:])
            with tempfile.TemporaryDirectory() as directory:
                f, evaluation = compiled.compile_function(function, Path(directory))
                builds[level] = evaluation.compile_seconds
                call = compiled.BufferedCall(f, {2: model.params})
                calls[level] = lambda y, call=call: call(y, np.zeros(2))
    finally:
        compiled.FLAGS = flags
    times = interleaved(calls, ys, rounds)
    print("\nTable 1 library by optimisation level (compile wall time, bare call CPU):")
    for level in calls:
        print(f"  {level}: compiled in {builds[level]:5.2f} s, {times[level] * 1e6:6.1f} us a call")


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--configs", type=int, default=40)
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--opt-levels", action="store_true")
    args = parser.parse_args()
    print(machine_line())
    with tempfile.TemporaryDirectory() as directory:
        one_off_builds(Path(directory))
    for n in ROBOTS:
        forward_kinematics(n, args.configs, args.rounds)
    if args.opt_levels:
        opt_levels(args.rounds)


if __name__ == "__main__":
    main()
