"""Streaming replanning through ROS (issue 17): a target moving along a circle, planner_node with
``streaming:=true`` and sim_node, each in its own process on a private domain.

    .venv/bin/python bench/streaming.py [--rate 20] [--seconds 10] [--radius 0.01] [--period 10]
                                        [--duration 0.5] [--intervals 2] [--lookahead 0.2]
                                        [--compiled | --against-vm]

The target (Table 1 robot) circles the tip of the sim's initial state (paper 6.1's y(0)) in the
horizontal plane, ``--radius`` m, one turn per ``--period`` s, sent as target_pose at ``--rate``
Hz for ``--seconds`` s. Prints: the share of the targets answered by a new trajectory
(planned_trajectory, then its PlanResult) within 100 ms of sending, the latency percentiles,
statuses; the sim's tip tracking error (tip_pose against the target sent last before it, and
after the stop); and, read from joint_states with the bench's own zero-order hold of the received
trajectories (each from its stamp), the largest deviation of the sim's joint velocity from the
commanded one, the velocity jumps at replacements and within the plans, and the distance of each
trajectory's first point from the sim's state when it took over. ``--against-vm``: the whole run
with the NLP in CasADi's VM, then compiled (``compiled_nlp``), and the ratios of the two.
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "bench")]

import subprocess  # noqa: E402

import rclpy  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from machine import machine_line  # noqa: E402
from planner_process import _stop, planner_on_private_domain  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from ctcr_planner.model import load_robot, shared_model  # noqa: E402
from ctcr_planner.msg import PlanResult  # noqa: E402
from ctcr_planner.nodes.topics import EXECUTED_TRAJECTORY_QOS, QOS  # noqa: E402
from ctcr_planner.ros2_run import PACKAGE, ros2_run_executable  # noqa: E402

PAPER_START = np.array([0.04, 0.06, 0.05, 0.5, 3.64, 3.84])
NS = 1e9
STATUS_NAMES = {getattr(PlanResult, name): name[7:] for name in dir(PlanResult)
                if name.startswith("STATUS_")}


def stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class Recorder:
    """The bench's node: targets out, everything else in, with receive times (time.monotonic)."""

    def __init__(self, context):
        self.node = rclpy.create_node("streaming_bench", context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.got = {name: [] for name in ("plan_result", "planned_trajectory", "joint_states",
                                          "tip_pose")}
        for name, kind, qos in (("plan_result", PlanResult, QOS["plan_result"]),
                                ("planned_trajectory", JointTrajectory, EXECUTED_TRAJECTORY_QOS),
                                ("joint_states", JointState, QOS["joint_states"]),
                                ("tip_pose", PoseStamped, QOS["tip_pose"])):
            self.node.create_subscription(kind, name, lambda m, n=name: self.got[n].append(
                (time.monotonic(), m)), qos)
        self.target_pub = self.node.create_publisher(PoseStamped, "target_pose", QOS["target_pose"])

    def spin_until(self, condition, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if condition():
                return True
            self.executor.spin_once(timeout_sec=0.005)
        return condition()

    def send(self, position) -> float:
        msg = PoseStamped()
        msg.header.frame_id = "ctcr_base"
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(c) for c in position)
        self.target_pub.publish(msg)
        return time.monotonic()


def commanded_velocity(trajectories, s: int) -> np.ndarray:
    """The bench's own zero-order hold: the newest trajectory started by s (its stamp)."""
    started = [t for t in trajectories if stamp(t) <= s]
    if not started:
        return None
    t = started[-1]
    times = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in t.points])
    tau = (s - stamp(t)) / NS
    if tau >= times[-1]:
        return np.zeros(len(t.points[0].velocities))
    return np.array(t.points[np.searchsorted(times, tau, side="right") - 1].velocities)


def execution_report(trajectories, states) -> None:
    """Velocities against the commanded ones, jumps at replacements and within plans, start
    errors (module docstring)."""
    first = stamp(trajectories[0])
    states = [(stamp(m), np.array(m.position), np.array(m.velocity)) for _, m in states
              if stamp(m) >= first]
    deviation = max(np.abs(v - commanded_velocity(trajectories, s)).max() for s, _, v in states)
    replacement_jumps, starts = [], []
    for k, after in enumerate(trajectories[1:], start=1):
        switch = stamp(after)
        old = commanded_velocity(trajectories[:k], switch)
        replacement_jumps.append(np.abs(np.array(after.points[0].velocities) - old).max())
    for t in trajectories:
        taking = [(s, p) for s, p, _ in states if s >= stamp(t)]
        if taking:
            s, p = taking[0]
            expected = np.array(t.points[0].positions) + np.array(t.points[0].velocities) * (s - stamp(t)) / NS
            starts.append(np.abs(p - expected).max())
    within = [np.abs(np.diff([p.velocities for p in t.points[:-1]], axis=0)).max()
              for t in trajectories if len(t.points) > 2]
    print(f"sim joint velocity vs the commanded one (bench's zero-order hold): max deviation "
          f"{deviation:.2e} over {len(states)} joint states")
    print(f"velocity jumps [m/s or rad/s]: at the {len(replacement_jumps)} replacements p50 "
          f"{np.percentile(replacement_jumps, 50):.4f}, max {max(replacement_jumps):.4f}; "
          f"within a plan (between its intervals) p50 {np.percentile(within, 50):.4f}, max "
          f"{max(within):.4f}")
    print(f"first point vs the sim's state when a trajectory took over: max {max(starts):.2e} "
          f"(m or rad), {sum(e > 1e-6 for e in starts)} of {len(starts)} above 1e-6")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=20.0)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--radius", type=float, default=0.01)
    ap.add_argument("--period", type=float, default=10.0)
    ap.add_argument("--duration", type=float, default=0.5, help="trajectory_duration [s]")
    ap.add_argument("--intervals", type=int, default=2, help="streaming_intervals")
    ap.add_argument("--lookahead", type=float, default=0.2, help="streaming_lookahead [s]")
    ap.add_argument("--time-limit", type=float, default=0.2, help="streaming_time_limit [s]")
    ap.add_argument("--compiled", action="store_true", help="compiled_nlp:=true")
    ap.add_argument("--against-vm", action="store_true",
                    help="run with compiled_nlp:=false first, then :=true, and print the ratios")
    args = ap.parse_args()
    print(machine_line())
    robot = load_robot(ROOT / "config" / "robots" / "table1.yaml")
    center = shared_model(robot).solve(PAPER_START).tip_position
    count = int(round(args.rate * args.seconds))
    angles = 2 * np.pi * np.arange(count) / (args.rate * args.period)
    targets = center + args.radius * np.stack([np.cos(angles) - 1, np.sin(angles), 0 * angles], 1)
    modes = (False, True) if args.against_vm else (args.compiled,)
    summaries = [streamed(args, targets, compiled) for compiled in modes]
    if args.against_vm:
        (vm, fast) = summaries
        print(f"\ncompiled against the VM in this run: within 100 ms {100 * fast['within']:.1f} % "
              f"against {100 * vm['within']:.1f} %; latency p50 {vm['p50'] / fast['p50']:.2f}x, "
              f"IPOPT p50 {vm['ipopt'] / fast['ipopt']:.2f}x")


def streamed(args, targets, compiled: bool) -> dict:
    """One bench run: planner_node (compiled_nlp as given) and sim_node processes, the targets
    streamed; prints the report and returns its summary (``run``)."""
    ros_args = ["-p", "streaming:=true", "-p", f"trajectory_duration:={args.duration}",
                "-p", f"streaming_intervals:={args.intervals}",
                "-p", f"streaming_lookahead:={args.lookahead}",
                "-p", f"streaming_time_limit:={args.time_limit}",
                "-p", f"compiled_nlp:={str(compiled).lower()}"]
    print(f"\ncircle of {1e3 * args.radius:g} mm, {args.period:g} s per turn, {len(targets)} "
          f"targets at {args.rate:g} Hz; planner {' '.join(ros_args[1::2])}")
    with planner_on_private_domain(*ros_args) as (planner, context, log):
        sim = subprocess.Popen([str(ros2_run_executable(PACKAGE, "sim_node"))],
                               stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT,
                               start_new_session=True)
        try:
            return run(Recorder(context), targets, log, args.rate)
        finally:
            _stop(sim)


def run(bench: Recorder, targets, log, rate: float) -> dict:
    """Streams the targets, prints the report; returns {'within': share answered within 100 ms,
    'p50': latency p50 [s], 'ipopt': IPOPT time p50 [s]}."""
    got = bench.got
    assert bench.spin_until(lambda: bench.target_pub.get_subscription_count() and got["joint_states"]
                            and "solver ready" in log.read_text(), 60), "planner or sim missing"
    bench.send(targets[0])   # warm-up: the first plan (IK, no warm start yet)
    assert bench.spin_until(lambda: got["plan_result"], 30)
    bench.spin_until(lambda: False, 1.0)
    results_before = len(got["plan_result"])
    trajectories_before = len(got["planned_trajectory"])
    sent, start = [], time.monotonic()
    for k, target in enumerate(targets):
        bench.spin_until(lambda: False, max(0.0, start + k / rate - time.monotonic()))
        sent.append(bench.send(target))
    bench.spin_until(lambda: len(got["plan_result"]) - results_before >= len(targets), 10)
    stop = time.monotonic()
    bench.spin_until(lambda: False, 2.0)   # the robot settles on the last target
    results = got["plan_result"][results_before:]
    by_id = {m.request_id: (t, m) for t, m in results}
    first_id = min(int(i.split("-")[1]) for i in by_id)
    latencies, statuses = [], {}
    for k, when in enumerate(sent):
        t, m = by_id.get(f"plan-{first_id + k}", (None, None))
        name = "missing" if m is None else STATUS_NAMES.get(m.status, str(m.status))
        statuses[name] = statuses.get(name, 0) + 1
        if m is not None and m.status in (PlanResult.STATUS_SUCCEEDED, PlanResult.STATUS_UNREACHABLE):
            latencies.append(t - when)
        else:
            latencies.append(np.inf)
    latencies = np.array(latencies)
    failures = {m.message[:160] for _, m in results if m.status not in (0, 1, 5)}
    for message in sorted(failures)[:3]:
        print(f"  e.g. {message}")
    within = np.mean(latencies <= 0.1)
    answered = latencies[np.isfinite(latencies)]
    print(f"\n{len(targets)} targets: {100 * within:.1f} % answered by a new trajectory within "
          f"100 ms; statuses {statuses}")
    print(f"target to PlanResult (after its trajectory) [ms]: p50 {1e3 * np.percentile(answered, 50):.1f}, "
          f"p95 {1e3 * np.percentile(answered, 95):.1f}, max {1e3 * answered.max():.1f}")
    solve = [m.solve_time for _, m in results if m.iterations]
    iterations = [m.iterations for _, m in results if m.iterations]
    print(f"IPOPT time per plan [ms]: p50 {1e3 * np.percentile(solve, 50):.1f}, p95 "
          f"{1e3 * np.percentile(solve, 95):.1f}; iterations p50 {np.median(iterations):.0f}, "
          f"max {max(iterations)}")
    tips = [(t, np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z]))
            for t, m in got["tip_pose"] if sent[0] <= t <= stop]
    errors = [np.linalg.norm(tip - targets[max(np.searchsorted(sent, t) - 1, 0)]) for t, tip in tips]
    last = got["tip_pose"][-1][1].pose.position
    final = np.linalg.norm(np.array([last.x, last.y, last.z]) - targets[-1])
    print(f"tip tracking error (tip_pose vs the target sent last) [mm]: p50 "
          f"{1e3 * np.percentile(errors, 50):.2f}, p95 {1e3 * np.percentile(errors, 95):.2f}, max "
          f"{1e3 * max(errors):.2f}; 2 s after the last target {1e3 * final:.3f} mm")
    execution_report([m for _, m in got["planned_trajectory"][trajectories_before:]],
                     got["joint_states"])
    return {"within": within, "p50": np.percentile(answered, 50), "ipopt": np.percentile(solve, 50)}


if __name__ == "__main__":
    main()
