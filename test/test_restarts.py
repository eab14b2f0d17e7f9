"""Restarts mid-session, with the installed node processes on the run's private domain: a planner
killed and restarted (the sim holds; the new planner plans from the sim's state), a sim killed and
restarted (no stale latched plan; its configured initial state), and a recorder restarted into a
new bag (nothing lost beyond the restart window).

The user is this process (:class:`graph_user.GraphUser`); the nodes' stamps follow the system
clock, so the messages of a restarted node are those stamped after its restart.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from graph_user import KEEP_ALL, TARGET_6_1, GraphUser, stamp_ns
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from test_bag_process import _numbers, start_recorder
from test_nodes_processes import CYCLE_TIMEOUT, start, stop

from ctcr_planner.bag.reader import Bag, BagError
from ctcr_planner.config import config_dir
from ctcr_planner.model.joints import controls_to_joints
from ctcr_planner.msg import ExecutionStatus, RecordingStatus
from ctcr_planner.nodes.sim_node import REACHED_TOLERANCE as REACHED

N_TUBES = 3
SIM_ARGS = ("-p", "rate_hz:=100.0")
# m = 4 and a 0.5 s trajectory: a cycle takes about a second. A request waits up to 60 s (the
# parameter's maximum) for a joint state when the planner has none younger than STATE_MAX_AGE.
STATE_MAX_AGE = 0.5   # s
PLANNER_ARGS = ("-p", "intervals:=4", "-p", "trajectory_duration:=0.5",
                "-p", "state_timeout:=60.0", "-p", f"state_max_age:={STATE_MAX_AGE}")
HOLD = 30                  # joint states the sim publishes while no planner runs
# [m, rad] a plan's first point against the joint state it starts from: y(0) is a fixed variable,
# but with the stability guard's fixed node-0 states IPOPT finds too few degrees of freedom and
# relaxes fixed bounds by its bound_relax_factor (1e-8 relative; seen: 8e-11)
START_TOLERANCE = 1e-7


class Nodes:
    """The node processes of one test (each with its log in ``logs``); every one still running
    is stopped at the end. :meth:`spin_until` fails as soon as one of them dies."""

    def __init__(self, ros, env: dict, logs: Path):
        self.ros, self.env, self.logs = ros, env, logs
        self.running: list[subprocess.Popen] = []
        self.started = 0

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        for process in self.running:
            stop(process)

    def start(self, executable: str, *ros_args: str) -> subprocess.Popen:
        self.started += 1
        log = self.logs / f"{self.started}-{executable}.log"
        process = start(executable, self.env, log, *ros_args)
        self.running.append(process)
        return process

    def kill(self, process: subprocess.Popen) -> int:
        """SIGKILL to ``process``'s group; the system time [ns] once it is dead: every message it
        sent is stamped before (the time of sending would race with its last messages)."""
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()
        self.running.remove(process)
        return time.time_ns()

    def log_text(self) -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text()}" for p in sorted(self.logs.glob("*.log")))

    def spin_until(self, condition, timeout: float) -> bool:
        def alive_and(condition) -> bool:
            if any(p.poll() is not None for p in self.running):
                pytest.fail(f"a node process died:\n{self.log_text()}")
            return condition()
        return self.ros.spin_until(lambda: alive_and(condition), timeout)

    def user(self) -> GraphUser:
        return GraphUser(self.ros.node("restart_user"), self.spin_until, CYCLE_TIMEOUT)


def positions(message) -> np.ndarray:
    return np.array(message.positions if hasattr(message, "positions") else message.position)


def configured_initial_joints() -> np.ndarray:
    """sim_node's initial joint state as configured in the sim.yaml the nodes are started with."""
    sim = yaml.safe_load((config_dir() / "sim.yaml").read_text())["/**"]["ros__parameters"]
    return controls_to_joints(np.array(sim["initial_controls"]), N_TUBES)


def test_a_killed_and_restarted_planner_plans_from_the_state_the_sim_held(ros_localhost,
                                                                          process_env, tmp_path):
    """A plan executed, then SIGKILL to the planner: the sim goes on publishing the state where
    the plan ended, at rest. A new planner plans from exactly that state (its first point), and
    the sim executes the plan to its end."""
    with Nodes(ros_localhost, process_env, tmp_path) as nodes:
        user = nodes.user()
        nodes.start("sim_node", *SIM_ARGS)
        planner = nodes.start("planner_node", *PLANNER_ARGS)
        start_tip = user.tip_position()
        _, first = user.plan("before-kill", TARGET_6_1)
        assert user.execution(first).state == ExecutionStatus.STATE_SUCCEEDED
        killed = nodes.kill(planner)

        def held():
            return [s for s in user.joint_states if stamp_ns(s.header.stamp) > killed]
        user.wait(lambda: len(held()) >= HOLD, f"{HOLD} joint states after the kill")
        end_of_first = positions(first.points[-1])
        for state in held():   # the sim holds where the first plan ended, at rest
            np.testing.assert_allclose(positions(state), end_of_first, atol=REACHED, rtol=0)
            assert not np.any(state.velocity)
        assert len({tuple(s.position) for s in held()}) == 1, "the held state moved"
        sim_state = positions(held()[-1])

        nodes.start("planner_node", *PLANNER_ARGS)
        _, second = user.plan("after-restart", start_tip, matches=2)   # back to the start's tip
        np.testing.assert_allclose(positions(second.points[0]), sim_state,
                                   atol=START_TOLERANCE, rtol=0)
        done = user.execution(second)
        assert done.state == ExecutionStatus.STATE_SUCCEEDED, (done.message, nodes.log_text())
        np.testing.assert_allclose(positions(user.joint_state_after(stamp_ns(done.header.stamp))),
                                   positions(second.points[-1]), atol=REACHED, rtol=0)


def test_a_restarted_sim_ignores_the_latched_plan_and_starts_from_its_initial_state(
        ros_localhost, process_env, tmp_path):
    """The planner's last trajectory is latched (transient_local); the restarted sim subscribes
    volatile, so it never sees it: it holds its configured initial state until a new plan. That
    plan is requested once the old sim's last state is older than state_max_age and the user's
    joint_states subscription has matched the new sim (joint_states is volatile: the user sees
    only what comes after its match, and a clean CI run matched only after the execution): the
    planner takes the new sim's state (waiting for it if it has none yet), not the stale one."""
    initial = configured_initial_joints()
    with Nodes(ros_localhost, process_env, tmp_path) as nodes:
        user = nodes.user()
        sim = nodes.start("sim_node", *SIM_ARGS)
        nodes.start("planner_node", *PLANNER_ARGS)
        _, latched = user.plan("before-restart", TARGET_6_1)
        assert user.execution(latched).state == ExecutionStatus.STATE_SUCCEEDED
        restarted = nodes.kill(sim)
        ros_localhost.spin_for(STATE_MAX_AGE)   # the planner's state (the old sim's) is stale now
        nodes.start("sim_node", *SIM_ARGS)
        user.wait(lambda: user.joint_state_matches >= 2, "the user's match of the new sim")
        # The new sim's first state, received before the new plan is requested (under load the
        # first samples after a match can arrive late, after the new plan has started to move).
        np.testing.assert_array_equal(positions(user.joint_state_after(restarted)), initial)
        _, new = user.plan("after-restart", TARGET_6_1)
        np.testing.assert_allclose(positions(new.points[0]), initial, atol=START_TOLERANCE, rtol=0)
        done = user.execution(new)
        assert done.state == ExecutionStatus.STATE_SUCCEEDED, (done.message, nodes.log_text())

    statuses = [s for s in user.statuses if stamp_ns(s.header.stamp) > restarted]
    stale = stamp_ns(latched.header.stamp)
    assert not [s for s in statuses if stamp_ns(s.trajectory_stamp) == stale], \
        f"the restarted sim executed the latched plan: {[(s.state, s.message) for s in statuses]}"
    executing = next(s for s in statuses if s.state == ExecutionStatus.STATE_EXECUTING)
    assert statuses[0].state == ExecutionStatus.STATE_IDLE, statuses[0].message
    assert stamp_ns(executing.trajectory_stamp) == stamp_ns(new.header.stamp)
    before_new = [s for s in user.joint_states
                  if restarted < stamp_ns(s.header.stamp) < stamp_ns(executing.header.stamp)]
    assert before_new and all(np.array_equal(positions(s), initial) for s in before_new)


# ---- the recorder ------------------------------------------------------------------------------

STREAM = "/restart_stream"
STREAM_PERIOD = 0.01   # s: a 100 Hz stream of numbered messages
CONFIRMED = 50         # messages the first recorder reports written before it is stopped
AFTER = 50             # messages published after the second recorder has matched


class NumberedStream:
    """Numbered messages on STREAM every STREAM_PERIOD (with their send times [ns]), and the
    recorders' RecordingStatus. :attr:`matches`: (subscriptions matched in all, len(sent)) at
    each match."""

    def __init__(self, ros):
        node = ros.node("stream")
        self.node = node
        self.sent: list[int] = []
        self.matches: list[tuple[int, int]] = []
        self.statuses: list[RecordingStatus] = []
        self.publisher = node.create_publisher(
            String, STREAM, QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE),
            event_callbacks=PublisherEventCallbacks(
                matched=lambda info: self.matches.append((info.total_count, len(self.sent)))))
        node.create_subscription(RecordingStatus, "/recorder/status", self.statuses.append,
                                 KEEP_ALL)
        self.timer = None

    def start(self) -> None:
        self.timer = self.node.create_timer(STREAM_PERIOD, self._send)

    def _send(self) -> None:
        self.sent.append(time.time_ns())
        self.publisher.publish(String(data=f"{len(self.sent) - 1:06d}"))

    def stop(self) -> None:
        self.node.destroy_timer(self.timer)

    def matched(self, total: int) -> int | None:
        """len(sent) when the publisher had matched ``total`` subscriptions in all (None: not yet)."""
        return next((sent for count, sent in self.matches if count >= total), None)

    def recorded(self, bag: Path) -> int:
        """Messages the recorder of ``bag`` reported written (0 before its first status)."""
        counts = [s.message_count for s in self.statuses if Path(s.bag) == bag.absolute()]
        return max(counts, default=0)


def bag_numbers(bag: Path, recover: bool = False) -> list[int]:
    return _numbers(Bag(bag, recover=recover).messages([STREAM]))


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGKILL], ids=["SIGINT", "SIGKILL"])
def test_a_restarted_recorder_loses_only_the_messages_of_the_restart_window(
        signum, ros_localhost, process_env, tmp_path):
    """A 100 Hz stream across a recorder stopped (SIGINT) or killed (SIGKILL) and a second one
    started into a new bag. Every message is written at once (chunk_size 1: nothing waits in an
    open chunk), so the first bag holds every message up to the stop, at least all its recorder
    reported, and the second one every message from its match on: the lost messages are one
    contiguous run, published between the two."""
    ros, stream = ros_localhost, NumberedStream(ros_localhost)
    bags = [tmp_path / "first", tmp_path / "second"]
    recorders = []
    try:
        recorders.append(start_recorder(bags[0], process_env, tmp_path / "first.log",
                                        topics=(STREAM,), chunk_size=1))
        assert ros.spin_until(lambda: stream.matched(1) is not None), \
            (tmp_path / "first.log").read_text()
        stream.start()
        assert ros.spin_until(lambda: stream.recorded(bags[0]) >= CONFIRMED)
        confirmed, stopped = stream.recorded(bags[0]), time.time_ns()
        recorders[0].send_signal(signum)
        assert ros.spin_until(lambda: recorders[0].poll() is not None)
        recorders.append(start_recorder(bags[1], process_env, tmp_path / "second.log",
                                        topics=(STREAM,), chunk_size=1))
        assert ros.spin_until(lambda: stream.matched(2) is not None), \
            (tmp_path / "second.log").read_text()
        resumed, resumed_at = stream.matched(2), time.time_ns()
        assert ros.spin_until(lambda: len(stream.sent) >= resumed + AFTER)
        stream.stop()
        total = len(stream.sent)
        assert ros.spin_until(lambda: stream.recorded(bags[1]) and
                              bag_numbers(bags[1], recover=True)[-1:] == [total - 1])
    finally:
        for recorder in recorders:   # not in a process group of its own (start_recorder)
            if recorder.poll() is None:
                recorder.send_signal(signal.SIGINT)
                recorder.wait(CYCLE_TIMEOUT)
    assert recorders[1].returncode == 0 and (signum == signal.SIGKILL or
                                             recorders[0].returncode == 0)

    if signum == signal.SIGKILL:
        with pytest.raises(BagError, match="truncated"):
            Bag(bags[0])
    first = bag_numbers(bags[0], recover=signum == signal.SIGKILL)
    second = bag_numbers(bags[1])
    assert first == list(range(len(first))) and len(first) >= confirmed
    assert second == list(range(second[0], total)) and second[0] <= resumed
    assert len(first) <= second[0], "a message in both bags"
    lost = range(len(first), second[0])
    print(f"{signal.Signals(signum).name}: restart window {(resumed_at - stopped) / 1e9:.2f} s "
          f"(stop to match), lost {len(lost)} of {total} messages, "
          f"{len(first) - confirmed} written after the last status")
    assert all(stream.sent[confirmed - 1] < stream.sent[i] < resumed_at for i in lost)
