"""Two hosts: planner_node (and the user, :func:`graph_user.main`) in one network namespace,
sim_node and recorder_node in another, joined by a veth pair; one plan-execute-record cycle
across them.

Discovery is the Jazzy default between hosts (ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET: SPDP
multicast, which Fast DDS sends on each interface, so the veth needs no multicast route) on the
run's private domain id. Fast DDS's shared-memory transport is off (FASTDDS_BUILTIN_TRANSPORTS=
UDPv4): the namespaces share /dev/shm, and the data must cross the link (its byte counters are
checked). The namespaces, the link and their private addresses exist only for the test.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from graph_user import stamp_ns
from test_nodes_processes import CYCLE_TIMEOUT, start, stop
from test_restarts import PLANNER_ARGS, SIM_ARGS

from ctcr_planner.bag.reader import Bag, BagError
from ctcr_planner.msg import ExecutionStatus, PlanResult

ADDRESSES = ("10.213.0.1/30", "10.213.0.2/30")   # host a (planner, user), host b (sim, recorder)
RECORDED = ("/plan_request", "/plan_result", "/planned_trajectory", "/execution_status")
REQUEST_ID = "two-hosts"
USER = Path(__file__).with_name("graph_user.py")


def ip(*args: str) -> str:
    return subprocess.run(["ip", *args], check=True, capture_output=True, text=True).stdout


class Hosts:
    """Two network namespaces ``names`` joined by veth ends ``links`` (one in each)."""

    def __init__(self, tag: str):
        self.names = (f"ctcr-{tag}-a", f"ctcr-{tag}-b")
        self.links = (f"ctcr{tag}a", f"ctcr{tag}b")   # at most 15 characters
        self.created: list[str] = []

    def create(self) -> None:
        for name in self.names:
            ip("netns", "add", name)
            self.created.append(name)
        (a, b), (link_a, link_b) = self.names, self.links
        ip("link", "add", link_a, "netns", a, "type", "veth", "peer", "name", link_b, "netns", b)
        for name, link, address in zip(self.names, self.links, ADDRESSES):
            ip("-n", name, "link", "set", "lo", "up")
            ip("-n", name, "addr", "add", address, "dev", link)
            ip("-n", name, "link", "set", link, "up")

    def remove(self) -> None:
        """Kill what still runs in the namespaces (only processes this test started live there),
        then delete them (the veth pair goes with them)."""
        for name in self.created:
            for pid in ip("netns", "pids", name).split():
                os.kill(int(pid), signal.SIGKILL)
            ip("netns", "delete", name)

    def exec_prefix(self, host: int) -> tuple[str, ...]:
        return ("ip", "netns", "exec", self.names[host])

    def received_bytes(self, host: int) -> int:
        stats = json.loads(ip("-n", self.names[host], "-s", "-j", "link", "show", self.links[host]))
        return stats[0]["stats64"]["rx"]["bytes"]


@pytest.fixture
def hosts():
    if os.geteuid() != 0:
        pytest.skip("creating network namespaces needs root")
    if shutil.which("ip") is None or subprocess.run(["ip", "netns", "list"],
                                                    capture_output=True).returncode != 0:
        pytest.skip("iproute2's `ip netns` is not available")
    hosts = Hosts(str(os.getpid()))
    try:
        hosts.create()
        yield hosts
    finally:
        hosts.remove()


def subnet_discovery(env: dict) -> dict:
    """``env`` (localhost discovery on the run's domain) for nodes on two hosts."""
    env = dict(env, ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET", FASTDDS_BUILTIN_TRANSPORTS="UDPv4")
    env.pop("ROS_STATIC_PEERS", None)
    return env


def test_plan_execute_record_cycle_across_two_hosts(hosts, process_env, tmp_path):
    env = subnet_discovery(process_env)
    bag = tmp_path / "two_hosts"
    include = ",".join(f"'^{topic}$'" for topic in RECORDED)
    nodes = [start("sim_node", env, tmp_path / "sim.log", *SIM_ARGS, prefix=hosts.exec_prefix(1)),
             start("recorder_node", env, tmp_path / "recorder.log", "-p", f"bag:={bag}",
                   "-p", f"include:=[{include}]", "-p", "discovery_period:=0.1",
                   "-p", "flush_period:=0.1", prefix=hosts.exec_prefix(1)),
             start("planner_node", env, tmp_path / "planner.log", *PLANNER_ARGS,
                   prefix=hosts.exec_prefix(0))]
    received_before = [hosts.received_bytes(host) for host in (0, 1)]
    try:
        user = subprocess.run([*hosts.exec_prefix(0), sys.executable, str(USER),
                               "--request-id", REQUEST_ID, "--matches", "2",
                               "--timeout", str(CYCLE_TIMEOUT)],
                              env=env, capture_output=True, text=True, timeout=2 * CYCLE_TIMEOUT)
        logs = "\n".join(f"--- {p.name}\n{p.read_text()}" for p in sorted(tmp_path.glob("*.log")))
        assert user.returncode == 0, f"{user.stdout}\n{user.stderr}\n{logs}"
        cycle = json.loads(user.stdout.strip().splitlines()[-1])
        assert cycle["status"] == PlanResult.STATUS_SUCCEEDED, cycle
        assert cycle["execution_state"] == ExecutionStatus.STATE_SUCCEEDED, cycle
        assert wait_for_recording(bag, nodes[1], cycle), logs
    finally:
        for node in nodes:
            stop(node)
    assert nodes[1].returncode == 0
    recorded = Bag(bag)   # finished: readable without --recover
    messages = {topic: [msg for _, msg in recorded.decoded([topic])] for topic in RECORDED}
    assert [r.request_id for r in messages["/plan_request"]] == [REQUEST_ID]
    assert [(r.request_id, r.status) for r in messages["/plan_result"]] == [
        (REQUEST_ID, PlanResult.STATUS_SUCCEEDED)]
    [trajectory] = messages["/planned_trajectory"]
    assert trajectory.header.stamp == messages["/plan_result"][0].header.stamp
    assert [s.state for s in messages["/execution_status"]
            if s.trajectory_stamp == trajectory.header.stamp][-1] == ExecutionStatus.STATE_SUCCEEDED
    # A sanity check of the set-up: the messages came over the link (discovery adds more).
    crossed = sum(len(m.data) for m in recorded.messages(RECORDED[:3]))
    assert hosts.received_bytes(1) - received_before[1] >= crossed
    assert hosts.received_bytes(0) > received_before[0]


def wait_for_recording(bag: Path, recorder: subprocess.Popen, cycle: dict) -> bool:
    """Until the recorder (flushing every 0.1 s) has written the cycle's final execution status
    (False after CYCLE_TIMEOUT)."""
    deadline = time.monotonic() + CYCLE_TIMEOUT
    while time.monotonic() < deadline:
        assert recorder.poll() is None, "recorder_node died"
        try:
            statuses = [s for _, s in Bag(bag, recover=True).decoded(["/execution_status"])]
        except BagError:   # no file yet
            statuses = []
        if any(s.state == cycle["execution_state"]
               and stamp_ns(s.trajectory_stamp) == cycle["trajectory_stamp"] for s in statuses):
            return True
        time.sleep(0.1)
    return False
