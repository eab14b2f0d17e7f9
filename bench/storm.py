"""Requests against results under load: planner_node under a burst of topic requests and a storm of
concurrent service calls, probed during a long solve, and stopped by SIGINT mid-solve.

The planner is the installed ``planner_node`` in its own process (localhost discovery, a ROS domain
reserved with domain_coordinator); this process is the user. Phases:

1. burst: ``--burst`` PlanRequests (paper 6.1, m = 10) published on ``plan_request`` at once;
2. service storm: ``--clients`` clients each send ``--calls`` ComputePlan calls at once;
3. probes: during a long solve (m = 200, swept area, time limit ``--long``; it runs into the
   limit) sent by service, the latency of a parameter query (``get_parameters``) and of an
   invalid (NaN) request answered on ``plan_result``;
4. service against topic: the same plan (6.1, m = 60, lambda2 = 200, about 1 s) ``--repeats``
   times each way, request-to-answer wall time;
5. SIGINT: a long solve by topic, preempted by one by service, then SIGINT to the planner.

Each phase counts requests against results per request id (exactly one each, none missing).

    source scripts/env.sh && python bench/storm.py
"""

from __future__ import annotations

import argparse
import collections
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
sys.path.insert(0, str(Path(__file__).resolve().parent))

import rclpy  # noqa: E402
from rcl_interfaces.srv import GetParameters  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402

from ctcr_planner.msg import PlanRequest, PlanResult  # noqa: E402
from ctcr_planner.nodes.sim_node import PAPER_INITIAL_CONTROLS  # noqa: E402
from ctcr_planner.nodes.topics import COMPUTE_PLAN_SERVICE, QOS  # noqa: E402
from ctcr_planner.srv import ComputePlan  # noqa: E402
from machine import machine_line  # noqa: E402
from planner_process import planner_on_private_domain  # noqa: E402

# Every result, also of a burst: the user side keeps them all (the planner's writer is latched).
ALL_RESULTS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
DEEP_SERVICE = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
WAIT = 60.0       # s, default upper bound of a wait (reached only when something is lost)


def request_6_1(request_id: str, **fields) -> PlanRequest:
    """Paper example 6.1 with its initial controls (independent of any joint state)."""
    values = dict(lambda0=400.0, lambda2=50.0, lambda3=5.0, length_unit=0.1,
                  position_tolerance=0.01, intervals=10, initial_controls=PAPER_INITIAL_CONTROLS)
    request = PlanRequest(request_id=request_id, **{**values, **fields})
    request.header.frame_id = "ctcr_base"
    request.target_position.x, request.target_position.z = -0.04, 0.10
    return request


def long_request(request_id: str, seconds: float) -> PlanRequest:
    """A solve that runs into its time limit of ``seconds`` (m = 200, swept area: over 60 s)."""
    return request_6_1(request_id, intervals=200, lambda2=200.0,
                       volume_measure=PlanRequest.VOLUME_SWEPT_AREA, time_limit=seconds)


def medium_request(request_id: str) -> PlanRequest:
    """A solve of about 1 s that converges (m = 60, lambda2 = 200)."""
    return request_6_1(request_id, intervals=60, lambda2=200.0)


class User:
    """This process's node: publishes requests, calls the service, keeps every PlanResult."""

    def __init__(self, context, clients: int):
        self.node = rclpy.create_node("storm_user", context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.results: dict[str, list[tuple[float, PlanResult]]] = collections.defaultdict(list)
        self.node.create_subscription(PlanResult, "plan_result", self._on_result, ALL_RESULTS)
        self.publisher = self.node.create_publisher(PlanRequest, "plan_request",
                                                    QOS["plan_request"])
        self.clients = [self.node.create_client(ComputePlan, COMPUTE_PLAN_SERVICE,
                                                qos_profile=DEEP_SERVICE) for _ in range(clients)]
        self.parameters = self.node.create_client(GetParameters, "/planner_node/get_parameters")

    def _on_result(self, msg: PlanResult) -> None:
        self.results[msg.request_id].append((time.monotonic(), msg))

    def spin_until(self, condition, timeout: float = WAIT) -> bool:
        deadline = time.monotonic() + timeout
        while not condition() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.005)
        return condition()

    def wait_for_planner(self) -> None:
        ready = self.spin_until(lambda: self.publisher.get_subscription_count() > 0 and all(
            c.service_is_ready() for c in [*self.clients, self.parameters]), 60.0)
        if not ready:
            raise RuntimeError("planner_node did not come up")

    def publish(self, request: PlanRequest) -> float:
        self.publisher.publish(request)
        return time.monotonic()

    def call(self, request: PlanRequest, client: int = 0):
        return self.clients[client].call_async(ComputePlan.Request(request=request))

    def answered(self, ids) -> bool:
        return all(self.results.get(i) for i in ids)

    def result(self, request_id: str) -> tuple[float, PlanResult]:
        if not self.spin_until(lambda: self.answered([request_id])):
            raise RuntimeError(f"no PlanResult for {request_id}")
        return self.results[request_id][0]

    def count(self, ids) -> str:
        """'n requests: n results (statuses)', with missing and duplicated ids if any."""
        answers = [len(self.results.get(i, [])) for i in ids]
        statuses = collections.Counter(status_name(self.results[i][0][1].status)
                                       for i in ids if self.results.get(i))
        line = (f"{len(ids)} requests: {sum(a >= 1 for a in answers)} answered "
                f"({', '.join(f'{n} {s}' for s, n in sorted(statuses.items()))})")
        missing, doubled = answers.count(0), sum(a > 1 for a in answers)
        return line + (f"; {missing} MISSING" if missing else "") + (
            f"; {doubled} with more than one result" if doubled else "")


STATUS_NAMES = {v: k[len("STATUS_"):] for k, v in vars(PlanResult).items()
                if k.startswith("STATUS_") and isinstance(v, int)}


def status_name(status: int) -> str:
    return STATUS_NAMES.get(status, str(status))


def burst(user: User, size: int) -> None:
    ids = [f"burst-{i}" for i in range(size)]
    start = time.monotonic()
    for request_id in ids:
        user.publish(request_6_1(request_id))
    user.spin_until(lambda: user.answered(ids))
    print(f"burst of {size} topic requests: {user.count(ids)}, {time.monotonic() - start:.2f} s")


def service_storm(user: User, calls: int) -> None:
    ids = [f"call-{c}-{k}" for c in range(len(user.clients)) for k in range(calls)]
    start = time.monotonic()
    futures = [user.call(request_6_1(i), client=n // calls) for n, i in enumerate(ids)]
    user.spin_until(lambda: all(f.done() for f in futures))
    responses = sum(f.done() for f in futures)
    wrong = sum(f.done() and f.result().result.request_id != i for f, i in zip(futures, ids))
    user.spin_until(lambda: user.answered(ids), 5.0)
    print(f"{len(ids)} concurrent service calls from {len(user.clients)} clients: {responses} "
          f"responses{f' ({wrong} with a wrong id)' if wrong else ''}, "
          f"{time.monotonic() - start:.2f} s; on plan_result: {user.count(ids)}")


def probes_during_a_long_solve(user: User, seconds: float) -> None:
    call = user.call(long_request("long-by-service", seconds))
    user.spin_until(lambda: False, 1.0)     # the solve is running now
    start = time.monotonic()
    query = user.parameters.call_async(GetParameters.Request(names=["intervals"]))
    user.spin_until(query.done)
    parameter_latency = time.monotonic() - start
    invalid = request_6_1("nan-during-solve")
    invalid.target_position.y = float("nan")
    sent = user.publish(invalid)
    received, answer = user.result("nan-during-solve")
    user.spin_until(call.done)
    status = status_name(call.result().result.status) if call.done() else "NO RESPONSE"
    print(f"during a {seconds:g} s service solve: parameter query "
          f"{1e3 * parameter_latency:.1f} ms, invalid request {1e3 * (received - sent):.1f} ms ({status_name(answer.status)}); "
          f"the long solve: {status}")


def service_against_topic(user: User, repeats: int) -> None:
    times = {"topic": [], "service": []}
    for k in range(repeats):
        sent = user.publish(medium_request(f"medium-topic-{k}"))
        times["topic"].append(user.result(f"medium-topic-{k}")[0] - sent)
        start = time.monotonic()
        future = user.call(medium_request(f"medium-service-{k}"))
        user.spin_until(future.done)
        times["service"].append(time.monotonic() - start)
    topic, service = (statistics.median(times[k]) for k in ("topic", "service"))
    print(f"the same plan (m = 60) {repeats}x each way, median: topic {topic:.3f} s, service "
          f"{service:.3f} s, service/topic {service / topic:.2f}")


def sigint_mid_solve(user: User, planner: subprocess.Popen, seconds: float) -> None:
    user.publish(long_request("sigint-topic", seconds))
    user.spin_until(lambda: False, 1.0)
    call = user.call(long_request("sigint-service", seconds))
    user.spin_until(lambda: False, 1.0)
    planner.send_signal(signal.SIGINT)
    user.spin_until(lambda: call.done() and user.answered(["sigint-topic", "sigint-service"]), 30.0)
    response = status_name(call.result().result.status) if call.done() else "NO RESPONSE"
    print(f"SIGINT mid-solve: {user.count(['sigint-topic', 'sigint-service'])}; service caller: "
          f"{response}; planner exit status {planner.wait(30)}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--burst", type=int, default=200, help="topic requests in the burst")
    parser.add_argument("--clients", type=int, default=5, help="service clients")
    parser.add_argument("--calls", type=int, default=10, help="concurrent calls per client")
    parser.add_argument("--long", type=float, default=10.0, help="time limit of the long solve [s]")
    parser.add_argument("--repeats", type=int, default=3, help="plans each way, service vs topic")
    args = parser.parse_args()
    print(machine_line(), flush=True)
    with planner_on_private_domain("-p", "intervals:=10") as (planner, context, _):
        user = User(context, args.clients)
        user.wait_for_planner()
        user.publish(request_6_1("warm-up"))
        user.result("warm-up")
        burst(user, args.burst)
        service_storm(user, args.calls)
        probes_during_a_long_solve(user, args.long)
        service_against_topic(user, args.repeats)
        sigint_mid_solve(user, planner, args.long)
    return 0


if __name__ == "__main__":
    sys.exit(main())
