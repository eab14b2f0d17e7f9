"""Forward-kinematics benchmark: CasADi model vs the scipy shooting reference, same process.

    .venv/bin/python bench/fk.py [--robot config/robots/table1.yaml] [--configs 30]

Cold start: from beta(0) = 0 (scipy: root from 0). Warm start: from the solution at a
neighbouring configuration (dy ~ 1e-3). The scipy tolerance is the loosest rtol whose tip error
(vs a tight rtol = 1e-11 reference) is no larger than the model's: equal tip accuracy.
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "test")]

from ctcr_planner.model import KinematicsModel, load_robot  # noqa: E402
from reference_bvp import reference_solve  # noqa: E402


def configs(robot, count, rng):
    n, ys = robot.n_tubes, []
    while len(ys) < count:
        L = rng.uniform(0.02, 0.07, n)
        if robot.lengths_feasible(L):
            ys.append(np.concatenate([L, rng.uniform(-np.pi, np.pi, n)]))
    return ys


def per_call(fn, items, repeat=1):
    t = time.perf_counter()
    for _ in range(repeat):
        for it in items:
            fn(it)
    return (time.perf_counter() - t) / (repeat * len(items))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--robot", default=str(ROOT / "config" / "robots" / "table1.yaml"))
    ap.add_argument("--configs", type=int, default=30)
    ap.add_argument("--substeps", type=int, default=8)
    ap.add_argument("--intervals", type=int, default=1)
    args = ap.parse_args()
    robot = load_robot(args.robot)
    model = KinematicsModel(robot, intervals_per_segment=args.intervals, substeps=args.substeps)
    rng = np.random.default_rng(0)
    ys = configs(robot, args.configs, rng)
    dys = [y + 1e-3 * rng.standard_normal(y.size) for y in ys]
    exact = [reference_solve(robot, y)["tip_position"] for y in dys]

    sols = [model.solve(y) for y in ys]
    err = max(np.abs(model.solve(y).tip_position - e).max() for y, e in zip(dys, exact))
    rtol = next(rt for rt in (1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11)
                if max(np.abs(reference_solve(robot, y, rt, rt * 1e-2)["tip_position"] - e).max()
                       for y, e in zip(dys, exact)) <= err)
    ref = [reference_solve(robot, y, rtol, rtol * 1e-2) for y in ys]

    t_cold = per_call(lambda y: model.solve(y), dys, repeat=20)
    t_warm = per_call(lambda i: model.solve(dys[i], X0=sols[i].X), range(len(ys)), repeat=20)
    s_cold = per_call(lambda y: reference_solve(robot, y, rtol, rtol * 1e-2), dys)
    s_warm = per_call(lambda i: reference_solve(robot, dys[i], rtol, rtol * 1e-2,
                                                beta0_guess=ref[i]["beta0"]), range(len(ys)))
    print(f"robot {robot.name} (N = {robot.n_tubes}), {len(ys)} configurations, "
          f"{args.intervals} interval(s) x {args.substeps} RK4 steps per segment, "
          f"NLP size per pseudo-time node {model.nx * model.n_nodes}")
    print(f"tip error vs scipy rtol=1e-11: model {err:.2e} m; scipy at rtol={rtol:.0e} no worse")
    print(f"{'':6s} {'casadi [ms]':>12s} {'scipy [ms]':>12s} {'ratio':>8s}")
    for name, tc, ts in (("cold", t_cold, s_cold), ("warm", t_warm, s_warm)):
        print(f"{name:6s} {tc * 1e3:12.3f} {ts * 1e3:12.2f} {ts / tc:8.0f}x")
    snapping_band()


def snapping_band():
    """The stability search (issue 16): solves of config/robots/high_curvature.yaml at overlap
    0.12 m, outside its snapping band (stable at once) and inside it (Newton from beta(0) = 0
    lands on the unstable equilibrium, equilibria() searches). Every solve inside the band needs
    the search, so this is its cost; a stable solve includes only the margin."""
    model = KinematicsModel(load_robot(ROOT / "config" / "robots" / "high_curvature.yaml"))
    outside, inside = ([np.array([0.05, 0.12, 0.0, t]) for t in thetas]
                       for thetas in (np.linspace(-0.6, 0.6, 10), np.linspace(2.8, 3.5, 10)))
    t_out = per_call(model.solve, outside, repeat=5)
    t_in = per_call(model.solve, inside)
    margins = [model.solve(y).stability_margin for y in inside]
    print(f"high_curvature: stable solve {t_out * 1e3:.3f} ms; inside the snapping band (search "
          f"over {model._n_starts} starts) {t_in * 1e3:.1f} ms, returned margins >= {min(margins):.2f}")


if __name__ == "__main__":
    main()
