"""The ``plan`` action of planner_node, in process (ActionClient in the same context): feedback per
iteration and the topic's result, cancel within one iteration, preemption by a newer goal, the
goal states a client sees. The same from a second process: test_nodes_processes.py.

Solves that must be running when the test acts use test_planner_concurrency's HeldPlanner (it
iterates, calling the node's callback as IPOPT would, until stopped or released)."""

from __future__ import annotations

import pytest
from action_msgs.msg import GoalStatus
from rclpy.action import ActionClient
from test_nodes import SOLVE_TIMEOUT, Graph, plan_request_6_1
from test_planner_concurrency import Held

from ctcr_planner.action import Plan
from ctcr_planner.msg import PlanResult
from ctcr_planner.nodes.topics import PLAN_ACTION, QOS


class Goals:
    """An ActionClient of the planner's action on the graph's user node."""

    def __init__(self, graph: Graph):
        self.ros = graph.ros
        self.client = ActionClient(graph.user, Plan, PLAN_ACTION,
                                   feedback_sub_qos_profile=QOS["plan_progress"])
        assert self.ros.spin_until(self.client.server_is_ready), "no plan action server"
        self.feedback: dict[str, list] = {}

    def send(self, request):
        """Send ``request`` as a goal; its accepted goal handle."""
        feedback = self.feedback.setdefault(request.request_id, [])
        sent = self.client.send_goal_async(Plan.Goal(request=request),
                                           feedback_callback=lambda m: feedback.append(m.feedback))
        assert self.ros.spin_until(sent.done), "no goal response"
        handle = sent.result()
        assert handle.accepted, request.request_id
        return handle

    def result(self, handle):
        """(goal status, PlanResult) of a goal."""
        future = handle.get_result_async()
        assert self.ros.spin_until(future.done, SOLVE_TIMEOUT), "no goal result"
        return future.result().status, future.result().result.result

    def cancel(self, handle):
        future = handle.cancel_goal_async()
        assert self.ros.spin_until(future.done), "no cancel response"
        return future.result()

    def close(self):
        self.client.destroy()


@pytest.fixture
def held(ros):
    graph = Held(ros)
    goals = Goals(graph)
    try:
        yield graph, goals
    finally:
        goals.close()


def test_a_goal_gets_feedback_per_iteration_and_the_topics_result(ros):
    graph = Graph(ros, sim=False)
    goals = Goals(graph)
    try:
        status, result = goals.result(goals.send(plan_request_6_1("goal")))
        by_topic = graph.next_result()
        assert status == GoalStatus.STATUS_SUCCEEDED, result.message
        assert result == by_topic and result.status == PlanResult.STATUS_SUCCEEDED
        ros.spin_for(0.1)
        iterations = [f.progress.iteration for f in goals.feedback["goal"]]
        assert iterations == list(range(result.iterations + 1))
        assert [f.progress for f in goals.feedback["goal"]] == [
            p for p in graph.received["plan_progress"] if p.request_id == "goal"]
    finally:
        goals.close()


def test_a_cancel_stops_the_solve_at_its_next_iteration(held):
    graph, goals = held
    calls = callback_returns(graph.held)
    handle = goals.send(plan_request_6_1("cancelled"))
    assert ros_spin_until(graph, lambda: graph.running("cancelled") and len(calls) > 2)
    assert ros_spin_until(graph, lambda: handle.status == GoalStatus.STATUS_EXECUTING), handle.status
    response = goals.cancel(handle)
    iterations_at_cancel = len(calls)
    assert [bytes(g.goal_id.uuid) for g in response.goals_canceling] == [bytes(handle.goal_id.uuid)]
    status, result = goals.result(handle)
    assert (status, result.status) == (GoalStatus.STATUS_CANCELED, PlanResult.STATUS_CANCELLED)
    assert "the client cancelled the goal" in result.message
    assert len(calls) <= iterations_at_cancel + 1 and calls[-1] == PlanResult.STATUS_CANCELLED
    assert graph.statuses(["cancelled"]) == [PlanResult.STATUS_CANCELLED]   # one plan_result


def test_a_queued_goal_is_cancelled_at_once(held):
    """A goal queued behind a solve that does not reach its next iteration: CANCELLED by the
    cancel itself, while the solve it preempted still runs (and stops PREEMPTED at its next
    iteration: a cancel does not undo a preemption)."""
    graph, goals = held
    running = goals.send(plan_request_6_1("running"))
    assert ros_spin_until(graph, lambda: graph.running("running"))
    graph.held.listening.clear()
    queued = goals.send(plan_request_6_1("queued"))
    assert ros_spin_until(graph, lambda: graph.planner._pending is not None)
    assert queued.status == GoalStatus.STATUS_ACCEPTED
    goals.cancel(queued)
    status, result = goals.result(queued)
    assert (status, result.status) == (GoalStatus.STATUS_CANCELED, PlanResult.STATUS_CANCELLED)
    assert "before its solve started" in result.message and graph.running("running")
    graph.held.listening.set()
    status, result = goals.result(running)
    assert (status, result.status) == (GoalStatus.STATUS_ABORTED, PlanResult.STATUS_PREEMPTED)
    assert graph.statuses(["running", "queued"]) == [PlanResult.STATUS_PREEMPTED,
                                                      PlanResult.STATUS_CANCELLED]


def test_a_second_goal_preempts_the_first(held):
    graph, goals = held
    first = goals.send(plan_request_6_1("first"))
    assert ros_spin_until(graph, lambda: graph.running("first"))
    second = goals.send(plan_request_6_1("second"))
    status, result = goals.result(first)
    assert (status, result.status) == (GoalStatus.STATUS_ABORTED, PlanResult.STATUS_PREEMPTED)
    assert "preempted by second" in result.message
    assert ros_spin_until(graph, lambda: graph.running("second"))
    graph.held.release.set()
    status, result = goals.result(second)
    assert (status, result.status) == (GoalStatus.STATUS_SUCCEEDED, PlanResult.STATUS_SUCCEEDED)
    assert graph.statuses(["first", "second"]) == [PlanResult.STATUS_PREEMPTED,
                                                    PlanResult.STATUS_SUCCEEDED]


def test_an_invalid_goal_is_aborted_with_its_reason(ros):
    graph = Graph(ros, sim=False)
    goals = Goals(graph)
    try:
        status, result = goals.result(goals.send(plan_request_6_1("bad", intervals=500)))
        assert (status, result.status) == (GoalStatus.STATUS_ABORTED,
                                           PlanResult.STATUS_INVALID_REQUEST)
        assert "intervals must be in [" in result.message
    finally:
        goals.close()


def callback_returns(held) -> list:
    """What the node's iteration callback returned, call by call, in ``held``'s solves."""
    returned = []
    solve = held.solve

    def counting(problem, callback, time_limit):
        def counted(progress):
            returned.append(callback(progress))
            return returned[-1]
        return solve(problem, counted, time_limit)

    held.solve = counting
    return returned


def ros_spin_until(graph: Graph, condition) -> bool:
    return graph.ros.spin_until(condition, SOLVE_TIMEOUT)
