"""Highest message rate the recorder sustains with zero loss, for mixed traffic.

Traffic: 9 small messages (PoseStamped, ~90 B) for every planner-sized MarkerArray (12 LINE_STRIPs
of 60 points, ~18 kB), reliable, depth 100, published by this process at a paced rate for
``--seconds``; the recorder is the installed ``recorder_node`` in its own process (localhost
discovery, a private domain). A rate passes when metadata.yaml counts every published message.
The rate doubles until a trial fails, then bisects; the whole run stops after ``--budget`` s.

    source scripts/env.sh && python bench/record.py
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

import rclpy  # noqa: E402
import yaml  # noqa: E402
from geometry_msgs.msg import Point, PoseStamped  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from ctcr_planner.ros2_run import PACKAGE, ros2_run_executable  # noqa: E402

SMALL, LARGE = "/bench_small", "/bench_markers"
LARGE_EVERY = 10          # every 10th message is a MarkerArray
QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


def marker_array() -> MarkerArray:
    """A MarkerArray the size of a planned_backbone (12 line strips of 60 points)."""
    markers = []
    for k in range(12):
        marker = Marker(ns="backbone", id=k, type=Marker.LINE_STRIP)
        marker.points = [Point(x=1e-3 * j, y=1e-4 * k, z=0.1) for j in range(60)]
        markers.append(marker)
    return MarkerArray(markers=markers)


class Recorder:
    """recorder_node in a child process, recording the bench topics into ``bag``."""

    def __init__(self, bag: Path):
        self.bag = bag
        self.process = subprocess.Popen(
            [str(ros2_run_executable(PACKAGE, "recorder_node")), "--ros-args",
             "-p", f"bag:={bag}", "-p", "include:=['^/bench_']", "-p", "discovery_period:=0.1"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def stop(self) -> dict[str, int]:
        """SIGTERM, wait, and the per-topic counts of its metadata.yaml."""
        self.process.send_signal(signal.SIGTERM)
        self.process.wait(30)
        info = yaml.safe_load((self.bag / "metadata.yaml").read_text())
        return {t["topic_metadata"]["name"]: t["message_count"]
                for t in info["rosbag2_bagfile_information"]["topics_with_message_count"]}


def spin_until(node, condition, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        rclpy.spin_once(node, timeout_sec=0.01)
    return True


def trial(node, publishers, rate: float, seconds: float, workdir: Path) -> tuple[bool, float]:
    """Publish at ``rate`` msg/s into a fresh recorder; (zero loss, achieved rate)."""
    recorder = Recorder(workdir / f"rate_{int(rate)}")
    try:
        ok = spin_until(node, lambda: all(p.get_subscription_count() > 0
                                          for p in publishers.values()), 20.0)
        if not ok:
            raise RuntimeError("the recorder did not subscribe")
        time.sleep(0.3)   # let the reader side finish matching too
        small, large = PoseStamped(), marker_array()
        total = int(rate * seconds)
        start = time.monotonic()
        for i in range(total):
            delay = start + i / rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            if i % LARGE_EVERY == LARGE_EVERY - 1:
                publishers[LARGE].publish(large)
            else:
                publishers[SMALL].publish(small)
        achieved = total / (time.monotonic() - start)
        time.sleep(1.0)   # in flight
    finally:
        counts = recorder.stop()
    large_sent = total // LARGE_EVERY
    sent = {SMALL: total - large_sent, LARGE: large_sent}
    return all(counts.get(t, 0) == n for t, n in sent.items()), achieved


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="duration of one trial")
    parser.add_argument("--budget", type=float, default=55.0, help="total time limit [s]")
    parser.add_argument("--start-rate", type=float, default=250.0, help="first rate [msg/s]")
    args = parser.parse_args()

    rclpy.init()
    node = rclpy.create_node("bench_publisher")
    publishers = {SMALL: node.create_publisher(PoseStamped, SMALL, QOS),
                  LARGE: node.create_publisher(MarkerArray, LARGE, QOS)}
    sizes = {t: len(serialize_message(m)) for t, m in ((SMALL, PoseStamped()),
                                                      (LARGE, marker_array()))}
    mean_size = (sizes[SMALL] * (LARGE_EVERY - 1) + sizes[LARGE]) / LARGE_EVERY
    print(f"mixed traffic: {LARGE_EVERY - 1}x PoseStamped ({sizes[SMALL]} B) + 1x MarkerArray "
          f"({sizes[LARGE]} B), mean {mean_size:.0f} B/msg; {args.seconds:g} s per trial")
    deadline = time.monotonic() + args.budget
    best, failed, rate = 0.0, None, args.start_rate
    with tempfile.TemporaryDirectory() as tmp:
        while time.monotonic() + args.seconds + 4 < deadline:
            ok, achieved = trial(node, publishers, rate, args.seconds, Path(tmp))
            limited = achieved < 0.95 * rate
            print(f"  {rate:8.0f} msg/s (achieved {achieved:8.0f}, {achieved * mean_size / 1e6:5.1f}"
                  f" MB/s): {'zero loss' if ok else 'LOSS'}"
                  f"{'  [publisher-limited]' if limited else ''}", flush=True)
            if ok and not limited:
                best = rate
            elif ok:
                best = max(best, achieved)
                break
            else:
                failed = rate
            if failed is not None and failed - best <= 0.1 * failed:
                break
            rate = rate * 2 if failed is None else (best + failed) / 2
    node.destroy_node()
    rclpy.shutdown()
    bound = f" (loss at {failed:.0f} msg/s)" if failed else " (not reached: publisher or budget limit)"
    print(f"highest zero-loss rate: {best:.0f} msg/s = {best * mean_size / 1e6:.1f} MB/s{bound}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
