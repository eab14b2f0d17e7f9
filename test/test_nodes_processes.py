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

from ctcr_planner.msg import ExecutionStatus, PlanRequest, PlanResult
from ctcr_planner.nodes.sim_node import PAPER_INITIAL_CONTROLS
from ctcr_planner.nodes.topics import QOS
from ctcr_planner.ros2_run import PACKAGE, ros2_run_executable

NODES = ("planner_node", "sim_node")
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


def start(executable: str, env: dict, log: Path, *ros_args: str) -> subprocess.Popen:
    """The installed launcher with the package's config file, in its own process group."""
    params = Path(get_package_share_directory(PACKAGE)) / "config" / f"{executable.split('_')[0]}.yaml"
    return subprocess.Popen([str(ros2_run_executable(PACKAGE, executable)), "--ros-args",
                             "--params-file", str(params), *ros_args],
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
