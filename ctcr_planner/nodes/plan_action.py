"""Who waits for a planner request besides ``plan_result``: a ``compute_plan`` service call or a
``plan`` action goal (ctcr_planner/action/Plan.action), and the action server.

A planner request carries at most one :class:`Caller`. The planner's worker tells it when the
request's solve starts, each solver iteration's PlanProgress, and the request's one PlanResult
(the same message as on plan_result).

The action server takes goals into the planner's request path (one queue with the topics and the
service: a newer request of any kind preempts the running one) and never waits in a callback:
rclpy 7.1 (Jazzy) runs an execute callback in the executor, where waiting for a solve would block
it, or, awaited, spin it at 100 % CPU (see :mod:`.deferred_service`). So a goal is accepted and
queued; its solve's start moves it to EXECUTING; its result is handed to rclpy by an execute
callback scheduled when the answer exists, which only sets the goal's terminal state: SUCCEEDED
for STATUS_SUCCEEDED, CANCELED when the client's cancel stopped it, ABORTED otherwise. A cancel
answers a waiting goal CANCELLED at once and stops a running solve at its next iteration.
"""

from __future__ import annotations

from collections.abc import Callable

from action_msgs.msg import GoalStatus
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.action.server import GoalEvent, RCLError, ServerGoalHandle
from rclpy.node import Node

from ctcr_planner.action import Plan
from ctcr_planner.msg import PlanProgress, PlanRequest
from ctcr_planner.msg import PlanResult as PlanResultMsg
from ctcr_planner.srv import ComputePlan

from .deferred_service import PendingCall
from .topics import PLAN_ACTION, QOS


class Caller:
    """A request's waiting client (none by default: the topics answer on plan_result only)."""

    def started(self) -> None:
        """The request's solve starts."""

    def progress(self, message: PlanProgress) -> None:
        """One solver iteration of the request's solve."""

    def answer(self, message: PlanResultMsg) -> None:
        """The request's one PlanResult."""


class ServiceCaller(Caller):
    """A compute_plan call: answered with the PlanResult as the service response."""

    def __init__(self, call: PendingCall):
        self._call = call

    def answer(self, message: PlanResultMsg) -> None:
        self._call.respond(ComputePlan.Response(result=message))


class GoalCaller(Caller):
    """A plan goal: feedback per iteration, EXECUTING from the solve's start, then its result."""

    def __init__(self, action: PlanActionServer, goal: ServerGoalHandle):
        self.action = action
        self.goal = goal

    def started(self) -> None:
        self.action.execute(self.goal)

    def progress(self, message: PlanProgress) -> None:
        self.goal.publish_feedback(Plan.Feedback(progress=message))

    def answer(self, message: PlanResultMsg) -> None:
        self.action.deliver(self.goal, message)


class PlanActionServer:
    """The ``plan`` action of ``node``. A goal's request goes to ``submit(request, caller)`` (the
    node's request path), a cancel to ``cancel(caller)``; ``refusal()`` is why goals are rejected
    now (None: accepted)."""

    def __init__(self, node: Node, submit: Callable[[PlanRequest, Caller], None],
                 cancel: Callable[[Caller], None], refusal: Callable[[], str | None]):
        self._node = node
        self._submit, self._cancel, self._refusal = submit, cancel, refusal
        self._callers: dict[bytes, GoalCaller] = {}   # goals not yet answered, by goal id
        self._answers: dict[bytes, PlanResultMsg] = {}   # answered, until rclpy takes the result
        self._server = ActionServer(
            node, Plan, PLAN_ACTION, self._result, goal_callback=self._on_goal,
            handle_accepted_callback=self._on_accepted, cancel_callback=self._on_cancel,
            goal_service_qos_profile=QOS["compute_plan"],
            feedback_pub_qos_profile=QOS["plan_progress"])

    def _on_goal(self, goal: Plan.Goal) -> GoalResponse:
        reason = self._refusal()
        if reason is None:
            return GoalResponse.ACCEPT
        self._node.get_logger().warning(f"plan goal {goal.request.request_id!r} rejected: {reason}")
        return GoalResponse.REJECT

    def _on_accepted(self, goal: ServerGoalHandle) -> None:
        caller = GoalCaller(self, goal)
        self._callers[_key(goal)] = caller
        self._submit(goal.request.request, caller)

    def _on_cancel(self, goal: ServerGoalHandle) -> CancelResponse:
        caller = self._callers.get(_key(goal))
        if caller is None:
            return CancelResponse.REJECT   # answered already
        self._cancel(caller)
        return CancelResponse.ACCEPT

    def execute(self, goal: ServerGoalHandle) -> None:
        """ACCEPTED -> EXECUTING. rclpy's public ``execute()`` would also schedule the result now;
        the state change alone is its private ``_update_state`` (rclpy 7.1)."""
        if goal.status == GoalStatus.STATUS_ACCEPTED:
            try:
                goal._update_state(GoalEvent.EXECUTE)
            except RCLError:   # a cancel came first: CANCELING
                pass

    def deliver(self, goal: ServerGoalHandle, message: PlanResultMsg) -> None:
        """Hand ``message`` to rclpy as the goal's result (any thread): :meth:`_result` runs as the
        goal's execute callback in the executor. Not after the node left its executor."""
        key = _key(goal)
        if self._callers.pop(key, None) is None or self._node.executor is None:
            return
        self._answers[key] = message
        self.execute(goal)
        self._server.notify_execute(goal, None)

    def _result(self, goal: ServerGoalHandle) -> Plan.Result:
        message = self._answers.pop(_key(goal))
        if message.status == PlanResultMsg.STATUS_SUCCEEDED:
            goal.succeed()
        elif message.status == PlanResultMsg.STATUS_CANCELLED and goal.is_cancel_requested:
            goal.canceled()
        else:
            goal.abort()
        return Plan.Result(result=message)

    def destroy(self) -> None:
        self._server.destroy()


def _key(goal: ServerGoalHandle) -> bytes:
    return bytes(goal.goal_id.uuid)
