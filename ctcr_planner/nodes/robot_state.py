"""The robot's state for planner_node (a mixin of its node, beside :mod:`.planner_queue`): the
latest ``joint_states``, their age (state_max_age), the state a streamed plan starts from
(:meth:`RobotStateInput._predicted_controls`), and the one request that waits for the first state
(up to state_timeout).

Streaming (issue 17): a streamed trajectory starts at a future time t_s (its header.stamp). The
robot's state then is predicted from the latest joint state (its positions at its stamp) and the
velocities that the trajectories this planner published command from that stamp to t_s, replaced
as sim_node (and joint_trajectory_controller) replace them (:class:`.execution.CommandedMotion`),
clamped to the robot's joint limits. Where the driver executes those trajectories, as sim_node
does, the prediction is its state at t_s to rounding, so the new trajectory starts where the
robot is when it takes over.
"""

from __future__ import annotations

import time

import numpy as np
from sensor_msgs.msg import JointState

from ctcr_planner.model.joints import clamp_joints, joints_to_controls, order_by_name
from ctcr_planner.msg import PlanRequest
from ctcr_planner.ocp import PlanResult, PlanStatus

from .execution import CommandedMotion, stamp_ns
from .planner_queue import PlanJob

STATE_POLL_PERIOD = 0.05         # s: how often a request waiting for the first state is checked


class AwaitingState(Exception):
    """The request needs the robot's state, none has arrived yet, and state_timeout has not
    passed since its reception (planner_node keeps it)."""


class RobotStateInput:
    """joint_states and the requests waiting for them (mixed into the planner node: it uses the
    node's parameters, logger, timers, ``n_tubes``, ``robot`` and ``_accept``/``_answer``)."""

    def _init_state(self) -> None:
        self._joint_controls: np.ndarray | None = None
        self._joint_received = 0.0   # time.monotonic() when _joint_controls came
        self._joint_sample: tuple[np.ndarray, int] | None = None   # joints and their stamp [ns]
        self.commanded = CommandedMotion()   # the trajectories published, with their starts
        self._awaiting = None   # (PlanRequest, PlanJob) waiting for the first state
        self._state_timer = None

    def _on_joint_state(self, msg: JointState) -> None:
        try:
            joints = order_by_name(msg.name, msg.position, self.n_tubes)
            if not np.all(np.isfinite(joints)):
                raise ValueError(f"non-finite positions {joints.tolist()}")
        except ValueError as exc:
            self.get_logger().warning(f"joint_states ignored: {exc}", throttle_duration_sec=5.0)
            return
        self._joint_controls = joints_to_controls(joints, self.n_tubes)
        self._joint_received = time.monotonic()
        self._joint_sample = (joints, stamp_ns(msg.header.stamp) or self.get_clock().now().nanoseconds)
        self.commanded.forget_before(self._joint_sample[1])   # bounded without streamed requests
        if self._awaiting is not None:
            self._retry_awaiting()

    def _await_state(self, request: PlanRequest, unsolved: PlanJob) -> None:
        """Keep ``request`` until the first joint_states (one at a time: a newer request replaces
        it, answered PREEMPTED); retried on every joint state and every STATE_POLL_PERIOD."""
        self._preempt_awaiting(unsolved.request_id)
        self._awaiting = (request, unsolved)
        self.get_logger().info(f"request {unsolved.request_id}: waiting up to "
                               f"{self._parameter('state_timeout'):g} s for the first joint_states")
        if self._state_timer is None:
            self._state_timer = self.create_timer(STATE_POLL_PERIOD, self._retry_awaiting)

    def _preempt_awaiting(self, request_id: str) -> None:
        if self._awaiting is not None:
            replaced, self._awaiting = self._awaiting[1], None
            self._answer(replaced, PlanResult(
                PlanStatus.PREEMPTED, f"preempted by {request_id} while waiting for the first "
                "joint_states", request_id=replaced.request_id))

    def _retry_awaiting(self) -> None:
        """Check the waiting request again: planned once a state is there, rejected once
        state_timeout has passed; the poll timer goes when nothing waits."""
        if self._awaiting is not None:
            request, unsolved = self._awaiting
            waited = time.monotonic() - unsolved.received
            if self._current_state() is not None or waited >= self._parameter("state_timeout"):
                self._awaiting = None
                self._accept(request, unsolved)
        if self._awaiting is None and self._state_timer is not None:
            self.destroy_timer(self._state_timer)
            self._state_timer = None

    def _current_state(self) -> np.ndarray | None:
        """The latest joint state (as controls), None before the first or once it is older than
        state_max_age (a sim that was killed: a restarted one starts elsewhere)."""
        max_age = self._parameter("state_max_age")
        if max_age and time.monotonic() - self._joint_received > max_age:
            return None
        return self._joint_controls

    def _predicted_controls(self, t: int) -> np.ndarray:
        """The controls y of the robot at clock time ``t`` [ns] (module docstring, Streaming)."""
        joints, stamp = self._joint_sample
        moved = joints + self.commanded.displacement(stamp, max(t, stamp), joints.size)
        return joints_to_controls(clamp_joints(self.robot, moved)[0], self.n_tubes)
