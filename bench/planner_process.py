"""planner_node as a process on a private ROS domain, with an rclpy context of its own: the
harness of the benches that load it (storm.py, soak.py)."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import tempfile
from pathlib import Path

import rclpy
from domain_coordinator import domain_id as reserve_domain_id

from ctcr_planner.demo import localhost_discovery
from ctcr_planner.ros2_run import PACKAGE, ros2_run_executable


@contextlib.contextmanager
def planner_on_private_domain(*ros_args: str):
    """Yield (planner_node process, rclpy context, log path) on a reserved domain (localhost
    discovery); ``ros_args`` follow ``--ros-args``. The planner is stopped with SIGINT (SIGKILL
    after 10 s) and the context shut down on exit."""
    with reserve_domain_id() as domain, tempfile.TemporaryDirectory() as tmp:
        env = localhost_discovery(dict(os.environ))
        env["ROS_DOMAIN_ID"] = str(domain)
        os.environ.update(env)
        log = Path(tmp) / "planner.log"
        planner = subprocess.Popen(
            [str(ros2_run_executable(PACKAGE, "planner_node")), "--ros-args", *ros_args], env=env,
            stdout=log.open("w"), stderr=subprocess.STDOUT, start_new_session=True)
        context = rclpy.Context()
        rclpy.init(context=context, args=[], domain_id=domain)
        try:
            yield planner, context, log
        finally:
            _stop(planner)
            context.try_shutdown()


def _stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGINT)
        try:
            process.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
