"""planner_lifecycle_node driven through the standard lifecycle_msgs services (ChangeState,
GetState), as a lifecycle manager drives it: configure builds the solver, requests are refused
until activate, deactivate cancels and refuses, activate again serves, cleanup removes the
interfaces, a second configure works again."""

from __future__ import annotations

from collections import defaultdict

import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.action import ActionClient
from rclpy.parameter import Parameter
from test_diagnostics import Monitor
from test_nodes import INTERVALS, SOLVE_TIMEOUT, plan_request_6_1
from test_planner_concurrency import HeldPlanner

from ctcr_planner.action import Plan
from ctcr_planner.msg import PlanRequest, PlanResult
from ctcr_planner.nodes.planner_lifecycle_node import PlannerLifecycleNode
from ctcr_planner.nodes.topics import COMPUTE_PLAN_SERVICE, PLAN_ACTION, QOS
from ctcr_planner.srv import ComputePlan


class Managed:
    """The lifecycle planner, a user with the lifecycle clients, a plan_request publisher, a
    compute_plan client and every PlanResult by id."""

    def __init__(self, ros):
        self.ros = ros
        self.node = ros.add(PlannerLifecycleNode(context=ros.context, parameter_overrides=[
            Parameter("intervals", value=INTERVALS)]))
        self.user = ros.node("manager")
        self.change = self.user.create_client(ChangeState, "/planner_node/change_state")
        self.get = self.user.create_client(GetState, "/planner_node/get_state")
        self.results = defaultdict(list)
        self.user.create_subscription(PlanResult, "plan_result",
                                      lambda m: self.results[m.request_id].append(m),
                                      QOS["plan_result"])
        self.requests = self.user.create_publisher(PlanRequest, "plan_request", QOS["plan_request"])
        self.service = self.user.create_client(ComputePlan, COMPUTE_PLAN_SERVICE)
        assert ros.spin_until(lambda: self.change.service_is_ready() and self.get.service_is_ready())

    def transition(self, transition_id: int) -> bool:
        future = self.change.call_async(ChangeState.Request(
            transition=Transition(id=transition_id)))
        assert self.ros.spin_until(future.done, SOLVE_TIMEOUT), "no ChangeState response"
        return future.result().success

    def state(self) -> int:
        future = self.get.call_async(GetState.Request())
        assert self.ros.spin_until(future.done)
        return future.result().current_state.id

    def result(self, request_id: str, **fields) -> PlanResult:
        """Send plan_request ``request_id`` (paper 6.1 with ``fields``) by topic; its one
        PlanResult."""
        assert self.ros.wait_for_subscribers(self.requests), "nobody subscribes plan_request"
        self.requests.publish(plan_request_6_1(request_id, **fields))
        assert self.ros.spin_until(lambda: self.results[request_id], SOLVE_TIMEOUT), request_id
        return self.results[request_id][0]

    def call(self, request_id: str) -> PlanResult:
        assert self.ros.spin_until(self.service.service_is_ready)
        future = self.service.call_async(ComputePlan.Request(request=plan_request_6_1(request_id)))
        assert self.ros.spin_until(future.done, SOLVE_TIMEOUT), "no service response"
        return future.result().result


def refused(result: PlanResult) -> bool:
    return result.status == PlanResult.STATUS_INVALID_REQUEST and "not active" in result.message


def test_configure_builds_the_solver_and_requests_wait_for_activate(ros):
    managed = Managed(ros)
    node = managed.node
    assert managed.state() == State.PRIMARY_STATE_UNCONFIGURED
    assert managed.user.count_subscribers("/plan_request") == 0 and node.robot is None

    assert managed.transition(Transition.TRANSITION_CONFIGURE)
    assert managed.state() == State.PRIMARY_STATE_INACTIVE
    assert node.solver_ready.is_set() and node._planners[INTERVALS].build_count == 1
    assert refused(managed.result("early")) and refused(managed.call("early-call"))
    goals = ActionClient(managed.user, Plan, PLAN_ACTION)
    try:
        assert ros.spin_until(goals.server_is_ready)
        sent = goals.send_goal_async(Plan.Goal(request=plan_request_6_1("early-goal")))
        assert ros.spin_until(sent.done) and not sent.result().accepted
    finally:
        goals.destroy()
    monitor = Monitor(ros, managed.user)
    status, _ = monitor.first("planner_node: planner", lambda v: True)
    assert status.level == DiagnosticStatus.STALE and "not active" in status.message

    assert managed.transition(Transition.TRANSITION_ACTIVATE)
    assert managed.state() == State.PRIMARY_STATE_ACTIVE
    result = managed.result("first", terminal_mode=PlanRequest.TERMINAL_DEFAULT)   # prebuilt
    assert result.status == PlanResult.STATUS_SUCCEEDED, result.message
    assert node._planners[INTERVALS].build_count == 1          # no build on the first request
    status, _ = monitor.first("planner_node: planner", lambda v: v["requests"] == "3")
    assert status.level == DiagnosticStatus.OK, status.message


def test_deactivate_cancels_and_refuses_activate_serves_again_and_cleanup_releases(ros):
    managed = Managed(ros)
    node = managed.node
    assert managed.transition(Transition.TRANSITION_CONFIGURE)
    assert managed.transition(Transition.TRANSITION_ACTIVATE)
    held = HeldPlanner(node._planner(INTERVALS))
    node._planner = lambda intervals: held
    managed.requests.publish(plan_request_6_1("running"))
    assert ros.spin_until(lambda: node._running is not None, SOLVE_TIMEOUT)

    assert managed.transition(Transition.TRANSITION_DEACTIVATE)
    assert ros.spin_until(lambda: managed.results["running"], SOLVE_TIMEOUT)
    cancelled = managed.results["running"][0]
    assert cancelled.status == PlanResult.STATUS_CANCELLED and "deactivated" in cancelled.message
    assert refused(managed.result("while-inactive"))

    assert managed.transition(Transition.TRANSITION_ACTIVATE)
    held.release.set()
    result = managed.result("after-reactivation")
    assert result.status == PlanResult.STATUS_SUCCEEDED, result.message

    assert managed.transition(Transition.TRANSITION_DEACTIVATE)
    assert managed.transition(Transition.TRANSITION_CLEANUP)
    assert managed.state() == State.PRIMARY_STATE_UNCONFIGURED
    assert node.robot is None and node._planners == {} and not node.solver_ready.is_set()
    assert ros.spin_until(lambda: managed.user.count_subscribers("/plan_request") == 0)
    assert not node._worker.is_alive()

    del node._planner
    assert managed.transition(Transition.TRANSITION_CONFIGURE)   # configure again
    assert managed.transition(Transition.TRANSITION_ACTIVATE)
    result = managed.result("reconfigured")
    assert result.status == PlanResult.STATUS_SUCCEEDED, result.message


@pytest.mark.parametrize("parameter, value", [("robot_file", "robots/none.yaml"),
                                              ("reference_controls", [0.04, 0.06, 0.05, 0.5, 3.64, 3.84])])
def test_a_configure_that_cannot_load_the_robot_fails_and_stays_unconfigured(ros, parameter, value):
    node = ros.add(PlannerLifecycleNode(context=ros.context, parameter_overrides=[
        Parameter(parameter, value=value)]))
    managed_user = ros.node("manager")
    change = managed_user.create_client(ChangeState, "/planner_node/change_state")
    assert ros.spin_until(change.service_is_ready)
    future = change.call_async(ChangeState.Request(
        transition=Transition(id=Transition.TRANSITION_CONFIGURE)))
    assert ros.spin_until(future.done, SOLVE_TIMEOUT)
    assert not future.result().success
    assert node.robot is None and not node.configured
