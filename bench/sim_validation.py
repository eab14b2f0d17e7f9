"""How long sim_node takes to accept a large trajectory, and how long joint_states stall meanwhile.

For P points (default 100,000; 3 tubes, valid and slow, so no clamp), it times, in this process:

1. ``check_trajectory`` (joint names, sizes, finite values, times, the integration range) of the
   Python message and the VelocityProfile built from it, repeated ``--repeats`` times (median);
2. the rclpy round trip of the message (serialise + deserialise: what the executor did before
   the sim's callback when it subscribed deserialised messages);
3. ``parse_trajectory`` of the serialised message (what sim_node does now, raw subscription);
4. end to end: a SimNode at 100 Hz and a publisher in one single-threaded executor (the tests'
   harness, no discovery); the serialised trajectory is published and the largest gap between two
   joint_states received around its acceptance (EXECUTING) is reported, with the gaps' median.

    source scripts/env.sh && python bench/sim_validation.py [--points 100000]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from builtin_interfaces.msg import Duration  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint  # noqa: E402

from ctcr_planner.model.joints import controls_to_joints, joint_names  # noqa: E402
from ctcr_planner.msg import ExecutionStatus  # noqa: E402
from ctcr_planner.nodes.sim_node import PAPER_INITIAL_CONTROLS, SimNode, VelocityProfile  # noqa: E402
from ctcr_planner.nodes.trajectory_input import check_trajectory, parse_trajectory  # noqa: E402
from ctcr_planner.nodes.topics import EXECUTED_TRAJECTORY_QOS, QOS  # noqa: E402
from machine import machine_line  # noqa: E402

N_TUBES = 3


def large_trajectory(points: int, step: float = 1e-3) -> JointTrajectory:
    """``points`` points ``step`` s apart from the paper's y(0), rotating tube 1 slowly."""
    names = joint_names(N_TUBES)
    start = controls_to_joints(PAPER_INITIAL_CONTROLS, N_TUBES).tolist()
    velocity = [0.0] * len(names)
    velocity[names.index("tube1_rotation")] = 0.01
    msg = JointTrajectory(joint_names=names)
    for k in range(points):
        t = k * step
        sec = int(t)
        msg.points.append(JointTrajectoryPoint(
            positions=start, velocities=velocity,
            time_from_start=Duration(sec=sec, nanosec=int(round((t - sec) * 1e9)))))
    return msg


def time_validation(msg: JointTrajectory, repeats: int) -> float:
    runs = []
    for _ in range(repeats):
        start = time.perf_counter()
        times, _positions, velocities = check_trajectory(msg, N_TUBES)
        VelocityProfile(times, velocities)
        runs.append(time.perf_counter() - start)
    return statistics.median(runs)


def time_parse(data: bytes, repeats: int) -> float:
    runs = []
    for _ in range(repeats):
        start = time.perf_counter()
        _stamp, times, _positions, velocities = parse_trajectory(data, N_TUBES)
        VelocityProfile(times, velocities)
        runs.append(time.perf_counter() - start)
    return statistics.median(runs)


def time_round_trip(msg: JointTrajectory) -> tuple[float, float]:
    start = time.perf_counter()
    data = serialize_message(msg)
    middle = time.perf_counter()
    deserialize_message(data, JointTrajectory)
    return middle - start, time.perf_counter() - middle


def joint_state_gaps(data: bytes) -> tuple[float, float, int]:
    """(largest gap, median gap [s], joint_states counted) from 1 s before to 1 s after the
    trajectory was accepted, with the sim and this user in one single-threaded executor."""
    context = rclpy.Context()
    rclpy.init(context=context, args=[])
    executor = SingleThreadedExecutor(context=context)
    try:
        sim = SimNode(context=context, parameter_overrides=[Parameter("rate_hz", value=100.0)])
        user = rclpy.create_node("bench_user", context=context)
        for node in (sim, user):
            executor.add_node(node)
        stamps, statuses, published = [], [], []
        user.create_subscription(JointState, "joint_states", lambda m: (
            stamps.append(time.monotonic()),
            published.append(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec)), QOS["joint_states"])
        user.create_subscription(ExecutionStatus, "execution_status",
                                 lambda m: statuses.append((time.monotonic(), m.state)),
                                 QOS["execution_status"])
        publisher = user.create_publisher(JointTrajectory, "planned_trajectory",
                                          EXECUTED_TRAJECTORY_QOS)

        def spin_until(condition, timeout=60.0):
            deadline = time.monotonic() + timeout
            while not condition() and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.01)

        spin_until(lambda: publisher.get_subscription_count() > 0 and len(stamps) > 100)
        before = time.time()
        publisher.publish(data)   # serialised already: this process's own cost stays out
        sent = time.monotonic()
        publish_time = time.time() - before
        spin_until(lambda: any(s in (ExecutionStatus.STATE_EXECUTING, ExecutionStatus.STATE_REJECTED)
                               and t > sent for t, s in statuses))
        accepted = next(t for t, s in statuses if t > sent and s != ExecutionStatus.STATE_IDLE)
        spin_until(lambda: stamps[-1] > accepted + 1.0)
        window = [t for t in stamps if sent - 1.0 <= t <= accepted + 1.0]
        gaps = np.diff(window)
        # by the sim's own stamps, from the end of the publish call on (the sim's stall only)
        own = np.diff([p for p in published if p >= before + publish_time - 0.011])
        return float(gaps.max()), float(np.median(gaps)), len(window), float(own.max()), publish_time
    finally:
        executor.shutdown(timeout_sec=2.0)
        context.try_shutdown()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--points", type=int, default=100_000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(machine_line(), flush=True)
    msg = large_trajectory(args.points)
    print(f"{args.points} points: check_trajectory + VelocityProfile "
          f"{time_validation(msg, args.repeats):.3f} s (median of {args.repeats})", flush=True)
    serialise, deserialise = time_round_trip(msg)
    print(f"rclpy serialise {serialise:.3f} s, deserialise {deserialise:.3f} s", flush=True)
    data = serialize_message(msg)
    print(f"parse_trajectory (the serialised message, what sim_node runs) + VelocityProfile "
          f"{time_parse(data, args.repeats):.3f} s (median of {args.repeats})", flush=True)
    largest, median, count, own, publish_time = joint_state_gaps(data)
    print(f"joint_states around the acceptance (100 Hz, {count} messages): largest gap "
          f"{largest:.3f} s, median {median:.4f} s (received); after the publish call "
          f"({publish_time:.3f} s): largest gap {own:.3f} s (sim's stamps)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
