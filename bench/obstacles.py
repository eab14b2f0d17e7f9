"""Obstacle benchmark (issue 21): seeded random feasible scenes through reach mode.

    .venv/bin/python bench/obstacles.py [--scenes 100] [--seed 0] [--time-limit 20]
                                        [--scaling-scenes 3] [--sizes 10 100 1000]

Scenes (each from its own seed): a random start y(0) (``sample_configurations``, rotations in
[-pi, pi]) and a target, the tip of y(0) turned by up to +-1.2 rad with lengths changed by up to
+-15 mm. The obstacle-free plan F (planner_node's defaults: reach mode, lambda0 = 400, lambda2 =
50, lambda3 = 5 in units of 0.1 m, 1 mm) is computed, and a known collision-free detour D: y(0) to
y_mid to F's end, straight in the joints, y_mid the midpoint with every length at 60 % (the robot
retracts). One to three obstacles (spheres, or capsules across the backbone) are centred on F's
backbone between t = 0.35 and 0.65 and between 60 % and 100 % of its length, each as large as
keeps every backbone of D (40 configurations, densified to 0.5 mm) and of F's start and end
1 mm + CLEARANCE_MARGIN away: so F passes through them and D proves that a plan with the
clearance exists. The scene is planned with clearance 1 mm.

Reported: the share SUCCEEDED with the tip within 1 mm and the smallest clearance >= 0 by an
independent check (a 48-step forward-kinematics model at 10 points per interval, its samples
(<= 2.1 mm apart; chords within ~10 um of the curve) densified linearly to 0.5 mm, closed-form
sphere and capsule distances written here), the distribution of that clearance, the time per
request (wall and the process's CPU time: on a shared machine the wall time is the CPU time
times the load), statuses. Scaling: for ``--scaling-scenes`` scenes,
background spheres (radius 2-5 mm, at least 30 mm from F, D and y(0)'s backbone) are added up to
each of ``--sizes`` primitives; the CPU times of the requests (median of 3, after a warm-up solve
so that NLP builds are not counted) are compared within the run.
"""

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "bench")]

from machine import machine_line  # noqa: E402

from ctcr_planner.config import default_robot_file  # noqa: E402
from ctcr_planner.model import KinematicsError, KinematicsModel, load_robot  # noqa: E402
from ctcr_planner.model.primitives import Capsule, Sphere  # noqa: E402
from ctcr_planner.model.robot import sample_configurations  # noqa: E402
from ctcr_planner.model.scene import Scene  # noqa: E402
from ctcr_planner.ocp import Planner, PlanProblem, PlanStatus, TerminalMode, Weights  # noqa: E402
from ctcr_planner.ocp.problem import NAVIGATION_DISTANCE_SMOOTHING  # noqa: E402

CLEARANCE = 1e-3
CLEARANCE_MARGIN = 1e-3   # D keeps clearance + this from every obstacle
RADII = (2e-3, 6e-3)


def radii_at(robot, s, L):
    """Surface radius at arclengths s: the outermost tube k present (s <= l_k)."""
    exposed = np.cumsum(np.asarray(L)[::-1])[::-1]
    return np.array([max(t.outer_radius for t, l in zip(robot.tubes, exposed) if si <= l + 1e-12)
                     for si in s])


def dense(backbone, spacing=5e-4):
    s = np.append(np.arange(0.0, backbone.s[-1], spacing), backbone.s[-1])
    return s, np.column_stack([np.interp(s, backbone.s, backbone.r[:, i]) for i in range(3)])


def distance(obstacle, points):
    """Closed-form signed distance of points to a sphere or capsule (written for this bench)."""
    if isinstance(obstacle, Sphere):
        return np.linalg.norm(points - obstacle.center, axis=1) - obstacle.radius
    a, b = obstacle.start, obstacle.end
    t = np.clip((points - a) @ (b - a) / np.dot(b - a, b - a), 0, 1)
    return np.linalg.norm(points - (a + t[:, None] * (b - a)), axis=1) - obstacle.radius


def motion(model, controls, per_interval):
    """Backbones of the piecewise-linear motion through ``controls``, per_interval per leg."""
    backbones, X = [], None
    for k in range(len(controls) - 1):
        for j in range(per_interval + (k == len(controls) - 2)):
            y = controls[k] + j / per_interval * (controls[k + 1] - controls[k])
            y[:3] = np.maximum(y[:3], 0.0)
            backbone = model.solve(y, X0=X)
            X = backbone.X
            backbones.append(backbone)
    return backbones


def clearance_of(robot, obstacles, backbones):
    lowest = np.inf
    for backbone in backbones:
        s, points = dense(backbone)
        radii = radii_at(robot, s, backbone.y[:3])
        for obstacle in obstacles:
            lowest = min(lowest, float(np.min(distance(obstacle, points) - radii)))
    return lowest


def reach_problem(y0, target, obstacles=()):
    return PlanProblem(y0, target, Weights(400, 0, 50, 5), length_unit=0.1, position_tolerance=1e-3,
                       terminal_mode=TerminalMode.CONSTRAINT,
                       distance_smoothing=NAVIGATION_DISTANCE_SMOOTHING,
                       obstacles=Scene(obstacles), clearance=CLEARANCE)


def make_scene(planner, fine, seed):
    """(problem, free plan, detour backbones) of one seeded feasible scene, or None."""
    rng = np.random.default_rng(seed)
    robot = planner.robot
    y0 = sample_configurations(robot, 1, rng, near_limit_share=0.0, max_rotation=np.pi)[0]
    y1 = y0.copy()
    y1[3:] += rng.uniform(-1.2, 1.2) + rng.uniform(-0.2, 0.2, 3)
    y1[:3] = np.clip(y1[:3] + rng.uniform(-0.015, 0.015, 3), 0.005, None)
    if not robot.lengths_feasible(y1[:3]):
        return None
    try:
        target = fine.solve(y1).tip_position
        free = planner.solve(reach_problem(y0, target), time_limit=10)
        if free.status != PlanStatus.SUCCEEDED:
            return None
        middle = (y0 + free.controls[-1]) / 2
        middle[:3] *= 0.6
        detour = motion(fine, np.array([y0, middle, free.controls[-1]]), 20)
        free_backbones = motion(fine, free.controls, 2)
    except KinematicsError:
        return None
    keep_clear = [dense(b)[1] for b in detour + [free_backbones[0], free_backbones[-1]]]
    keep_clear = np.vstack(keep_clear)
    limit = CLEARANCE + CLEARANCE_MARGIN + robot.outer_radii.max()
    obstacles, wanted = [], int(rng.integers(1, 4))
    for _ in range(40):
        if len(obstacles) == wanted:
            break
        backbone = free_backbones[int(rng.integers(int(0.35 * 20), int(0.65 * 20) + 1))]
        s, points = dense(backbone)
        j = int(rng.integers(int(0.6 * len(s)), len(s)))
        center = points[j]
        room = float(np.min(np.linalg.norm(keep_clear - center, axis=1))) - limit
        radius = min(RADII[1], room)
        if radius < RADII[0]:
            continue
        if rng.uniform() < 0.3:   # a capsule across the backbone
            tangent = points[min(j + 1, len(s) - 1)] - points[max(j - 1, 0)]
            across = np.cross(tangent, rng.standard_normal(3))
            across *= rng.uniform(0.003, 0.008) / np.linalg.norm(across)
            capsule = Capsule(center - across, center + across, radius)
            room = float(np.min(distance(capsule, keep_clear))) + radius - limit
            if room >= RADII[0]:
                obstacles.append(Capsule(center - across, center + across, min(radius, room)))
        else:
            obstacles.append(Sphere(center, radius))
    if not obstacles or clearance_of(robot, obstacles, detour) < CLEARANCE + CLEARANCE_MARGIN - 1e-9:
        return None
    return reach_problem(y0, target, obstacles), free, detour


def solve_scene(planner, fine, problem, time_limit):
    tic, cpu = time.perf_counter(), time.process_time()
    result = planner.solve(problem, time_limit=time_limit)
    elapsed = (time.perf_counter() - tic, time.process_time() - cpu)
    if not result.status.has_plan:
        return result, elapsed, np.nan, np.nan
    backbones = motion(fine, result.controls, 10)
    lowest = clearance_of(planner.robot, problem.obstacles.obstacles, backbones)
    tip_error = float(np.linalg.norm(backbones[-1].tip_position - problem.target_position))
    return result, elapsed, lowest, tip_error


def background(rng, count, avoid, limit=0.03):
    """``count`` spheres at least ``limit`` from the points ``avoid``."""
    spheres = []
    while len(spheres) < count:
        center = rng.uniform([-0.2, -0.2, 0.0], [0.2, 0.2, 0.3])
        radius = rng.uniform(2e-3, 5e-3)
        if np.min(np.linalg.norm(avoid - center, axis=1)) > limit + radius:
            spheres.append(Sphere(center, radius))
    return spheres


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--time-limit", type=float, default=20.0)
    parser.add_argument("--scaling-scenes", type=int, default=3)
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 100, 1000])
    args = parser.parse_args(argv)
    print(machine_line())
    robot = load_robot(default_robot_file())
    planner = Planner(robot, intervals=10)
    fine = KinematicsModel(robot, substeps=48)
    rows, seed, scenes = [], args.seed, []
    while len(rows) < args.scenes:
        made = make_scene(planner, fine, seed)
        seed += 1
        if made is None:
            continue
        problem, free, detour = made
        free_clearance = clearance_of(robot, problem.obstacles.obstacles, motion(fine, free.controls, 10))
        result, elapsed, lowest, tip_error = solve_scene(planner, fine, problem, args.time_limit)
        ok = (result.status == PlanStatus.SUCCEEDED and lowest >= 0 and tip_error <= 1e-3)
        rows.append((result, elapsed, lowest, tip_error, free_clearance, ok))
        scenes.append(made)
        print(f"scene {len(rows):3d} (seed {seed - 1}): {len(problem.obstacles)} obstacle(s), free plan "
              f"clearance {1e3 * free_clearance:7.3f} mm -> {result.status.name:11s} "
              f"clearance {1e3 * lowest:7.3f} mm (planner {1e3 * result.min_clearance:7.3f}), tip "
              f"{1e3 * tip_error:6.3f} mm, {elapsed[0]:6.2f} s (CPU {elapsed[1]:5.2f} s) "
              f"{'ok' if ok else 'FAIL ' + result.message[:160]}",
              flush=True)
    report(rows)
    if args.scaling_scenes:
        scaling(planner, fine, scenes[:args.scaling_scenes], args.sizes, args.time_limit)
    return 0


def report(rows):
    ok = [r[-1] for r in rows]
    lowest = np.array([r[2] for r in rows if r[0].status.has_plan])
    times = np.array([r[1][0] for r in rows])
    cpu = np.array([r[1][1] for r in rows])
    free = np.array([r[4] for r in rows])
    statuses = {}
    for r in rows:
        statuses[r[0].status.name] = statuses.get(r[0].status.name, 0) + 1
    print(f"\n{sum(ok)} of {len(rows)} scenes SUCCEEDED, collision-free by the independent check "
          f"and tip within 1 mm ({100 * sum(ok) / len(rows):.0f} %); statuses {statuses}")
    print(f"obstacle-free plans: clearance < 0 in {int(np.sum(free < 0))} of {len(rows)} scenes "
          f"(median {1e3 * np.median(free):.2f} mm)")
    if lowest.size:
        print(f"independent smallest clearance of the plans [mm]: min {1e3 * lowest.min():.3f}, "
              f"p5 {1e3 * np.percentile(lowest, 5):.3f}, median {1e3 * np.median(lowest):.3f}")
    for name, values in (("wall", times), ("CPU", cpu)):
        print(f"{name} time per request [s]: p50 {np.median(values):.2f}, "
              f"p95 {np.percentile(values, 95):.2f}, max {values.max():.2f}")
    refined = sum("refinement" in r[0].message for r in rows)
    print(f"plans that needed a clearance refinement: {refined}")


def scaling(planner, fine, scenes, sizes, time_limit):
    print("\nsolve time against the number of primitives (median of 3 solves, after a warm-up):")
    totals = {size: [] for size in sizes}
    for problem, free, detour in scenes:
        near = list(problem.obstacles.obstacles)
        avoid = np.vstack([dense(b)[1] for b in detour + motion(fine, free.controls, 2)])
        clutter = background(np.random.default_rng(len(near)), max(sizes) - len(near), avoid)
        planner.solve(problem, time_limit=time_limit)   # builds
        for size in sizes:
            scene = Scene(near + clutter[:size - len(near)])
            timed = []
            for _ in range(3):
                cpu = time.process_time()
                result = planner.solve(dataclasses.replace(problem, obstacles=scene),
                                       time_limit=time_limit)
                timed.append(time.process_time() - cpu)
            totals[size].append(np.median(timed))
            print(f"  {size:5d} primitives: CPU {np.median(timed):6.3f} s ({result.status.name}, "
                  f"min clearance {1e3 * result.min_clearance:.3f} mm)", flush=True)
    base = np.mean(totals[sizes[0]])
    for size in sizes:
        print(f"  mean over the scenes, {size:5d} primitives: CPU {np.mean(totals[size]):6.3f} s, "
              f"{np.mean(totals[size]) / base:.2f}x the {sizes[0]}-primitive time")


if __name__ == "__main__":
    sys.exit(main())
