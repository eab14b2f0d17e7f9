"""Soak: N plan requests, one after another, to a planner_node process; its memory over time,
latency percentiles, statuses, and requests counted against results (none may be lost).

The planner is the installed ``planner_node`` in its own process with the shipped parameters
(``share/ctcr_planner/config/planner.yaml``) and a small m (``--intervals``, default 5), on
localhost discovery in a ROS domain reserved with domain_coordinator; this process is the user.
Each request is a PlanRequest from paper 6.1's y(0) (``initial_controls``, so no joint state is
needed) to a random reachable target: the tip of a ``sample_configurations`` configuration of the
robot (seeded). Every ``--invalid-every``-th request has a NaN target instead (INVALID_REQUEST).
A request is sent when the previous one is answered (or after ``--timeout`` s without an answer:
then it counts as lost). The planner's RSS (``/proc/<pid>/status`` VmRSS; psutil is not in the
venv) is read after every request. Reports RSS at the start, after the warm-up (``--warm-up``
requests), at the end and its maximum, the growth after the warm-up, latency (request sent to its
PlanResult received) p50/p95/max, the statuses, and requests vs results (lost, duplicated).

    source scripts/env.sh && python bench/soak.py [--requests 1000] [--intervals 5]
"""

from __future__ import annotations

import argparse
import collections
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from ament_index_python.packages import get_package_share_directory  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402

from ctcr_planner.model import load_robot, shared_model  # noqa: E402
from ctcr_planner.model.robot import sample_configurations  # noqa: E402
from ctcr_planner.msg import PlanRequest, PlanResult  # noqa: E402
from ctcr_planner.nodes.common import resolve_robot_file  # noqa: E402
from ctcr_planner.nodes.sim_node import PAPER_INITIAL_CONTROLS  # noqa: E402
from ctcr_planner.nodes.topics import QOS  # noqa: E402
from ctcr_planner.ros2_run import PACKAGE  # noqa: E402
from machine import machine_line  # noqa: E402
from planner_process import planner_on_private_domain  # noqa: E402

# Every result: the user keeps them all (the planner's writer is latched, depth 10).
ALL_RESULTS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
STATUS_NAMES = {v: k[len("STATUS_"):] for k, v in vars(PlanResult).items()
                if k.startswith("STATUS_") and isinstance(v, int)}


def rss_mb(pid: int) -> float:
    """Resident set size of process ``pid`` [MB] (VmRSS of /proc/<pid>/status)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no VmRSS for process {pid}")


def targets(count: int, seed: int) -> np.ndarray:
    """``count`` reachable tip positions: tips of random configurations (sample_configurations)."""
    robot = load_robot(resolve_robot_file("robots/table1.yaml"))
    model = shared_model(robot)
    configurations = sample_configurations(robot, count, np.random.default_rng(seed))
    return np.array([model.solve(y).tip_position for y in configurations])


def request(request_id: str, target, valid: bool) -> PlanRequest:
    msg = PlanRequest(request_id=request_id, initial_controls=PAPER_INITIAL_CONTROLS)
    msg.header.frame_id = "ctcr_base"
    msg.target_position.x, msg.target_position.y, msg.target_position.z = (float(c) for c in target)
    if not valid:
        msg.target_position.y = float("nan")
    return msg


class User:
    """This process's node: publishes PlanRequests, keeps every PlanResult with its arrival time."""

    def __init__(self, context):
        self.node = rclpy.create_node("soak_user", context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.results: dict[str, list[tuple[float, PlanResult]]] = collections.defaultdict(list)
        self.node.create_subscription(PlanResult, "plan_result", self._on_result, ALL_RESULTS)
        self.publisher = self.node.create_publisher(PlanRequest, "plan_request", QOS["plan_request"])

    def _on_result(self, msg: PlanResult) -> None:
        self.results[msg.request_id].append((time.monotonic(), msg))

    def spin_until(self, condition, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not condition() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.005)
        return condition()


def soak(user: User, planner: subprocess.Popen, args) -> int:
    tips = targets(args.requests, args.seed)
    ids, sent, rss = [], {}, [(0, 0.0, rss_mb(planner.pid))]
    start = time.monotonic()
    checkpoints = set(np.linspace(0, args.requests, 11).astype(int)[1:])
    for k in range(args.requests):
        request_id = f"soak-{k}"
        valid = not (args.invalid_every and (k + 1) % args.invalid_every == 0)
        ids.append(request_id)
        sent[request_id] = time.monotonic()
        user.publisher.publish(request(request_id, tips[k], valid))
        user.spin_until(lambda: request_id in user.results, args.timeout)
        if planner.poll() is not None:
            print(f"planner_node exited with status {planner.returncode} at request {k}")
            break
        rss.append((k + 1, time.monotonic() - start, rss_mb(planner.pid)))
        if k + 1 in checkpoints:
            answered = sum(1 for i in ids if i in user.results)
            print(f"  {k + 1} requests, {answered} answered, {rss[-1][1]:.0f} s: RSS "
                  f"{rss[-1][2]:.1f} MB", flush=True)
    user.spin_until(lambda: all(i in user.results for i in ids), args.timeout)
    elapsed = time.monotonic() - start

    answers = [len(user.results.get(i, [])) for i in ids]
    lost, doubled = answers.count(0), sum(a > 1 for a in answers)
    latencies = np.array([user.results[i][0][0] - sent[i] for i in ids if user.results.get(i)])
    statuses = collections.Counter(STATUS_NAMES.get(user.results[i][0][1].status, "?")
                                   for i in ids if user.results.get(i))
    values = np.array([r for _, _, r in rss])
    warm = next(r for n, _, r in rss if n >= min(args.warm_up, len(ids)))
    print(f"{len(ids)} requests in {elapsed:.0f} s: {sum(a >= 1 for a in answers)} answered, "
          f"{lost} lost, {doubled} with more than one result")
    print("statuses: " + ", ".join(f"{n} {s}" for s, n in sorted(statuses.items())))
    if latencies.size:
        print(f"latency [s]: p50 {np.percentile(latencies, 50):.3f}, p95 "
              f"{np.percentile(latencies, 95):.3f}, max {latencies.max():.3f}")
    print(f"planner RSS [MB]: start {values[0]:.1f}, after {args.warm_up} requests (warm-up) "
          f"{warm:.1f}, end {values[-1]:.1f}, max {values.max():.1f}; growth after the warm-up "
          f"{values[-1] - warm:+.1f} MB")
    return 1 if lost or doubled else 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--requests", type=int, default=1000, help="plan requests in all")
    parser.add_argument("--intervals", type=int, default=5, help="planner parameter intervals (m)")
    parser.add_argument("--invalid-every", type=int, default=10,
                        help="every k-th request has a NaN target (0: none)")
    parser.add_argument("--warm-up", type=int, default=100, help="requests before RSS is compared")
    parser.add_argument("--timeout", type=float, default=60.0,
                        help="seconds to wait for one result before it counts as lost")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print(machine_line(), flush=True)
    params = Path(get_package_share_directory(PACKAGE)) / "config" / "planner.yaml"
    with planner_on_private_domain("--params-file", str(params),
                                   "-p", f"intervals:={args.intervals}") as (planner, context, _):
        user = User(context)
        if not user.spin_until(lambda: user.publisher.get_subscription_count() > 0, 60.0):
            raise RuntimeError("planner_node did not come up")
        return soak(user, planner, args)


if __name__ == "__main__":
    sys.exit(main())
