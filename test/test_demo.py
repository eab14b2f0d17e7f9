"""The main job (``python -m ctcr_planner demo``, README: ``scripts/run_demo.sh``) end to end.

The demo runs as a subprocess in its own session, in ``--short`` mode, on the test run's private
ROS domain. It starts the installed sim_node, planner_node and recorder_node (``ros2 run``
launchers), so these tests exercise the installed package (``scripts/run_tests.sh`` installs the
current sources first). Checked: exit status, the run folder (a bag that ``rosbags`` reads, with
the PlanResult; PNGs; plan_result.json), that the printed summary, the JSON and the recorded
PlanResult agree, and that SIGINT/SIGTERM at each stage leave no process behind and a readable bag.
"""

from __future__ import annotations

import json
import math
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
RUN_TIMEOUT = 120.0          # one --short run takes ~10 s on 2 cores once set up
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
SUMMARY_FIELDS = {            # summary label -> PlanResult field
    "objective J": "objective", "M1 final tip": "m1", "J1 path": "j1", "J2 volume": "j2",
    "J3 rates": "j3", "tip position error": "tip_position_error",
    "tip tangent error": "tip_tangent_error", "stability margin": "stability_margin",
    "iterations": "iterations", "solve time": "solve_time",
}


# ---- helpers -------------------------------------------------------------------------------------

class DemoProcess:
    """``python -m ctcr_planner demo ARGS`` in its own session, stdout read line by line."""

    def __init__(self, args: list[str], env: dict):
        self.process = subprocess.Popen(
            [sys.executable, "-m", "ctcr_planner", "demo", *args], cwd=REPO, env=env,
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            start_new_session=True)
        self.lines: list[str] = []
        self._queue: queue.Queue = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.process.stdout:
            self._queue.put(line.rstrip("\n"))
        self._queue.put(None)

    def wait_for_line(self, pattern: str, timeout: float = RUN_TIMEOUT) -> str:
        """The first (new) output line matching ``pattern``; fails on timeout or end of output."""
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout
        while True:
            try:
                line = self._queue.get(timeout=max(deadline - time.monotonic(), 0.01))
            except queue.Empty:
                pytest.fail(f"no line matching {pattern!r} within {timeout} s:\n{self.output}")
            if line is None:
                self._queue.put(None)
                pytest.fail(f"demo ended before a line matching {pattern!r}:\n{self.output}")
            self.lines.append(line)
            if regex.search(line):
                return line

    def finish(self, timeout: float = RUN_TIMEOUT) -> int:
        try:
            status = self.process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            pytest.fail(f"demo did not finish within {timeout} s:\n{self.output}")
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:   # drain the reader
            try:
                line = self._queue.get(timeout=0.5)
            except queue.Empty:
                continue
            if line is None:
                break
            self.lines.append(line)
        return status

    def kill(self) -> None:
        for pgid in [self.process.pid, *self.child_pids()]:
            try:
                os.killpg(pgid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        self.process.wait(timeout=10)

    @property
    def output(self) -> str:
        return "\n".join(self.lines)

    def child_pids(self) -> dict[str, int]:
        """Node processes the demo reported (``  <node>: pid N, log ...``)."""
        pids = {}
        for line in self.lines:
            match = re.search(r"\]\s+(\w+_node): pid (\d+)", line)
            if match:
                pids[match.group(1)] = int(match.group(2))
        return pids


def sessions_and_groups() -> list[tuple[int, int, int, str]]:
    """(pid, pgid, sid, state) of every process, from /proc."""
    rows = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            fields = stat[stat.rindex(")") + 2:].split()
            rows.append((int(entry), int(fields[2]), int(fields[3]), fields[0]))
    return rows


def assert_nodes_stopped(demo: DemoProcess) -> None:
    """The demo itself stopped every node it started (not their parent-death signal), the
    recorder last."""
    stopped = [m.group(1) for m in re.finditer(r"^\[demo\] (\w+_node) stopped \((.*)\)", demo.output, re.M)]
    assert sorted(stopped) == sorted(demo.child_pids()), demo.output
    if "recorder_node" in stopped:
        assert stopped[-1] == "recorder_node", demo.output


def assert_nothing_left(demo: DemoProcess) -> None:
    """No process in the demo's session or in any node's session/process group, zombies included
    (the demo must reap its children), and no reported node pid alive."""
    ids = {demo.process.pid, *demo.child_pids().values()}
    deadline = time.monotonic() + 5.0   # the kernel may need a moment after the last exit
    while True:
        left = [row for row in sessions_and_groups() if row[1] in ids or row[2] in ids]
        if not left or time.monotonic() > deadline:
            break
        time.sleep(0.1)
    assert not left, f"processes left behind (pid, pgid, sid, state): {left}\n{demo.output}"


def read_bag(bag_dir: Path) -> dict[str, list]:
    """Every message of the bag decoded by rosbags' AnyReader, per topic."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    messages: dict[str, list] = {}
    with AnyReader([bag_dir], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for connection, _, raw in reader.messages():
            messages.setdefault(connection.topic, []).append(reader.deserialize(raw, connection.msgtype))
    return messages


def recorded_execution_time(messages: dict[str, list]) -> float:
    """[s] between the first EXECUTING and the SUCCEEDED execution_status of the recorded
    trajectory, by their header stamps."""
    from ctcr_planner.msg import ExecutionStatus

    def seconds(stamp) -> float:
        return stamp.sec + 1e-9 * stamp.nanosec

    [trajectory] = messages["/planned_trajectory"]
    ours = [s for s in messages["/execution_status"]
            if seconds(s.trajectory_stamp) == seconds(trajectory.header.stamp)]
    started = next(s for s in ours if s.state == ExecutionStatus.STATE_EXECUTING)
    done = next(s for s in ours if s.state == ExecutionStatus.STATE_SUCCEEDED)
    return seconds(done.header.stamp) - seconds(started.header.stamp)


def scalar_fields(plan: dict) -> dict:
    return {k: v for k, v in plan.items() if k not in ("points", "header", "final_tip_position")}


def same_number(a, b) -> bool:
    """Equal, with JSON's null standing for a non-finite float."""
    if a is None or b is None:
        return (a is None or not math.isfinite(a)) and (b is None or not math.isfinite(b))
    return a == b


@pytest.fixture
def demo_env():
    env = dict(os.environ)
    env.pop("ROS_DOMAIN_ID", None)
    return env


def demo_args(tmp_path: Path, domain: int, *extra: str) -> list[str]:
    """--short into tmp_path/run on ``domain`` (from the ``demo_domains`` fixture: this xdist
    worker's, disjoint from the other workers' and from the process tests' ``ros_domain``), with a
    request time limit no load reaches (with the planner's 3 s, a loaded machine turned the
    unreachable target's UNREACHABLE into TIME_LIMIT)."""
    return ["--short", "--out", str(tmp_path / "run"), "--domain-id", str(domain),
            "--time-limit", "60", *extra]


# ---- a full short run --------------------------------------------------------------------------------

# The tests of short_run run on one xdist worker, so the demo runs once per suite (conftest).
shares_short_run = pytest.mark.xdist_group("demo_short_run")


@pytest.fixture(scope="module")
def short_run(tmp_path_factory, demo_domains):
    """One complete ``demo --short`` run (shared by the checks below)."""
    tmp_path = tmp_path_factory.mktemp("demo")
    demo = DemoProcess(demo_args(tmp_path, demo_domains.next()), dict(os.environ))
    status = demo.finish()
    return demo, status, tmp_path / "run"


@shares_short_run
def test_short_run_succeeds_and_fills_the_run_folder(short_run):
    demo, status, run_dir = short_run
    assert status == 0, demo.output
    assert_nodes_stopped(demo)
    assert "recorder_node stopped (exit status 0)" in demo.output
    assert_nothing_left(demo)
    assert set(demo.child_pids()) == {"sim_node", "planner_node", "recorder_node"}, demo.output
    assert (run_dir / "bag" / "bag_0.mcap").is_file() and (run_dir / "bag" / "metadata.yaml").is_file()
    pngs = sorted(run_dir.glob("*.png"))
    assert len(pngs) >= 2, f"{pngs}\n{demo.output}"
    for png in pngs:
        data = png.read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 10_000, png
    for node in ("sim_node", "planner_node", "recorder_node"):
        log = (run_dir / "logs" / f"{node}.log").read_text()
        assert "XMLPARSER" not in log, log     # Fast DDS read the shipped discovery profile
    assert any(line.startswith("solving  iteration") for line in demo.lines), demo.output
    assert any(line.startswith("executing [") and "100.0 %" in line for line in demo.lines)
    assert f"run folder          {run_dir}" in demo.output


@shares_short_run
def test_bag_holds_the_whole_session_and_the_plan_result(short_run):
    demo, status, run_dir = short_run
    assert status == 0, demo.output
    messages = read_bag(run_dir / "bag")
    for topic in ("/plan_request", "/plan_progress", "/plan_result", "/planned_trajectory",
                  "/execution_status", "/joint_states", "/tip_pose"):
        assert messages.get(topic), f"{topic} missing from the bag: {sorted(messages)}"
    assert len(messages["/plan_request"]) == 1 and len(messages["/plan_result"]) == 1
    assert messages["/plan_result"][0].request_id == messages["/plan_request"][0].request_id
    states = [s.state for s in messages["/execution_status"]]
    assert 2 in states, f"no SUCCEEDED execution status in the bag: {states}"


@shares_short_run
def test_summary_json_and_bag_agree(short_run):
    demo, status, run_dir = short_run
    assert status == 0, demo.output
    messages = read_bag(run_dir / "bag")
    recorded = messages["/plan_result"][0]
    plan = json.loads((run_dir / "plan_result.json").read_text())
    # plan_result.json is the received message, field by field, equal to the recorded one
    recorded_tip = recorded.final_tip_position
    assert plan["final_tip_position"] == {"x": recorded_tip.x, "y": recorded_tip.y, "z": recorded_tip.z}
    for name, value in scalar_fields(plan).items():
        assert same_number(value, getattr(recorded, name)) if isinstance(value, float) or value is None \
            else value == getattr(recorded, name), name
    assert plan["status"] == 0
    assert plan["header"]["stamp"] == {"sec": recorded.header.stamp.sec,
                                       "nanosec": recorded.header.stamp.nanosec}
    assert len(plan["points"]) == len(recorded.points) > 1
    for mine, theirs in zip(plan["points"], recorded.points):
        assert mine["t"] == theirs.t
        assert mine["segment_lengths"] == list(theirs.segment_lengths)
        assert mine["rotations"] == list(theirs.rotations)
    # the printed summary shows these numbers (6 significant digits)
    for label, name in SUMMARY_FIELDS.items():
        match = re.search(rf"^\s*{re.escape(label)}\s+(\S+)", demo.output, re.M)
        assert match, f"summary line {label!r} missing:\n{demo.output}"
        value = getattr(recorded, name)
        expected = str(value) if isinstance(value, int) else f"{value:.6g}"
        assert match.group(1) == expected, (label, match.group(1), value)
    assert re.search(r"^status\s+SUCCEEDED", demo.output, re.M), demo.output
    # execution time: from the first EXECUTING to the SUCCEEDED status of the plan's trajectory,
    # in the simulator's stamps (as recorded)
    execution = float(re.search(r"^execution time\s+(\S+)", demo.output, re.M).group(1))
    assert execution == pytest.approx(recorded_execution_time(messages), rel=1e-5)
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["status"] == "SUCCEEDED" and summary["objective"] == plan["objective"]


# ---- interruption at every stage ------------------------------------------------------------------

STAGES = {
    # stage: the output line after which the signal is sent
    "domain probe": r"^\[demo\] example ",
    "startup": r"recorder_node: pid \d+",
    "waiting for nodes": r"waiting for the nodes",
    "solve": r"^solving  iteration",
    "execution": r"^executing \[",
}


def interrupt(demo: DemoProcess, *signums: int) -> int:
    """Send the signals in turn, 0.1 s apart (the later ones arrive while the demo stops, like
    Ctrl-C pressed again); the demo's exit status."""
    try:
        for signum in signums:
            os.kill(demo.process.pid, signum)
            time.sleep(0.1)
        return demo.finish(timeout=60)
    finally:
        if demo.process.poll() is None:
            demo.kill()


def assert_interrupted_cleanly(demo: DemoProcess, status: int, signum: int, bag: Path,
                               stage: str) -> None:
    """Exit status 128 + signal, every node stopped by the demo itself (the recorder last and
    cleanly once the request went out), nothing left, and a readable bag."""
    assert status == 128 + signum, demo.output
    assert f"interrupted by {signal.Signals(signum).name}" in demo.output
    assert_nodes_stopped(demo)
    assert_nothing_left(demo)
    if stage in ("solve", "execution"):
        assert (bag / "metadata.yaml").is_file(), demo.output
        assert "recorder_node stopped (exit status 0)" in demo.output
    if (bag / "bag_0.mcap").exists():
        messages = read_bag(bag)   # the recorder was stopped cleanly: the bag is complete
        if stage in ("solve", "execution"):
            assert messages.get("/plan_request"), sorted(messages)


# The execution stage is the busy-domain test's first demo (test_a_busy_domain_is_refused):
# SIGTERM, then SIGINT twice while it stops (Ctrl-C pressed again).
@pytest.mark.parametrize("stage", ["domain probe", "startup", "waiting for nodes", "solve"],
                         ids=["probe", "startup", "waiting", "solve"])
def test_a_signal_at_any_stage_leaves_no_process_and_a_readable_bag(tmp_path, demo_env, stage,
                                                                     demo_domains):
    """Interrupted by SIGINT at ``stage``, the demo stops every node itself and exits 128 + signal
    (assert_interrupted_cleanly)."""
    demo = DemoProcess(demo_args(tmp_path, demo_domains.next(), "--no-plots"), demo_env)
    try:
        demo.wait_for_line(STAGES[stage])
    except BaseException:
        demo.kill()
        raise
    status = interrupt(demo, signal.SIGINT)
    assert_interrupted_cleanly(demo, status, signal.SIGINT, tmp_path / "run" / "bag", stage)


def test_an_unreachable_target_fails_with_a_clear_message(tmp_path, demo_domains, demo_env):
    """Also: the simulator starts in the example's y(0) (here overridden; [theta, L] in 0.1 m)."""
    demo = DemoProcess(demo_args(tmp_path, demo_domains.next(), "--no-plots",
                                 "--target", "1", "1", "1",
                                 "--set", "initial_controls=[0.6, 3.5, 3.9, 0.45, 0.55, 0.5]"),
                       demo_env)
    status = demo.finish()
    assert status == 1, demo.output
    assert re.search(r"^status\s+UNREACHABLE", demo.output, re.M), demo.output
    assert "error: the plan failed: status UNREACHABLE" in demo.output
    assert "target not reached" in demo.output
    assert_nodes_stopped(demo)
    assert_nothing_left(demo)
    messages = read_bag(tmp_path / "run" / "bag")
    assert messages["/plan_result"][0].status == 1
    assert list(messages["/plan_request"][0].initial_controls) == pytest.approx(
        [0.045, 0.055, 0.05, 0.6, 3.5, 3.9], abs=1e-12)
    joints = dict(zip(messages["/joint_states"][0].name, messages["/joint_states"][0].position))
    assert joints == pytest.approx({"tube1_extension": 0.15, "tube2_extension": 0.105,
                                    "tube3_extension": 0.05, "tube1_rotation": 0.6,
                                    "tube2_rotation": 3.5, "tube3_rotation": 3.9}, abs=1e-12)
    assert not (tmp_path / "run" / "summary.json").read_text().count("NaN")   # strict JSON


def test_the_readme_command_sets_up_and_runs_the_demo_verb():
    """scripts/run_demo.sh sources env.sh (idempotent: nothing to do after run_tests.sh) and
    execs the demo verb with its arguments."""
    completed = subprocess.run(["bash", str(REPO / "scripts" / "run_demo.sh"), "--help"],
                               capture_output=True, text=True, timeout=600)
    assert completed.returncode == 0, completed.stderr
    assert "usage: python -m ctcr_planner demo" in completed.stdout
    assert "--short" in completed.stdout and "--example FILE" in completed.stdout


def test_a_busy_domain_is_refused(tmp_path, demo_env, demo_domains):
    """--domain-id of a domain with nodes on it (another demo's) is refused: at once if discovery
    shows them within the initial probe, else before the request goes out (it then stops the
    nodes it started); the other demo carries on, and SIGTERM, then SIGINT twice while it stops,
    stop it cleanly in its execution stage (the execution case of the signal test above): the
    first signal decides the exit status."""
    first = DemoProcess(["--short", "--duration", "30", "--no-plots", "--out", str(tmp_path / "a"),
                         "--domain-id", str(demo_domains.next())], demo_env)
    try:
        line = first.wait_for_line(r"ROS domain \d+ \(localhost only\)")
        domain = re.search(r"ROS domain (\d+)", line).group(1)
        first.wait_for_line(STAGES["execution"])
        second = DemoProcess(["--short", "--domain-id", domain, "--out", str(tmp_path / "b")],
                             demo_env)
        assert second.finish() == 1, second.output
        assert f"error: ROS domain {domain} is in use on this machine by [" in second.output
        assert "sending plan_request" not in second.output
        assert_nodes_stopped(second)
        assert_nothing_left(second)
        assert first.process.poll() is None, first.output
    except BaseException:
        first.kill()
        raise
    status = interrupt(first, signal.SIGTERM, signal.SIGINT, signal.SIGINT)
    assert_interrupted_cleanly(first, status, signal.SIGTERM, tmp_path / "a" / "bag", "execution")
    assert "second stop signal: " in first.output, first.output   # it hurried, the bag is whole


def test_bad_options_fail_before_starting_anything(tmp_path, demo_env, demo_domains):
    demo = DemoProcess(["--example", "no_such_example", "--out", str(tmp_path / "run"),
                        "--domain-id", str(demo_domains.next())], demo_env)
    assert demo.finish() == 1
    assert "example 'no_such_example' not found" in demo.output
    assert not demo.child_pids()


def test_the_default_domain_is_one_that_nobody_else_reserved():
    """Three candidate ids (all others count as tried), two of them reserved by someone else (this
    test): the demo's default domain is the third, held until the demo releases it; with none
    left, a clear error. Only three ids, because the pool is shared with everything running."""
    import contextlib

    from domain_coordinator import domain_id

    from ctcr_planner.demo import DemoError, reserve_random_domain

    with contextlib.ExitStack() as others:
        first, second = (others.enter_context(domain_id()) for _ in range(2))
        with domain_id() as free:   # a third free id, released at once
            pass
        tried = [d for d in range(1, 101) if d not in (first, second, free)]
        domain, reservation = reserve_random_domain(tried)
        with reservation:
            assert domain == free
            with pytest.raises(DemoError, match="no free ROS domain found"):
                reserve_random_domain(tried)


def test_target_is_converted_with_the_loaded_length_unit():
    """--target is SI; it is written in the example's length unit, the one after --set
    (length_unit=1 here: the old re-read of the YAML file used its 0.1)."""
    import argparse

    from ctcr_planner.demo import load_demo_example, resolve_example

    target = [-0.03, 0.01, 0.09]
    for overrides, unit in (([], 0.1), (["length_unit=1.0", "initial_controls=[0.5, 3.64, 3.84, "
                                          "0.04, 0.06, 0.05]"], 1.0)):
        args = argparse.Namespace(overrides=overrides, target=target, intervals=None, short=True)
        example = load_demo_example(resolve_example("6_1_ftl_deviation"), args)
        assert example.problem.length_unit == unit and example.intervals == 4
        np.testing.assert_allclose(example.problem.target_position, target, rtol=1e-12)


def test_localhost_discovery_sets_the_range_and_the_shipped_profile_unless_one_is_chosen():
    import xml.etree.ElementTree as ElementTree

    from ctcr_planner.config import fastdds_discovery_profile
    from ctcr_planner.demo import FASTDDS_PROFILES_VARIABLE, localhost_discovery

    env = localhost_discovery({"ROS_LOCALHOST_ONLY": "1", "ROS_STATIC_PEERS": "10.0.0.1"})
    assert env == {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
                   FASTDDS_PROFILES_VARIABLE: str(fastdds_discovery_profile())}
    chosen = localhost_discovery({FASTDDS_PROFILES_VARIABLE: "/mine.xml"})
    assert chosen[FASTDDS_PROFILES_VARIABLE] == "/mine.xml"
    ns = {"dds": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    participant = ElementTree.parse(fastdds_discovery_profile()).getroot().find("dds:participant", ns)
    assert participant.get("is_default_profile") == "true"
    announcements = participant.find(
        "dds:rtps/dds:builtin/dds:discovery_config/dds:initialAnnouncements", ns)
    assert int(announcements.findtext("dds:count", namespaces=ns)) == 20
    assert int(announcements.findtext("dds:period/dds:nanosec", namespaces=ns)) == 100_000_000


def test_the_demo_waits_for_the_recorder_to_hold_what_it_received():
    from ctcr_planner.demo import unrecorded_topics
    from ctcr_planner.msg import RecordingStatus

    received = {"plan_result": 1, "execution_status": 3}
    assert unrecorded_topics(received, None) == ["execution_status", "plan_result"]
    status = RecordingStatus(topics=["/plan_result", "/execution_status", "/joint_states"],
                             message_counts=[1, 2, 500])
    assert unrecorded_topics(received, status) == ["execution_status"]
    status.message_counts = [1, 4, 500]
    assert unrecorded_topics(received, status) == []
    assert unrecorded_topics({}, None) == []


def test_status_names_and_plans_come_from_ocp_plan_status():
    from ctcr_planner.demo import plan_status
    from ctcr_planner.msg import PlanResult as PlanResultMsg
    from ctcr_planner.ocp import PlanStatus

    assert plan_status(PlanResultMsg.STATUS_UNREACHABLE) is PlanStatus.UNREACHABLE
    assert plan_status(PlanResultMsg.STATUS_UNREACHABLE).has_plan
    assert not plan_status(PlanResultMsg.STATUS_TIME_LIMIT).has_plan
    assert plan_status(99) is None


# ---- the request the demo sends ----------------------------------------------------------------------

@pytest.mark.parametrize("name", ["6_1_ftl_deviation", "6_1_swept_area", "6_2_straight_line",
                                  "6_3_reorient"])
def test_request_carries_the_example_problem(name):
    """The planner node reads back the example's problem from the demo's PlanRequest (the node's
    own conversion), node values of the path included."""
    from ctcr_planner.demo import FRAME_ID, resolve_example
    from ctcr_planner.nodes.plan_messages import problem_from_request, request_from_problem
    from ctcr_planner.ocp.examples import load_example
    from ctcr_planner.ocp.grid import resample_directions, resample_in_time

    example = load_example(resolve_example(name))
    problem = example.problem
    request = request_from_problem(problem, example.intervals, FRAME_ID)
    assert request.header.frame_id == FRAME_ID and request.intervals == example.intervals
    back = problem_from_request(request, problem.request_id, initial_controls=None,
                                reference_controls=[9.0] * 6, position_tolerance=1.0,
                                length_unit=7.0)
    for field in ("initial_controls", "target_position", "target_tangent", "target_quaternion",
                  "cone_axis"):
        mine, theirs = getattr(problem, field), getattr(back, field)
        if mine is None:
            continue
        np.testing.assert_allclose(theirs, mine, rtol=0, atol=1e-12, err_msg=field)
    if problem.reference_controls is not None:
        np.testing.assert_allclose(back.reference_controls, problem.reference_controls, atol=1e-12)
    assert back.weights == problem.weights
    assert (back.orientation_mode, back.volume_measure) == (problem.orientation_mode,
                                                            problem.volume_measure)
    assert (back.length_unit, back.position_tolerance, back.cone_half_angle) == (
        problem.length_unit, problem.position_tolerance, problem.cone_half_angle)
    m = example.intervals
    if problem.path_positions is None:
        assert back.path_positions is None
    else:
        np.testing.assert_allclose(resample_in_time(back.path_positions, m),
                                   resample_in_time(problem.path_positions, m), atol=1e-12)
    assert request.path_has_tangents == (problem.path_tangents is not None)
    if problem.path_tangents is None:
        assert back.path_tangents is None   # 6.3: position tracking only, no tangent term
    else:
        np.testing.assert_allclose(resample_directions(back.path_tangents, m),
                                   resample_directions(problem.path_tangents, m), atol=1e-12)


@shares_short_run
def test_foxglove_reads_the_demo_bag_as_rosbags_does(short_run):
    """Foxglove's own libraries (test/foxglove_reader.py): every channel's schema parses, every
    message of every topic deserializes to the values rosbags reads."""
    from foxglove_reader import assert_foxglove_reads_as_rosbags

    demo, status, run_dir = short_run
    assert status == 0, demo.output
    counts = assert_foxglove_reads_as_rosbags(run_dir / "bag")
    assert {"/plan_result", "/planned_trajectory", "/joint_states", "/diagnostics"} <= set(counts)
