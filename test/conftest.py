"""Launch-free pytest harness for in-process ROS 2 tests.

Every test that asks for the ``ros`` fixture gets its own rclpy context, one executor holding all
of its nodes, and a clean teardown (executor shut down, every node destroyed, context shut down
and destroyed, so no DDS participant or thread survives the test). Discovery is switched off
(``ROS_AUTOMATIC_DISCOVERY_RANGE=OFF``): nodes of one context talk to each other, but nothing
crosses to other contexts or other processes on the machine. Tests that start separate processes
use ``ros_domain`` instead (localhost discovery on a domain id unique to the test run).
"""

import os
import sys
import time
from collections.abc import Callable

import pytest

# Before any rclpy.init(): isolation of in-process tests, and the ament index of the venv.
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
os.environ.setdefault("MPLBACKEND", "Agg")

import rclpy  # noqa: E402
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor  # noqa: E402


class RosHarness:
    """One rclpy context, one executor, and the nodes of one test."""

    def __init__(self, context: rclpy.Context, executor):
        self.context = context
        self.executor = executor
        self.nodes = []

    def add(self, node):
        """Put an already created node (made with ``context=self.context``) into the executor."""
        self.executor.add_node(node)
        self.nodes.append(node)
        return node

    def node(self, name: str, **kwargs):
        """Create a plain node in this context and add it to the executor."""
        return self.add(rclpy.create_node(name, context=self.context, **kwargs))

    def spin_until(self, condition: Callable[[], bool], timeout: float = 5.0) -> bool:
        """Spin the executor until ``condition()`` holds or ``timeout`` seconds pass."""
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.01)
        return True

    def spin_for(self, duration: float) -> None:
        """Spin the executor for ``duration`` seconds."""
        self.spin_until(lambda: False, timeout=duration)

    def wait_for_subscribers(self, publisher, count: int = 1, timeout: float = 5.0) -> bool:
        """Spin until ``publisher`` is matched by at least ``count`` subscriptions."""
        return self.spin_until(lambda: publisher.get_subscription_count() >= count, timeout)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=2.0)
        for node in self.nodes:
            node.destroy_node()
        self.nodes.clear()
        self.context.try_shutdown()
        self.context.destroy()


def make_harness(executor_kind: str = "single") -> RosHarness:
    context = rclpy.Context()
    rclpy.init(context=context, args=[])
    executor_class = SingleThreadedExecutor if executor_kind == "single" else MultiThreadedExecutor
    return RosHarness(context, executor_class(context=context))


@pytest.fixture
def ros():
    """A fresh in-process ROS harness with a single-threaded executor."""
    harness = make_harness("single")
    try:
        yield harness
    finally:
        harness.close()


@pytest.fixture(params=["single", "multi"])
def ros_any_executor(request):
    """The same harness, once with a single- and once with a multi-threaded executor."""
    harness = make_harness(request.param)
    try:
        yield harness
    finally:
        harness.close()


@pytest.fixture(scope="session")
def ros_domain() -> int:
    """A ROS domain id unique to this test run, for tests that start separate processes."""
    return int(os.environ.get("CTCR_TEST_DOMAIN_ID", 1 + os.getpid() % 100))


@pytest.fixture
def process_env(ros_domain):
    """Environment for child processes: localhost discovery on the run's private domain."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(ros_domain)
    return env
