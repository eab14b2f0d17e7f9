"""The user's side of a graph of node processes (planner_node, sim_node): a node that sends plan
requests planned from the sim's joint state and keeps everything the graph publishes, for the
restart tests (in the test process) and the two-host test (a child process in a network
namespace: ``python graph_user.py ...``, see :func:`main`).

Waits are for events, bounded only by ``timeout``. A plan request goes out once the request
publisher has matched a given number of subscriptions in all (the ``matched`` event's total
count): after a SIGKILL, a dead planner's subscription stays matched until its lease runs out,
so the current count cannot tell the restarted planner's match from the dead one's.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from ctcr_planner.msg import ExecutionStatus, PlanRequest, PlanResult
from ctcr_planner.nodes.topics import QOS

FRAME = "ctcr_base"
TARGET_6_1 = (-0.04, 0.0, 0.10)   # m, paper section 6.1's r_tar
FINAL_STATES = (ExecutionStatus.STATE_SUCCEEDED, ExecutionStatus.STATE_ABORTED,
                ExecutionStatus.STATE_REJECTED)
# Every message of a topic, for latched topics with the writer's history (a transient_local
# reader matches transient_local writers only, so the streams joint_states and tip_pose are read
# volatile).
KEEP_ALL = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
STREAM = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)


def stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class GraphUser:
    """Subscribes joint_states, tip_pose, execution_status, plan_result and planned_trajectory
    (every message kept, in arrival order) and publishes plan_request. ``spin_until(condition,
    timeout)`` spins the node's executor until ``condition()`` holds (False on timeout)."""

    def __init__(self, node, spin_until: Callable[[Callable[[], bool], float], bool],
                 timeout: float):
        self.node = node
        self.spin_until = spin_until
        self.timeout = timeout
        self.joint_states: list[JointState] = []
        self.tips: list[PoseStamped] = []
        self.statuses: list[ExecutionStatus] = []
        self.results: list[PlanResult] = []
        self.trajectories: list[JointTrajectory] = []
        self.joint_state_matches = 0   # joint_states publishers (sims) matched, in all
        for msg_type, topic, kept, qos in (
                (PoseStamped, "tip_pose", self.tips, STREAM),
                (ExecutionStatus, "execution_status", self.statuses, KEEP_ALL),
                (PlanResult, "plan_result", self.results, KEEP_ALL),
                (JointTrajectory, "planned_trajectory", self.trajectories, KEEP_ALL)):
            node.create_subscription(msg_type, topic, kept.append, qos)
        node.create_subscription(JointState, "joint_states", self.joint_states.append, STREAM,
                                 event_callbacks=SubscriptionEventCallbacks(
                                     matched=self._on_joint_state_match))
        self.request_matches = 0   # subscriptions the request publisher has matched, in all
        self.requests = node.create_publisher(
            PlanRequest, "plan_request", QOS["plan_request"],
            event_callbacks=PublisherEventCallbacks(matched=self._on_request_match))

    def _on_request_match(self, info) -> None:
        self.request_matches = info.total_count

    def _on_joint_state_match(self, info) -> None:
        self.joint_state_matches = info.total_count

    def wait(self, condition: Callable[[], bool], what: str) -> None:
        assert self.spin_until(condition, self.timeout), f"timed out waiting for {what}"

    def joint_state_after(self, stamp: int) -> JointState:
        """The first joint state stamped after ``stamp`` [ns] (waits for it)."""
        def found():
            return next((s for s in self.joint_states if stamp_ns(s.header.stamp) > stamp), None)
        self.wait(lambda: found() is not None, "a joint state")
        return found()

    def plan(self, request_id: str, target, matches: int = 1) -> tuple[PlanResult, JointTrajectory]:
        """Send a request for ``target`` [m] planned from the joint state (no initial_controls),
        once the request publisher has matched ``matches`` subscriptions in all; its PlanResult
        (SUCCEEDED) and the trajectory published with it (same header stamp)."""
        self.wait(lambda: self.request_matches >= matches,
                  f"{matches} matched subscriptions of plan_request")
        request = PlanRequest(request_id=request_id, lambda0=400.0, lambda2=50.0, lambda3=5.0,
                              length_unit=0.1, position_tolerance=0.01)
        request.header.frame_id = FRAME
        p = request.target_position
        p.x, p.y, p.z = (float(c) for c in target)
        self.requests.publish(request)

        def result():
            return next((r for r in self.results if r.request_id == request_id), None)
        self.wait(lambda: result() is not None, f"the PlanResult of {request_id}")
        assert result().status == PlanResult.STATUS_SUCCEEDED, (request_id, result().message)
        stamp = stamp_ns(result().header.stamp)

        def trajectory():
            return next((t for t in self.trajectories if stamp_ns(t.header.stamp) == stamp), None)
        self.wait(lambda: trajectory() is not None, f"the trajectory of {request_id}")
        return result(), trajectory()

    def execution(self, trajectory: JointTrajectory) -> ExecutionStatus:
        """The final ExecutionStatus of ``trajectory`` (waits for it)."""
        stamp = stamp_ns(trajectory.header.stamp)

        def final():
            return next((s for s in self.statuses if s.state in FINAL_STATES
                         and stamp_ns(s.trajectory_stamp) == stamp), None)
        self.wait(lambda: final() is not None, "the end of the execution")
        return final()

    def tip_position(self) -> np.ndarray:
        self.wait(lambda: self.tips, "tip_pose")
        p = self.tips[-1].pose.position
        return np.array([p.x, p.y, p.z])


def main(argv=None) -> int:
    """One cycle as the user of a graph on other hosts: once the request publisher has matched
    ``--matches`` subscriptions (the planner and a recorder) and a joint state has come, plan to
    paper 6.1's target from the sim's state and wait for the execution's end. Prints the result
    and the final execution status as JSON; exit status 0 if the execution succeeded."""
    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("--request-id", default="graph-user")
    parser.add_argument("--matches", type=int, default=1)
    parser.add_argument("--timeout", type=float, default=120.0)
    args = parser.parse_args(argv)
    rclpy.init(args=[])
    node = rclpy.create_node("graph_user")
    executor = SingleThreadedExecutor()
    executor.add_node(node)

    def spin_until(condition, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                return False
            executor.spin_once(timeout_sec=0.05)
        return True

    try:
        user = GraphUser(node, spin_until, args.timeout)
        user.wait(lambda: user.joint_states, "joint_states")
        result, trajectory = user.plan(args.request_id, TARGET_6_1, matches=args.matches)
        done = user.execution(trajectory)
        print(json.dumps({"request_id": result.request_id, "status": result.status,
                          "trajectory_stamp": stamp_ns(trajectory.header.stamp),
                          "execution_state": done.state, "execution_message": done.message}))
        return 0 if done.state == ExecutionStatus.STATE_SUCCEEDED else 1
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
