"""planner_node and sim_node as installed executables: the ``ros2 run`` lookup, ``--help``, and one
plan-and-execute cycle between two separate processes over DDS (localhost discovery on the test
run's private domain id, see conftest.process_env).

These run the installed copy (``source scripts/env.sh`` reinstalls it when the sources change).
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
import rclpy
from ament_index_python.packages import get_package_share_directory
from rclpy.executors import SingleThreadedExecutor

from ctcr_planner.msg import ExecutionStatus, PlanProgress, PlanRequest, PlanResult
from ctcr_planner.nodes.sim_node import PAPER_INITIAL_CONTROLS
from ctcr_planner.nodes.topics import QOS
from ctcr_planner.ros2_run import PACKAGE, ros2_run_executable

NODES = ("planner_node", "planner_lifecycle_node", "sim_node")
CYCLE_TIMEOUT = 120.0    # s: two interpreter start-ups, the NLP build, the solve, the execution


@pytest.mark.parametrize("executable", NODES)
def test_ros2_run_finds_the_node_and_it_answers_help(executable, process_env):
    path = ros2_run_executable(PACKAGE, executable)
    done = subprocess.run([str(path), "--help"], env=process_env, capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stderr
    assert f"ros2 run {PACKAGE} {executable}" in done.stdout
    for word in ("robot_file", "frame_id", "joint_states", "parameters:", "interfaces:"):
        assert word in done.stdout, (word, done.stdout)


@pytest.mark.parametrize("executable, parameter", [("recorder_node", "exclude"),
                                                    ("replay_node", "wait_for_subscribers")])
def test_bag_nodes_answer_help_without_starting(executable, parameter, process_env, tmp_path):
    """--help prints the parameters and exits 0 before any ROS start-up (no bag is written)."""
    path = ros2_run_executable(PACKAGE, executable)
    done = subprocess.run([str(path), "--help"], env=process_env, capture_output=True, text=True,
                          timeout=60, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert f"ros2 run {PACKAGE} {executable}" in done.stdout and parameter in done.stdout
    assert list(tmp_path.iterdir()) == [], "--help started recording"


def start(executable: str, env: dict, log: Path, *ros_args: str,
          prefix: tuple[str, ...] = ()) -> subprocess.Popen:
    """The installed launcher with the package's config file (if it has one), in its own process
    group; after ``prefix`` if given (e.g. ``ip netns exec NAME``, which execs the launcher)."""
    config = Path(get_package_share_directory(PACKAGE)) / "config" / f"{executable.split('_')[0]}.yaml"
    params = ("--params-file", str(config)) if config.is_file() else ()
    return subprocess.Popen([*prefix, str(ros2_run_executable(PACKAGE, executable)), "--ros-args",
                             *params, *ros_args],
                            env=env, stdout=log.open("w"), stderr=subprocess.STDOUT,
                            start_new_session=True)


def stop(process: subprocess.Popen) -> None:
    """SIGINT to the process group, SIGKILL if it does not end."""
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGINT)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()


def test_planner_and_sim_processes_plan_and_execute_over_dds(process_env, ros_domain, tmp_path,
                                                             monkeypatch):
    children = []
    try:
        children.append(start("sim_node", process_env, tmp_path / "sim.log", "-p", "rate_hz:=200.0"))
        children.append(start("planner_node", process_env, tmp_path / "planner.log",
                              "-p", "intervals:=4", "-p", "trajectory_duration:=0.5"))
        monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        context = rclpy.Context()
        rclpy.init(context=context, args=[], domain_id=ros_domain)
        try:
            result, statuses = exchange(context, children)
        finally:
            context.try_shutdown()
            context.destroy()
        logs = {p.name: p.read_text() for p in tmp_path.glob("*.log")}
        assert result is not None, f"no PlanResult; logs: {logs}"
        assert result.request_id == "dds-cycle" and result.status == PlanResult.STATUS_SUCCEEDED, \
            result.message
        assert statuses and statuses[-1].state == ExecutionStatus.STATE_SUCCEEDED, \
            ([(s.state, s.message) for s in statuses], logs)
        assert "published result and trajectory" in logs["planner.log"]
    finally:
        for child in children:
            stop(child)


def exchange(context, children) -> tuple[PlanResult | None, list[ExecutionStatus]]:
    """Send paper 6.1 as a PlanRequest (initial controls given: independent of joint_states) once
    the planner subscribes, then collect its result and the simulator's statuses until SUCCEEDED."""
    node = rclpy.create_node("dds_test_user", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    results, statuses = [], []
    node.create_subscription(PlanResult, "plan_result", results.append, QOS["plan_result"])
    node.create_subscription(ExecutionStatus, "execution_status", statuses.append,
                             QOS["execution_status"])
    publisher = node.create_publisher(PlanRequest, "plan_request", QOS["plan_request"])
    request = PlanRequest(request_id="dds-cycle", lambda0=400.0, lambda2=50.0, lambda3=5.0,
                          length_unit=0.1, position_tolerance=0.01,
                          initial_controls=PAPER_INITIAL_CONTROLS)
    request.header.frame_id = "ctcr_base"
    request.target_position.x, request.target_position.z = -0.04, 0.10

    def spin_until(condition) -> bool:
        deadline = time.monotonic() + CYCLE_TIMEOUT
        while not condition() and time.monotonic() < deadline:
            assert all(c.poll() is None for c in children), "a node process died"
            executor.spin_once(timeout_sec=0.05)
        return condition()

    try:
        # The sim's latched IDLE status proves it is up; the subscription count that the planner is.
        if spin_until(lambda: statuses and publisher.get_subscription_count() > 0):
            publisher.publish(request)
            spin_until(lambda: results and any(s.state == ExecutionStatus.STATE_SUCCEEDED
                                               for s in statuses))
        return (results[-1] if results else None), statuses
    finally:
        executor.shutdown(timeout_sec=2.0)
        node.destroy_node()


# ---- clean shutdown ----------------------------------------------------------------------------

SHUTDOWN_TIMEOUT = 30.0   # s: SIGINT/SIGTERM to exit (a running solve stops at its next iteration)
SIM_SHUTDOWN_ROUNDS = 3


def start_quiet(executable: str, env: dict, tmp_path: Path, *ros_args: str) -> subprocess.Popen:
    """The installed launcher with stdout and stderr in separate files of ``tmp_path``."""
    return subprocess.Popen([str(ros2_run_executable(PACKAGE, executable)), "--ros-args", *ros_args],
                            env=env, stdout=(tmp_path / "stdout").open("w"),
                            stderr=(tmp_path / "stderr").open("w"), start_new_session=True)


def signal_and_wait(process: subprocess.Popen, signum: int, tmp_path: Path) -> tuple[int, str]:
    """Send ``signum`` to the process; its exit status and its stderr."""
    process.send_signal(signum)
    try:
        code = process.wait(timeout=SHUTDOWN_TIMEOUT)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()
        pytest.fail(f"no exit within {SHUTDOWN_TIMEOUT} s of {signal.Signals(signum).name}: "
                    f"{(tmp_path / 'stderr').read_text()}")
    return code, (tmp_path / "stderr").read_text()


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_sim_node_stops_cleanly_on_a_signal(signum, process_env, tmp_path):
    """Timers at high rates (the integration and forward kinematics keep the executor busy), then
    the signal: exit status 0, no traceback and no error from a publish after shutdown."""
    for attempt in range(SIM_SHUTDOWN_ROUNDS):   # the race was lost about every other time
        process = start_quiet("sim_node", process_env, tmp_path, "-p", "rate_hz:=2000.0",
                              "-p", "visualization_rate_hz:=200.0")
        try:
            deadline = time.monotonic() + 60.0
            while ("simulating" not in (tmp_path / "stderr").read_text()
                   and time.monotonic() < deadline):
                assert process.poll() is None, (tmp_path / "stderr").read_text()
                time.sleep(0.05)
            time.sleep(0.2 + 0.2 * attempt)   # timers running (2000 Hz: 400+ callbacks)
            code, stderr = signal_and_wait(process, signum, tmp_path)
        finally:
            stop(process)
        assert code == 0, (attempt, stderr)
        assert "Traceback" not in stderr and "ERROR" not in stderr, (attempt, stderr)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_planner_node_stops_cleanly_mid_solve(signum, process_env, ros_domain, tmp_path,
                                             monkeypatch):
    """A slow request (big m, strong volume weight); the signal once its iterations are being
    published: exit status 0, no traceback, no error logged for the interrupted solve."""
    process = start_quiet("planner_node", process_env, tmp_path, "-p", "time_limit:=120.0")
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    context = rclpy.Context()
    rclpy.init(context=context, args=[], domain_id=ros_domain)
    try:
        assert iterations_running(context, process), (tmp_path / "stderr").read_text()
        code, stderr = signal_and_wait(process, signum, tmp_path)
    finally:
        context.try_shutdown()
        context.destroy()
        stop(process)
    assert code == 0, stderr
    assert "Traceback" not in stderr and "ERROR" not in stderr, stderr


def iterations_running(context, process: subprocess.Popen) -> bool:
    """Send a slow plan request (m = 60, lambda2 = 200) and return once a few of its
    PlanProgress iterations have arrived (False if none within CYCLE_TIMEOUT)."""
    node = rclpy.create_node("shutdown_test_user", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    progress = []
    node.create_subscription(PlanProgress, "plan_progress", progress.append, QOS["plan_progress"])
    publisher = node.create_publisher(PlanRequest, "plan_request", QOS["plan_request"])
    request = PlanRequest(request_id="slow", intervals=60, lambda0=400.0, lambda2=200.0,
                          lambda3=5.0, length_unit=0.1, initial_controls=PAPER_INITIAL_CONTROLS)
    request.header.frame_id = "ctcr_base"
    request.target_position.x, request.target_position.z = -0.04, 0.10
    deadline = time.monotonic() + CYCLE_TIMEOUT

    def spin_until(condition) -> bool:
        while not condition() and time.monotonic() < deadline and process.poll() is None:
            executor.spin_once(timeout_sec=0.05)
        return condition()

    try:
        if spin_until(lambda: publisher.get_subscription_count() > 0 and
                      node.count_publishers("/plan_progress") > 0):
            publisher.publish(request)
        return spin_until(lambda: len(progress) >= 3)
    finally:
        executor.shutdown(timeout_sec=2.0)
        node.destroy_node()


# ---- the plan action from another process ------------------------------------------------------

class Peer:
    """A node of the test on the run's domain (localhost discovery), next to a node ``process``
    whose log is ``log`` (a wait fails with the log if the process dies)."""

    def __init__(self, name: str, ros_domain: int, process: subprocess.Popen, log: Path):
        self.process, self.log = process, log
        self.context = rclpy.Context()
        rclpy.init(context=self.context, args=[], domain_id=ros_domain)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, condition) -> bool:
        deadline = time.monotonic() + CYCLE_TIMEOUT
        while not condition() and time.monotonic() < deadline:
            assert self.process.poll() is None, self.log.read_text()
            self.executor.spin_once(timeout_sec=0.05)
        return condition()

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        self.context.try_shutdown()
        self.context.destroy()
        stop(self.process)


def slow_request(request_id: str) -> PlanRequest:
    """A request whose solve takes many iterations (m = 60, lambda2 = 200): still running when the
    test acts on it after its first feedback."""
    request = PlanRequest(request_id=request_id, intervals=60, lambda0=400.0, lambda2=200.0,
                          lambda3=5.0, length_unit=0.1, position_tolerance=0.01, time_limit=120.0,
                          terminal_mode=PlanRequest.TERMINAL_PENALTY,
                          initial_controls=PAPER_INITIAL_CONTROLS)
    request.header.frame_id = "ctcr_base"
    request.target_position.x, request.target_position.z = -0.04, 0.10
    return request


def test_the_plan_action_from_another_process(process_env, ros_domain, tmp_path, monkeypatch):
    """An ActionClient on the run's domain: a second goal preempts a running one, the goal gets
    feedback per iteration and the plan_result topic's result, a cancel mid-solve CANCELLED."""
    from action_msgs.msg import GoalStatus
    from rclpy.action import ActionClient

    from ctcr_planner.action import Plan
    from ctcr_planner.nodes.topics import PLAN_ACTION

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    log = tmp_path / "planner.log"
    peer = Peer("action_test_user", ros_domain,
                start("planner_node", process_env, log, "-p", "intervals:=4"), log)
    spin_until = peer.spin_until
    client = ActionClient(peer.node, Plan, PLAN_ACTION,
                          feedback_sub_qos_profile=QOS["plan_progress"])
    results, feedback, progress = [], {}, []
    peer.node.create_subscription(PlanResult, "plan_result", results.append, QOS["plan_result"])
    peer.node.create_subscription(PlanProgress, "plan_progress", progress.append,
                                  QOS["plan_progress"])

    def send(request):
        kept = feedback.setdefault(request.request_id, [])
        sent = client.send_goal_async(Plan.Goal(request=request),
                                      feedback_callback=lambda m: kept.append(m.feedback.progress))
        assert spin_until(sent.done) and sent.result().accepted
        return sent.result()

    def outcome(handle):
        future = handle.get_result_async()
        assert spin_until(future.done), log.read_text()
        return future.result().status, future.result().result.result

    try:
        assert spin_until(client.server_is_ready), log.read_text()
        assert spin_until(lambda: peer.node.count_publishers("/plan_progress") > 0)
        first = send(slow_request("first"))
        assert spin_until(lambda: feedback["first"]), "no feedback of the running goal"
        fast = slow_request("fast")
        fast.intervals, fast.lambda2 = 4, 50.0
        second = send(fast)
        status, result = outcome(first)
        assert (status, result.status) == (GoalStatus.STATUS_ABORTED, PlanResult.STATUS_PREEMPTED)
        status, result = outcome(second)
        assert (status, result.status) == (GoalStatus.STATUS_SUCCEEDED,
                                           PlanResult.STATUS_SUCCEEDED), result.message
        assert spin_until(lambda: any(r.request_id == "fast" for r in results))
        assert result == next(r for r in results if r.request_id == "fast")
        # every iteration's feedback in order; rclpy's ActionClient drops feedback that arrives
        # after the goal's result (a separate DDS entity: a clean run lost the last 4 of 15), so
        # the feedback is a non-empty prefix of the iterations
        # every iteration on plan_progress; the feedback in order, a non-empty prefix of them
        def published():
            return [p.iteration for p in progress if p.request_id == "fast"]
        assert spin_until(lambda: len(published()) >= result.iterations + 1)
        assert published() == list(range(result.iterations + 1))
        iterations = [p.iteration for p in feedback["fast"]]
        assert iterations and iterations == published()[:len(iterations)]

        third = send(slow_request("cancelled"))
        assert spin_until(lambda: feedback["cancelled"]), "no feedback of the third goal"
        cancel = third.cancel_goal_async()
        assert spin_until(cancel.done) and len(cancel.result().goals_canceling) == 1
        status, result = outcome(third)
        assert (status, result.status) == (GoalStatus.STATUS_CANCELED, PlanResult.STATUS_CANCELLED)
    finally:
        client.destroy()
        peer.close()


def test_the_managed_planner_process_plans_once_configured_and_activated(process_env, ros_domain,
                                                                        tmp_path, monkeypatch):
    """planner_lifecycle_node as a process: configure and activate through lifecycle_msgs'
    ChangeState (as a lifecycle manager does), then a request is planned."""
    from lifecycle_msgs.msg import State, Transition
    from lifecycle_msgs.srv import ChangeState, GetState

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    log = tmp_path / "planner.log"
    peer = Peer("lifecycle_manager", ros_domain,
                start("planner_lifecycle_node", process_env, log, "-p", "intervals:=4"), log)
    wait, node = peer.spin_until, peer.node
    change = node.create_client(ChangeState, "/planner_node/change_state")
    get = node.create_client(GetState, "/planner_node/get_state")
    results = []
    node.create_subscription(PlanResult, "plan_result", results.append, QOS["plan_result"])
    publisher = node.create_publisher(PlanRequest, "plan_request", QOS["plan_request"])

    def call(client, request):
        future = client.call_async(request)
        assert wait(future.done), log.read_text()
        return future.result()

    try:
        assert wait(lambda: change.service_is_ready() and get.service_is_ready())
        assert call(get, GetState.Request()).current_state.id == State.PRIMARY_STATE_UNCONFIGURED
        for transition in (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE):
            assert call(change, ChangeState.Request(transition=Transition(id=transition))).success
        assert call(get, GetState.Request()).current_state.id == State.PRIMARY_STATE_ACTIVE
        request = slow_request("managed")
        request.intervals, request.lambda2 = 4, 50.0
        assert wait(lambda: publisher.get_subscription_count() > 0)
        publisher.publish(request)
        assert wait(lambda: results), log.read_text()
        assert results[0].status == PlanResult.STATUS_SUCCEEDED, results[0].message
    finally:
        peer.close()
    assert "solver ready" in log.read_text()
