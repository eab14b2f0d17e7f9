"""Reach benchmark (issue 15): random reachable targets through the planner's reach mode.

    .venv/bin/python bench/reach.py [--targets 200] [--starts 4] [--kinds position tangent full]
                                    [--time-limit 3] [--seed 0]
    .venv/bin/python bench/reach.py --ros 40

``--ros N``: N targets of the same sampler as target_pose messages to planner_node (its shipped
parameters, m = 10) with sim_node executing each plan (0.5 s), one after another, each from where
the robot stopped (in-process nodes, the tests' harness); reports the plans' and the simulated
tips' errors and the time from target to result.

Targets are the tips (and for tangent/full targets the tip tangent / tip orientation) of random
configurations over the whole joint space (``sample_configurations``: rotations in [-2 pi, 2 pi],
a quarter of the length vectors with one exposed length at 95-100 % of its maximum), so every
target is reachable. Starts: the section 6.1 start y(0) (on a robot it fits: Table 1's) and the
rest of ``--starts`` random ones of the same sampler. Weights and units are planner_node's shipped defaults (lambda0 = 400, lambda2 = 50,
lambda3 = 5 in units of 0.1 m, FTL deviation with the derived y_FTL and distance smoothing 1e-2,
tolerance 1 mm and 1 deg,
reach mode, time limit 3 s). Reports per target kind: the share SUCCEEDED within 1 mm (and 1 deg),
the tip-error distribution, solve time p50/p95/max, IPOPT iterations, how often a fallback was
needed (a failed start, the attempt with y(t_m) fixed to the first IK solution, or the
straight-line plan), and every status.
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "bench"), str(ROOT / "test")]

from machine import machine_line  # noqa: E402

from ctcr_planner.model import load_robot  # noqa: E402
from ctcr_planner.model.robot import sample_configurations, sample_points_beyond  # noqa: E402
from ctcr_planner.ocp.problem import NAVIGATION_DISTANCE_SMOOTHING  # noqa: E402
from ctcr_planner.ocp import (OrientationMode, Planner, PlanProblem, PlanStatus,  # noqa: E402
                              TerminalMode, Weights)

PAPER_START = np.array([0.04, 0.06, 0.05, 0.5, 3.64, 3.84])
KINDS = {"position": OrientationMode.NONE, "tangent": OrientationMode.TANGENT,
         "full": OrientationMode.FULL}


def reach_problem(start, backbone, kind: str) -> PlanProblem:
    """planner_node's default request for the tip pose of ``backbone`` from ``start``."""
    mode = KINDS[kind]
    unit = lambda v: v / np.linalg.norm(v)   # noqa: E731 - the model's tip frame is unit to ~1e-5
    return PlanProblem(start, backbone.tip_position, Weights(400, 0, 50, 5),
                       orientation_mode=mode, target_tangent=unit(backbone.tip_tangent),
                       target_quaternion=unit(backbone.tip_quaternion), length_unit=0.1,
                       position_tolerance=1e-3, orientation_tolerance=np.radians(1.0),
                       terminal_mode=TerminalMode.CONSTRAINT,
                       distance_smoothing=NAVIGATION_DISTANCE_SMOOTHING)


def run_kind(planner, starts, targets, kind, time_limit):
    rows = []
    for start in starts:
        for backbone in targets:
            tic = time.perf_counter()
            result = planner.solve(reach_problem(start, backbone, kind), time_limit=time_limit)
            rows.append((result, time.perf_counter() - tic))
    return rows


def report(kind, rows):
    results = [r for r, _ in rows]
    times = np.array([t for _, t in rows])
    errors = np.array([r.tip_position_error for r in results])
    angles = np.degrees([r.tip_tangent_error for r in results])
    within = [r.status == PlanStatus.SUCCEEDED and r.tip_position_error <= 1e-3
              and (kind == "position" or np.degrees(r.tip_tangent_error) <= 1.0) for r in results]
    straight_line = sum("no optimal plan" in r.message for r in results)
    fixed = sum("fixed to the first IK solution" in r.message for r in results)
    later_start = sum("failed start" in r.message for r in results)
    limited = sum(r.message.count("time limit") + r.message.count("iteration limit") for r in results)
    final_limited = sum(r.status == PlanStatus.TIME_LIMIT for r in results)
    statuses = {}
    for r in results:
        statuses[r.status.name] = statuses.get(r.status.name, 0) + 1
    iterations = np.array([r.iterations for r in results])
    print(f"\n{kind} targets: {len(results)} requests")
    print(f"  SUCCEEDED within 1 mm{' and 1 deg' if kind != 'position' else ''}: "
          f"{sum(within)} ({100 * np.mean(within):.2f} %); statuses {statuses}")
    print(f"  tip error [mm]: p50 {1e3 * np.nanpercentile(errors, 50):.4f}, p95 "
          f"{1e3 * np.nanpercentile(errors, 95):.4f}, max {1e3 * np.nanmax(errors):.4f}"
          + (f"; tangent error [deg]: p95 {np.nanpercentile(angles, 95):.4f}, max "
             f"{np.nanmax(angles):.4f}" if kind != "position" else ""))
    print(f"  solve time [s]: p50 {np.percentile(times, 50):.3f}, p95 {np.percentile(times, 95):.3f}, "
          f"max {times.max():.3f}")
    print(f"  IPOPT iterations: p50 {np.percentile(iterations, 50):.0f}, max {iterations.max()}")
    print(f"  fallbacks: optimum from a later start {later_start}, optimum with y(t_m) fixed to "
          f"the first IK solution {fixed}, verified straight-line plan {straight_line}; IPOPT attempts stopped by the iteration or time limit {limited}; "
          f"answers TIME_LIMIT {final_limited}")
    for r, t in rows:
        if not (r.status == PlanStatus.SUCCEEDED and r.tip_position_error <= 1e-3):
            print(f"    {r.status.name} {1e3 * r.tip_position_error:.3f} mm {t:.2f} s: {r.message[:200]}")


def run_outside(planner, starts, count, rng, time_limit):
    """Targets outside the workspace (random directions, 0.35-1 m from the base; tube 1 is
    0.33 m long): each must be UNREACHABLE, with a plan to the nearest reachable tip."""
    targets = sample_points_beyond(count, rng, 0.35, 1.0)
    rows = []
    for start in starts:
        for target in targets:
            problem = reach_problem(start, planner.model.solve(start), "position")
            problem.target_position = target
            tic = time.perf_counter()
            result = planner.solve(problem, time_limit=time_limit)
            rows.append((result, time.perf_counter() - tic))
    times = np.array([t for _, t in rows])
    statuses = {}
    for r, _ in rows:
        statuses[r.status.name] = statuses.get(r.status.name, 0) + 1
    print(f"\noutside targets: {len(rows)} requests; statuses {statuses}; time [s] p50 "
          f"{np.percentile(times, 50):.3f}, p95 {np.percentile(times, 95):.3f}, max {times.max():.3f}; "
          f"nearest-tip distance to the target [m]: min "
          f"{min(r.tip_position_error for r, _ in rows):.4f}")


def run_ros(robot, count: int, rng) -> None:
    """The ``--ros`` mode (module docstring)."""
    from conftest import make_harness
    from rclpy.parameter import Parameter
    from test_nodes import Graph, pose

    from ctcr_planner.msg import ExecutionStatus
    from ctcr_planner.msg import PlanResult as PlanResultMsg

    harness = make_harness("single")
    graph = Graph(harness, planner=[Parameter("intervals", value=10)])
    graph.wait_for_joint_state()
    statuses, model = graph.received["execution_status"], Planner(robot, 1).model
    plan_errors, sim_errors, latencies, succeeded = [], [], [], 0
    try:
        for y in sample_configurations(robot, count, rng):
            target = model.solve(y).tip_position
            seen = len(statuses)
            tic = time.perf_counter()
            graph.publish("target_pose", pose(target))
            result = graph.next_result()
            latencies.append(time.perf_counter() - tic)
            succeeded += result.status == PlanResultMsg.STATUS_SUCCEEDED
            plan_errors.append(result.tip_position_error)
            harness.spin_until(lambda: any(s.state in (ExecutionStatus.STATE_SUCCEEDED,
                                                       ExecutionStatus.STATE_REJECTED)
                                           for s in statuses[seen:]))
            tip = graph.after_now("tip_pose").pose.position
            sim_errors.append(float(np.linalg.norm(np.array([tip.x, tip.y, tip.z]) - target)))
    finally:
        harness.close()
    plan_errors, sim_errors = 1e3 * np.array(plan_errors), 1e3 * np.array(sim_errors)
    print(f"\nthrough ROS: {count} target_poses in a row: {succeeded} SUCCEEDED; plan tip error "
          f"[mm] max {plan_errors.max():.4f} ({np.sum(plan_errors <= 1)} within 1 mm); sim tip_pose "
          f"error [mm] max {sim_errors.max():.4f} ({np.sum(sim_errors <= 1)} within 1 mm); target "
          f"to result [s] p50 {np.percentile(latencies, 50):.3f}, p95 "
          f"{np.percentile(latencies, 95):.3f}, max {max(latencies):.3f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robot", default=str(ROOT / "config" / "robots" / "table1.yaml"))
    ap.add_argument("--targets", type=int, default=200)
    ap.add_argument("--starts", type=int, default=4)
    ap.add_argument("--kinds", nargs="+", default=list(KINDS), choices=list(KINDS))
    ap.add_argument("--time-limit", type=float, default=3.0)
    ap.add_argument("--intervals", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--outside", type=int, default=25, metavar="N",
                    help="N targets outside the workspace per start (UNREACHABLE expected)")
    ap.add_argument("--ros", type=int, default=0, metavar="N",
                    help="send N targets through planner_node and sim_node instead")
    args = ap.parse_args()
    print(machine_line())
    robot = load_robot(args.robot)
    if args.ros:
        return run_ros(robot, args.ros, np.random.default_rng(args.seed))
    planner = Planner(robot, intervals=args.intervals)
    rng = np.random.default_rng(args.seed)
    paper = [PAPER_START] if robot.n_tubes == 3 and robot.lengths_feasible(PAPER_START[:3]) else []
    starts = paper + list(sample_configurations(robot, args.starts - len(paper), rng))
    targets = [planner.model.solve(y) for y in sample_configurations(robot, args.targets, rng)]
    print(f"robot {robot.name}, m = {args.intervals}, {len(targets)} targets x {len(starts)} starts, "
          f"seed {args.seed}, time limit {args.time_limit} s")
    for kind in args.kinds:
        report(kind, run_kind(planner, starts, targets, kind, args.time_limit))
    if args.outside:
        run_outside(planner, starts, args.outside, rng, args.time_limit)


if __name__ == "__main__":
    main()
