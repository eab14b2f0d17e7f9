"""Launch-free pytest harness for in-process ROS 2 tests.

Every test that asks for the ``ros`` fixture gets its own rclpy context, one executor holding all
of its nodes, and a clean teardown (executor shut down, every node destroyed, context shut down
and destroyed, so no DDS participant or thread survives the test). Discovery is switched off
(``ROS_AUTOMATIC_DISCOVERY_RANGE=OFF``, whatever the user's environment says): nodes of one
context talk to each other, but nothing crosses to other contexts or other processes on the
machine. Tests that start separate processes use ``ros_domain`` or ``demo_domains`` instead
(localhost discovery on domain ids that their worker reserved machine-wide, see
``reserved_domains``).
"""

import contextlib
import itertools
import os
import subprocess
import sys
import time
from collections.abc import Callable

import pytest
from domain_coordinator import domain_id as reserve_domain_id


def isolate_in_process_contexts(environ) -> None:
    """No discovery for the rclpy contexts of this process (also over a user's own
    ``export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``: with it, the workers' in-process graphs
    heard each other and 13 tests failed). OFF also ignores ROS_STATIC_PEERS; the deprecated
    ROS_LOCALHOST_ONLY is dropped so that rcl does not warn about it."""
    environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"
    environ.pop("ROS_LOCALHOST_ONLY", None)


# Before any rclpy.init(): isolation of in-process tests, and the ament index of the venv.
isolate_in_process_contexts(os.environ)
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
os.environ.setdefault("MPLBACKEND", "Agg")

import rclpy  # noqa: E402
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor  # noqa: E402

from ctcr_planner.demo import localhost_discovery  # noqa: E402

# Upper bound [s] of a wait for something that should happen (a message, a match, a state): the
# wait ends as soon as it happens, so the bound only matters when a test fails. Generous, because
# the suite runs three workers on two shared cores (steal time up to 38 % seen).
WAIT_TIMEOUT = 30.0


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

    def spin_until(self, condition: Callable[[], bool], timeout: float = WAIT_TIMEOUT) -> bool:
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

    def wait_for_subscribers(self, publisher, count: int = 1,
                             timeout: float = WAIT_TIMEOUT) -> bool:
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


# ROS domains of the tests that start processes (localhost discovery): each worker (or a run
# without xdist) reserves 1 + DEMO_BLOCK ids for its session with ROS 2's domain_coordinator
# (ament_cmake_ros), which holds TCP port 32768 + id for each. So the workers of one run, other
# runs on the machine (another clone, a second user, CI jobs side by side) and other packages'
# launch tests never share an id: with fixed ids per worker, two runs at once failed 5 and 8 tests.
# 100 ids (1..100): up to 25 workers in one run (scripts/run_tests.sh caps the count there).
DEMO_BLOCK = 3


@pytest.fixture(scope="session")
def reserved_domains():
    """This worker's 1 + DEMO_BLOCK reserved ROS domain ids (held until the session ends)."""
    with contextlib.ExitStack() as held:
        yield [held.enter_context(reserve_domain_id()) for _ in range(1 + DEMO_BLOCK)]


@pytest.fixture(scope="session")
def ros_domain(reserved_domains) -> int:
    """A ROS domain id of this worker, for tests that start separate processes."""
    return reserved_domains[0]


class DemoDomains:
    """The worker's demo domains, handed out in turn (a domain just left by one demo's nodes is
    not the next demo's)."""

    def __init__(self, block: list[int]):
        self.block = block
        self._turn = itertools.count()

    def next(self) -> int:
        return self.block[next(self._turn) % len(self.block)]


@pytest.fixture(scope="session")
def demo_domains(reserved_domains) -> DemoDomains:
    """Domains for ``demo --domain-id`` (disjoint from ``ros_domain`` and other workers')."""
    return DemoDomains(reserved_domains[1:])


@pytest.fixture
def process_env(ros_domain):
    """Environment for child processes: localhost discovery on the run's private domain, with the
    demo's Fast DDS start-up profile (nodes started together find each other in ~1 s, not 3 s)."""
    env = localhost_discovery(dict(os.environ))
    env["ROS_DOMAIN_ID"] = str(ros_domain)
    return env


@pytest.fixture
def ros_localhost(request, monkeypatch, process_env):
    """The ``ros`` harness, but discoverable by the child processes of ``process_env``."""
    for key in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID"):
        monkeypatch.setenv(key, process_env[key])
    return request.getfixturevalue("ros")


# ---- the command line, in process ---------------------------------------------------------------

@pytest.fixture
def cli(capsys):
    """``cli(*args)`` runs ``ctcr_planner.__main__.main(args)`` in this process (no interpreter
    start-up: the process-level paths are tested once per verb with a subprocess) and returns what
    ``python -m ctcr_planner ARGS`` would, as a ``subprocess.CompletedProcess``. An exception
    escaping ``main`` is not caught: it fails the test with the traceback the process would
    print."""
    from ctcr_planner.__main__ import main

    def run(*args: str) -> subprocess.CompletedProcess:
        capsys.readouterr()
        try:
            status = main(list(args))
        except SystemExit as exc:   # argparse's usage errors
            status = exc.code
        captured = capsys.readouterr()
        return subprocess.CompletedProcess(list(args), status, captured.out, captured.err)
    return run


# ---- scheduling over the xdist workers --------------------------------------------------------------

# scripts/run_tests.sh runs ``--dist loadgroup --no-loadscope-reorder``: the workers take the tests
# one at a time in collection order, and the tests marked ``xdist_group(name)`` (those sharing an
# expensive module fixture) as one unit on one worker, so that fixture runs once per suite. These
# modules are collected first, in this order: their tests start processes (colcon and CMake, the
# demo's four nodes, node launchers) or share a long fixture, and run longest. Started first, they
# overlap with the short in-process tests instead of forming the tail; on a fresh clone the two
# first colcon builds (40-70 s each) run on two workers at once instead of one after the other.
LONGEST_FIRST = ("test_colcon_build.py", "test_demo.py", "test_bag_cycle.py",
                 "test_nodes_processes.py", "test_restarts.py", "test_two_hosts.py",
                 "test_ocp_cli.py", "test_kinematics_reference.py")


def pytest_collection_modifyitems(items):
    """Collection order: the LONGEST_FIRST modules first (stable: each module stays in order)."""
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


def pytest_runtest_setup(item):
    """Under ``--dist loadgroup`` xdist appends ``@<group>`` to the node id of every test marked
    ``xdist_group`` and schedules by it; with pytest 9.2 that silently stopped (pytest-xdist#1386),
    so a grouped test fails here if its group did not take."""
    if (item.config.getoption("loadgroup", default=False)
            and item.get_closest_marker("xdist_group") and "@" not in item.nodeid):
        pytest.fail("pytest-xdist ignored this test's xdist_group mark (pytest-xdist#1386): "
                    "use the pytest pinned in requirements-dev.txt", pytrace=False)
