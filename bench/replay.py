"""How closely a replay follows the recorded timing on the real clock (the tests check the pacing on
a stand-in clock, test_bag_replay.py).

    source scripts/env.sh && python bench/replay.py [--messages 200] [--gap 0.01] [--rate 2]

In one process (discovery off): ``--messages`` PoseStamped, ``--gap`` s apart, are recorded into a
bag (BagRecorder), then replayed at ``--rate`` (BagReplayer) into a raw subscriber that notes each
message's send time. The error of a message is its send time minus its log time over the rate,
less the smallest such difference (a pacer is never early: the error is how late it is). Baseline, same process: a loop that publishes the same
bytes on the same schedule with ``time.sleep`` (what the operating system's timers allow). Printed:
median, 95th percentile and largest error of both, and the ratios.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from machine import machine_line  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from ctcr_planner.bag.reader import Bag  # noqa: E402
from ctcr_planner.bag.recorder import BagRecorder  # noqa: E402
from ctcr_planner.bag.replay import BagReplayer  # noqa: E402

TOPIC = "/bench_replay"
QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def spin_until(executor, condition, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise RuntimeError("timed out")
        executor.spin_once(timeout_sec=0.01)


def record(executor, node, bag: Path, messages: int, gap: float) -> None:
    """``messages`` PoseStamped on TOPIC, ``gap`` s apart, into a new bag."""
    recorder = BagRecorder(node, bag, include=[f"^{TOPIC}$"], discovery_period=0.05)
    publisher = node.create_publisher(PoseStamped, TOPIC, QOS)
    spin_until(executor, lambda: publisher.get_subscription_count() > 0)
    start = time.monotonic()
    for i in range(messages):
        while (remaining := start + i * gap - time.monotonic()) > 0:
            executor.spin_once(timeout_sec=remaining)
        msg = PoseStamped()
        msg.pose.position.x = float(i)
        publisher.publish(msg)
    spin_until(executor, lambda: recorder.message_count >= messages)
    recorder.close()
    node.destroy_publisher(publisher)


def send_times(executor, node, publish_all) -> np.ndarray:
    """Send times [s] of the messages a subscriber on TOPIC gets from ``publish_all(wait)``, which
    publishes them and returns their number (``wait(condition)`` spins until it holds)."""
    sent = []
    subscription = node.create_subscription(
        PoseStamped, TOPIC, lambda data, info: sent.append(info["source_timestamp"] / 1e9), QOS,
        raw=True)
    count = publish_all(lambda condition: spin_until(executor, condition))
    spin_until(executor, lambda: len(sent) >= count)
    node.destroy_subscription(subscription)
    return np.array(sent)


def lateness(sent: np.ndarray, schedule: np.ndarray) -> np.ndarray:
    """How much later than the earliest message (against the schedule) each message was sent: a
    pacer is never early, so this is its error without the offset of the first send."""
    behind = sent - schedule
    return behind - behind.min()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--messages", type=int, default=200)
    parser.add_argument("--gap", type=float, default=0.01, help="s between recorded messages")
    parser.add_argument("--rate", type=float, default=2.0, help="playback speed factor")
    args = parser.parse_args()
    print(machine_line(), flush=True)
    rclpy.init()
    executor = SingleThreadedExecutor()
    node = rclpy.create_node("bench_replay")
    executor.add_node(node)
    with tempfile.TemporaryDirectory() as tmp:
        record(executor, node, Path(tmp) / "bag", args.messages, args.gap)
        bag = Bag(Path(tmp) / "bag")
        recorded = list(bag.messages())
        schedule = np.array([m.log_time for m in recorded]) / 1e9 / args.rate

        def replayed(wait):
            replayer = BagReplayer(node, bag, rate=args.rate)
            replayer.start()
            wait(replayer.done.is_set)
            return replayer.published

        def slept(wait):
            publisher = node.create_publisher(PoseStamped, TOPIC, QOS)
            wait(lambda: publisher.get_subscription_count() > 0)
            start = time.monotonic()
            for message, at in zip(recorded, schedule - schedule[0]):
                time.sleep(max(start + at - time.monotonic(), 0.0))
                publisher.publish(message.data)
            node.destroy_publisher(publisher)
            return len(recorded)

        results = {"replay": lateness(send_times(executor, node, replayed), schedule),
                   "sleep loop (baseline)": lateness(send_times(executor, node, slept), schedule)}
    node.destroy_node()
    rclpy.shutdown()
    print(f"{len(recorded)} messages recorded {args.gap:g} s apart, replayed at rate {args.rate:g}")
    print(f"{'pacing error [ms]':24s} {'median':>8} {'p95':>8} {'max':>8}")
    for name, error in results.items():
        print(f"{name:24s} " + " ".join(f"{1e3 * v:8.3f}" for v in
                                         (np.median(error), np.percentile(error, 95), error.max())))
    replay, baseline = results.values()
    print("replay / baseline: median {:.2f}x, p95 {:.2f}x, max {:.2f}x".format(
        *(f(replay) / max(f(baseline), 1e-9) for f in (np.median, lambda e: np.percentile(e, 95),
                                                       np.max))))


if __name__ == "__main__":
    main()
