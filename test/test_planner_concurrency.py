"""planner_node under concurrency (issue 19): the node answers while a solve runs, service calls
queue and preempt like topic requests, no request of a burst is lost, shutdown answers CANCELLED.

A solve is made long and deterministic by :class:`HeldPlanner`, which the tests put in place of
the node's planners (``node._planner``, after the start-up build): it iterates, calling the
node's iteration callback as IPOPT would, until the callback stops it or the test releases it;
then it is the real solve. Whether a solve is still running is read from the node's state
(``node._running``), never from the clock.
"""

from __future__ import annotations

import collections
import threading

from rcl_interfaces.srv import GetParameters
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from test_nodes import INTERVALS, SOLVE_TIMEOUT, Graph, plan_request_6_1

from ctcr_planner.msg import PlanResult
from ctcr_planner.nodes.topics import COMPUTE_PLAN_SERVICE
from ctcr_planner.ocp import PlanResult as OcpResult
from ctcr_planner.ocp import SolveProgress
from ctcr_planner.srv import ComputePlan

BURST = 200
CLIENTS, CALLS = 5, 10
# The user keeps every result of a burst (the planner's latched writer is compatible).
ALL_RESULTS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
ITERATION_PERIOD = 0.005   # s between the held solve's callbacks


class HeldPlanner:
    """A solve that runs until the node's callback stops it or :attr:`release` is set, then
    the real planner's solve. :attr:`listening` cleared: it waits without calling the callback
    (an iteration that takes long)."""

    def __init__(self, real):
        self.real = real
        self.release = threading.Event()
        self.listening = threading.Event()
        self.listening.set()

    def solve(self, problem, callback, time_limit):
        iteration = 0
        while not self.release.wait(ITERATION_PERIOD):
            if not self.listening.is_set():
                continue
            status = callback(SolveProgress(iteration, 0.0, 0.0, ITERATION_PERIOD * iteration))
            if status is not None:
                return OcpResult(status, "stopped by the callback", request_id=problem.request_id)
            iteration += 1
        return self.real.solve(problem, callback=callback, time_limit=time_limit)


class Held(Graph):
    """The planner (no sim) with a HeldPlanner, a user that keeps every PlanResult by id, and
    ComputePlan clients."""

    def __init__(self, ros, clients: int = 1):
        super().__init__(ros, sim=False)
        node = self.planner
        assert ros.spin_until(node.solver_ready.is_set, SOLVE_TIMEOUT), "solver never ready"
        self.held = HeldPlanner(node._planner(INTERVALS))
        node._planner = lambda intervals: self.held
        self.by_id = collections.defaultdict(list)
        self.user.create_subscription(PlanResult, "plan_result",
                                      lambda msg: self.by_id[msg.request_id].append(msg), ALL_RESULTS)
        self.clients = [self.user.create_client(ComputePlan, COMPUTE_PLAN_SERVICE)
                        for _ in range(clients)]
        assert ros.spin_until(lambda: all(c.service_is_ready() for c in self.clients))

    def running(self, request_id: str) -> bool:
        job = self.planner._running
        return job is not None and job.request_id == request_id

    def call(self, request_id: str, client: int = 0):
        return self.clients[client].call_async(ComputePlan.Request(
            request=plan_request_6_1(request_id)))

    def statuses(self, ids) -> list[int]:
        """The status of each id's one result (fails if an id has none or more than one)."""
        counts = {i: len(self.by_id[i]) for i in ids if len(self.by_id[i]) != 1}
        assert not counts, f"ids without exactly one result: {counts}"
        return [self.by_id[i][0].status for i in ids]


def test_the_node_answers_while_a_service_solve_runs(ros_any_executor):
    """A parameter query and an invalid request are answered while a service call's solve is
    still running (with the service handler awaiting in the default callback group, neither was
    answered until the solve ended)."""
    ros = ros_any_executor
    graph = Held(ros)
    call = graph.call("held")
    assert ros.spin_until(lambda: graph.running("held")), "the service call's solve never started"
    query = graph.user.create_client(GetParameters, "/planner_node/get_parameters")
    assert ros.spin_until(query.service_is_ready)
    answer = query.call_async(GetParameters.Request(names=["intervals"]))
    assert ros.spin_until(answer.done), "no parameter answer during the solve"
    assert answer.result().values[0].integer_value == INTERVALS
    invalid = plan_request_6_1("nan")
    invalid.target_position.y = float("nan")
    graph.publish("plan_request", invalid)
    assert ros.spin_until(lambda: graph.by_id["nan"]), "no answer to the invalid request"
    assert graph.by_id["nan"][0].status == PlanResult.STATUS_INVALID_REQUEST
    assert graph.running("held") and not call.done()      # all of it while the solve ran
    graph.held.release.set()
    assert ros.spin_until(call.done, SOLVE_TIMEOUT), "no service response"
    assert call.result().result.status == PlanResult.STATUS_SUCCEEDED, call.result().result.message


def test_concurrent_service_calls_queue_and_preempt_like_topic_requests(ros):
    """50 calls from 5 clients at once while a solve runs: every call gets its response and one
    PlanResult; each newer request preempts the older ones, the last one is solved."""
    graph = Held(ros, clients=CLIENTS)
    ids = [f"call-{c}-{k}" for k in range(CALLS) for c in range(CLIENTS)]
    calls = [graph.call(request_id, client=n % CLIENTS) for n, request_id in enumerate(ids)]
    assert ros.spin_until(lambda: sum(c.done() for c in calls) == len(ids) - 1), \
        f"{sum(c.done() for c in calls)} of {len(ids)} calls answered"
    graph.held.release.set()
    assert ros.spin_until(lambda: all(c.done() for c in calls), SOLVE_TIMEOUT)
    responses = {c.result().result.request_id: c.result().result.status for c in calls}
    assert set(responses) == set(ids)
    last = [request_id for request_id, status in responses.items()
            if status != PlanResult.STATUS_PREEMPTED]
    assert len(last) == 1 and responses[last[0]] == PlanResult.STATUS_SUCCEEDED, responses
    assert ros.spin_until(lambda: all(graph.by_id[i] for i in ids))
    assert graph.statuses(ids) == [responses[i] for i in ids]


def test_every_request_of_a_burst_gets_one_result(ros):
    """200 plan_requests published at once (before the planner's executor takes one): none is
    lost by the middleware, each gets exactly one PlanResult, the last is solved."""
    graph = Held(ros)
    ids = [f"burst-{k}" for k in range(BURST)]
    for request_id in ids:
        graph.publish("plan_request", plan_request_6_1(request_id))
    assert ros.spin_until(lambda: sum(bool(graph.by_id[i]) for i in ids) == BURST - 1), \
        f"{sum(bool(graph.by_id[i]) for i in ids)} of {BURST} requests answered"
    graph.held.release.set()
    assert ros.spin_until(lambda: graph.by_id[ids[-1]], SOLVE_TIMEOUT)
    ros.spin_for(0.1)
    assert graph.statuses(ids) == [PlanResult.STATUS_PREEMPTED] * (BURST - 1) + [
        PlanResult.STATUS_SUCCEEDED]


def test_shutdown_answers_the_running_and_the_queued_request_cancelled(ros):
    """destroy_node with a service call's solve running and a newer request queued behind it:
    both get a CANCELLED PlanResult, and the service caller its response, before the node goes."""
    graph = Held(ros)
    node = graph.planner
    call = graph.call("running")
    assert ros.spin_until(lambda: graph.running("running"))
    graph.held.listening.clear()             # the solve does not look at its callback now
    graph.publish("plan_request", plan_request_6_1("queued"))
    assert ros.spin_until(lambda: node._pending is not None), "the request was never queued"
    ros.executor.remove_node(node)
    ros.nodes.remove(node)
    threading.Timer(0.2, graph.held.listening.set).start()   # the solve's next iteration
    node.destroy_node()
    assert ros.spin_until(lambda: call.done() and graph.by_id["queued"] and graph.by_id["running"]), \
        f"not answered: {dict(graph.by_id)}, service response: {call.done()}"
    assert graph.statuses(["running", "queued"]) == [PlanResult.STATUS_CANCELLED] * 2
    assert call.result().result.status == PlanResult.STATUS_CANCELLED
    assert "shutting down" in graph.by_id["queued"][0].message

