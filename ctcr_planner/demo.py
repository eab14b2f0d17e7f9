"""The main job: ``python -m ctcr_planner demo`` runs the whole system on a paper example.

It starts ``sim_node``, ``planner_node`` and ``recorder_node`` as separate processes through their
``ros2 run`` launchers (the ament-index lookup of :mod:`ctcr_planner.ros2_run`), each in its own
session, on a private ROS domain with localhost discovery (one without other nodes on this machine:
probed before the start and checked again before the request); sends the example's PlanRequest
(paper 6.1 by default) once the recorder has subscribed to every topic; shows the solver progress
(``plan_progress``) and the execution progress (``execution_status``); prints a summary of the
received PlanResult; once the recorder reports (``/recorder/status``) at least the messages the
demo received on each of its topics, stops the nodes (the recorder last, with SIGINT, so the bag
is finished) and writes the plots of the bag. Everything lands in one run folder::

    runs/<UTC time>-<example>/
        bag/bag_0.mcap, bag/metadata.yaml   rosbag2-compatible MCAP (all topics)
        plan_result.json                    the received PlanResult message, field by field
        summary.json                        the summary table's values
        *.png                               the plots of ``python -m ctcr_planner plot``
        logs/<node>.log                     stdout/stderr of each node
        <node>.params.yaml                  the parameters each node was started with

No process is left behind, also on SIGINT/SIGTERM/SIGHUP at any stage: signals only set a flag
that every wait loop checks; the ``finally`` block stops the children by process group (SIGINT,
planner and simulator first, the recorder last; SIGKILL after a timeout, which a second Ctrl-C
shortens), and the children get SIGTERM should this process die (PDEATHSIG).
Exit status: 0 on success, 1 on failure (a plan status other than SUCCEEDED included), 130/143 when
interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import itertools
import json
import math
import os
import random
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import yaml

PACKAGE = "ctcr_planner"
DEFAULT_EXAMPLE = "6_1_ftl_deviation"
NODE_EXECUTABLES = ("recorder_node", "sim_node", "planner_node")   # start order
# Node names, forced with a remap: the recorder's subscriptions are recognised by name, and any
# other node on the domain (or a second node of one of these names) is a foreign one.
NODE_NAMES = {"recorder_node": "recorder", "sim_node": "sim_node", "planner_node": "planner_node"}
RECORDER_NAME = NODE_NAMES["recorder_node"]
DEMO_NODE_NAME = "ctcr_demo"
FRAME_ID = "ctcr_base"            # the planner's and simulator's base frame (their default)
# Topics the recorder must have subscribed before the request goes out (the rest of the
# contract's topics too, as soon as they have a publisher).
REQUIRED_RECORDED_TOPICS = ("plan_request", "plan_progress", "plan_result", "planned_trajectory",
                            "execution_status", "joint_states")
CONTRACT_TOPICS = ("target_pose", "target_path", "plan_request", "plan_progress", "plan_result",
                   "planned_trajectory", "planned_backbone", "joint_states", "backbone", "tip_pose",
                   "execution_status")
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
PR_SET_PDEATHSIG = 1
FASTDDS_PROFILES_VARIABLE = "FASTRTPS_DEFAULT_PROFILES_FILE"   # Fast DDS 2.x (Jazzy)

DOMAIN_PROBE_TIME = 0.7   # [s] of discovery before a domain counts as free (localhost: < 0.1 s)
# [s] on the domain before the request goes out: Fast DDS participants announce themselves every
# 3 s, and a newcomer sometimes hears of one only then (measured: 1 probe in 8 took 3.1 s, the
# rest 0.2-0.6 s), so only after a full period are other nodes on the domain sure to have shown up.
DOMAIN_SETTLE_TIME = 3.3
# [s] to wait after the plan (and its execution) for the recorder to report every message the demo
# received; the publishers are stopped only then (they take undelivered latched messages with them).
RECORDING_TIMEOUT = 5.0
DEFAULT_DURATION = 5.0
SHORT_INTERVALS = 4
SHORT_DURATION = 1.0


class DemoError(RuntimeError):
    """A failure of the demo, with the message shown to the user."""


class Interrupted(Exception):
    """A stop signal arrived (SIGINT, SIGTERM or SIGHUP)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


# ---- command line --------------------------------------------------------------------------------

def add_demo_parser(subparsers) -> None:
    """Register the ``demo`` verb."""
    p = subparsers.add_parser(
        "demo", help="run planner, simulated robot and recorder on a paper example (the main job)",
        description="Start sim_node, planner_node and recorder_node (separate processes, private ROS "
                    "domain), plan and execute the example's motion, record everything to a bag, "
                    "print a summary and write the plots into one run folder.")
    p.add_argument("--example", default=DEFAULT_EXAMPLE, metavar="FILE",
                   help="example YAML: a path, or the name of a shipped one in config/examples "
                        f"(default: {DEFAULT_EXAMPLE}, the paper's example 6.1)")
    p.add_argument("--target", nargs=3, type=float, metavar=("X", "Y", "Z"),
                   help="target tip position [m] in the robot base frame (replaces the example's)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                   help="override an example key, as in the plan verb (e.g. lambda2=100); repeatable")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="run folder (default: runs/<UTC time>-<example>/); must not exist")
    p.add_argument("--domain-id", type=int, metavar="ID",
                   help="ROS domain id, 0..101; it must have no other nodes (default: a random "
                        "free one in 1..100, reserved for the run with ROS 2's domain_coordinator)")
    p.add_argument("--intervals", type=int, metavar="M", help="number m of pseudo-time intervals")
    p.add_argument("--duration", type=float, metavar="S",
                   help=f"trajectory_duration: execution time of the plan [s] (default "
                        f"{DEFAULT_DURATION:g}, {SHORT_DURATION:g} with --short)")
    p.add_argument("--time-limit", type=float, default=0.0, metavar="S",
                   help="planning time limit [s] (default: the planner's)")
    p.add_argument("--short", action="store_true",
                   help=f"quick mode for tests: m = {SHORT_INTERVALS} and duration "
                        f"{SHORT_DURATION:g} s unless given")
    p.add_argument("--startup-timeout", type=float, default=120.0, metavar="S",
                   help="wait at most this long for the nodes to come up (default 120)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.set_defaults(func=run_demo)


def run_demo(args) -> int:
    """Entry point of the verb; returns the exit status."""
    demo = Demo(args)
    return demo.run()


# ---- terminal output -----------------------------------------------------------------------------

class Console:
    """Stage messages and one updating progress line (plain lines when stdout is not a TTY).

    Output errors (a closed pipe: ``demo | head``) are swallowed, so they never cut the shutdown short.
    """

    def __init__(self, stream=None):
        self.stream = stream or sys.stdout
        try:
            self.tty = self.stream.isatty()
        except (AttributeError, ValueError):
            self.tty = False
        self._line_open = False
        self._last_plain = None

    def _write(self, text: str) -> None:
        try:
            self.stream.write(text)
            self.stream.flush()
        except (OSError, ValueError):
            pass

    def say(self, text: str) -> None:
        self.print(f"[demo] {text}")

    def progress(self, text: str, key=None) -> None:
        """Show ``text`` as the progress line; without a TTY print it when ``key`` changes."""
        if self.tty:
            self._write("\r\x1b[K" + text)
            self._line_open = True
        elif key is None or key != self._last_plain:
            self._last_plain = key
            self._write(text + "\n")

    def end_line(self) -> None:
        if self._line_open:
            self._write("\n")
            self._line_open = False
        self._last_plain = None

    def print(self, text: str = "") -> None:
        self.end_line()
        self._write(text + "\n")


def progress_bar(fraction: float, width: int = 30) -> str:
    fraction = min(max(fraction, 0.0), 1.0)
    filled = int(round(fraction * width))
    return "[" + "#" * filled + "-" * (width - filled) + "]"


# ---- child processes ------------------------------------------------------------------------------

try:   # looked up here, not in the forked child (no dlopen between fork and exec)
    _PRCTL = ctypes.CDLL(None, use_errno=True).prctl
except (OSError, AttributeError):
    _PRCTL = None


def localhost_discovery(env):
    """Set ``env`` (a dict, or ``os.environ``) for nodes started together on one machine: discovery
    on localhost only (Jazzy's ROS_AUTOMATIC_DISCOVERY_RANGE; the older ROS_LOCALHOST_ONLY and
    static peers removed) and, unless the user chose one, the shipped Fast DDS profile
    (``config/fastdds_discovery.xml``: they find each other in about 1 s, not 3 s). Returns env."""
    from ctcr_planner.config import fastdds_discovery_profile

    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)
    env.pop("ROS_STATIC_PEERS", None)
    env.setdefault(FASTDDS_PROFILES_VARIABLE, str(fastdds_discovery_profile()))
    return env


def _set_parent_death_signal() -> None:
    """In the child, before exec: SIGTERM when the demo dies (even by SIGKILL)."""
    if _PRCTL is not None:
        _PRCTL(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)


def process_group_members(pgid: int) -> list[int]:
    """Live pids (zombies excluded) whose process group is ``pgid``, from /proc."""
    members = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()   # after "pid (comm) "
        if fields[0] != "Z" and int(fields[2]) == pgid:
            members.append(int(entry))
    return members


@dataclass
class Child:
    """One node process: its own session (pgid = pid), output in its log file."""

    name: str
    argv: list[str]
    log_path: Path
    process: subprocess.Popen | None = None

    def start(self, env: dict) -> None:
        with open(self.log_path, "ab") as log:
            self.process = subprocess.Popen(
                self.argv, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                env=env, start_new_session=True, preexec_fn=_set_parent_death_signal)

    @property
    def pid(self) -> int | None:
        return None if self.process is None else self.process.pid

    def running(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def alive_members(self) -> list[int]:
        """Processes of the child's group still alive (the child itself included)."""
        if self.process is None:
            return []
        self.process.poll()   # reap the leader if it exited
        return process_group_members(self.process.pid)

    def signal_group(self, signum: int) -> None:
        if self.process is None:
            return
        try:
            os.killpg(self.process.pid, signum)
        except (ProcessLookupError, PermissionError):
            pass

    def log_tail(self, lines: int = 15) -> str:
        try:
            text = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join("    " + line for line in text[-lines:])


def stop_children(children: list[Child], timeout: float, console: Console,
                  hurry=lambda: False, hurry_timeout: float = 0.0) -> None:
    """SIGINT to every child's process group, wait up to ``timeout`` s (at most ``hurry_timeout``
    more once ``hurry()`` turns true: a second Ctrl-C), then SIGKILL whatever is left of the
    groups, and reap."""
    live = [c for c in children if c.alive_members()]
    for child in live:
        child.signal_group(signal.SIGINT)
    start = time.monotonic()
    deadline = start + timeout
    hurried = False
    while any(c.alive_members() for c in live) and time.monotonic() < deadline:
        if hurry() and not hurried:
            hurried = True
            deadline = min(deadline, time.monotonic() + hurry_timeout)
            console.say("second stop signal: "
                        + (f"waiting at most {hurry_timeout:g} s more" if hurry_timeout
                           else "killing now"))
        time.sleep(0.05)
    for child in live:
        if child.alive_members():
            console.say(f"{child.name} did not stop after {time.monotonic() - start:.1f} s: "
                        "killing its process group")
            child.signal_group(signal.SIGKILL)
    for child in live:
        if child.process is not None:
            try:
                child.process.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                pass
        end = time.monotonic() + 5.0
        while child.alive_members() and time.monotonic() < end:
            child.signal_group(signal.SIGKILL)
            time.sleep(0.05)
        code = child.process.returncode if child.process is not None else None
        if code is not None:
            how = f"killed by {signal.Signals(-code).name}" if code < 0 else f"exit status {code}"
            console.say(f"{child.name} stopped ({how})"
                        + ("" if code == 0 else f", log {child.log_path}"))


# ---- examples and requests -------------------------------------------------------------------------

def resolve_example(name: str) -> Path:
    """An example file from a path or the name of a shipped example (with or without .yaml)."""
    from ctcr_planner.ocp.examples import find_example

    try:
        return find_example(name).resolve()
    except FileNotFoundError as exc:
        raise DemoError(f"example {name!r} not found: {exc}") from exc


def example_overrides(args, length_unit: float | None = None) -> list[str]:
    """``key=value`` overrides for :func:`ctcr_planner.ocp.examples.load_example` from the options;
    ``--target`` (SI) needs the example's ``length_unit`` (its lengths are in that unit)."""
    overrides = list(args.overrides)
    if args.target is not None:
        if length_unit is None:
            raise ValueError("--target needs the example's length_unit")
        overrides.append("target_position=["
                         + ", ".join(repr(c / length_unit) for c in args.target) + "]")
    intervals = args.intervals if args.intervals is not None else (SHORT_INTERVALS if args.short else None)
    if intervals is not None:
        overrides.append(f"intervals={int(intervals)}")
    return overrides


def load_demo_example(path: Path, args):
    """The example of ``path`` with the options applied (``--set`` included, so a
    ``length_unit=`` override is the unit ``--target`` is converted to)."""
    from ctcr_planner.ocp.examples import load_example

    example = load_example(path, example_overrides(args) if args.target is None else list(args.overrides))
    if args.target is not None:   # again, with the target in the loaded example's length unit
        example = load_example(path, example_overrides(args, example.problem.length_unit))
    return example


def plan_status(code: int):
    """The ctcr_planner.ocp PlanStatus of a PlanResult message's status (None if unknown)."""
    from ctcr_planner.ocp import PlanStatus
    try:
        return PlanStatus(code)
    except ValueError:
        return None


# ---- message helpers -------------------------------------------------------------------------------

def message_to_dict(msg):
    """A ROS message as plain JSON data, field by field (non-finite floats become None)."""
    if hasattr(msg, "get_fields_and_field_types"):
        return {name: message_to_dict(getattr(msg, name)) for name in msg.get_fields_and_field_types()}
    if isinstance(msg, (bytes, bytearray)):
        return list(msg)
    if isinstance(msg, (list, tuple)) or type(msg).__name__ in ("array", "ndarray"):
        return [message_to_dict(item) for item in msg]
    if hasattr(msg, "item") and not isinstance(msg, (str, bool, int, float)):
        msg = msg.item()   # numpy scalar
    if isinstance(msg, float) and not math.isfinite(msg):
        return None
    return msg


def same_stamp(a, b) -> bool:
    return a.sec == b.sec and a.nanosec == b.nanosec


def fmt(value) -> str:
    """The summary's number format (also what the tests compare with the PlanResult)."""
    if value is None:
        return "nan"
    if isinstance(value, int):
        return str(value)
    return f"{value:.6g}"


# ---- the run -----------------------------------------------------------------------------------------

@dataclass
class Observed:
    """What the demo node received: the messages it uses, and how many arrived on each topic."""

    progress: list = field(default_factory=list)
    result: object = None
    trajectory: object = None
    statuses: list = field(default_factory=list)
    recording: object = None        # the recorder's latest RecordingStatus
    counts: dict = field(default_factory=dict)   # topic -> messages received


def unrecorded_topics(received: dict[str, int], recording) -> list[str]:
    """Topics of ``received`` (name -> messages the demo got) on which the recorder's
    RecordingStatus ``recording`` (None: none yet) counts fewer messages. The demo and the recorder
    subscribe before any of the nodes' publishers exist, so the recorder must get at least as many."""
    recorded = dict(zip(recording.topics, recording.message_counts)) if recording is not None else {}
    return [topic for topic, count in sorted(received.items())
            if recorded.get("/" + topic, 0) < count]


def reserve_random_domain(tried) -> tuple[int, contextlib.ExitStack]:
    """A ROS domain id in 1..100 (domain_coordinator's range), not in ``tried``, that no other
    process on this machine has reserved, tried in random order, and its reservation (ROS 2's
    domain_coordinator: TCP port 32768 + id is held until the returned stack is closed). The test
    runs reserve their ids the same way, so a demo never joins a domain a test's nodes are about
    to use, and two demos never pick one domain."""
    from domain_coordinator import domain_id as reserve_domain_id

    candidates = [d for d in range(1, 101) if d not in tried]
    order = itertools.cycle(random.sample(candidates, len(candidates)))  # its 100 tries: each once
    reservation = contextlib.ExitStack()
    try:
        domain = reservation.enter_context(reserve_domain_id(lambda: next(order)))
    except RuntimeError:
        raise DemoError(f"no free ROS domain found: 1..100 but {tried} are reserved") from None
    return domain, reservation


class Demo:
    """One run of the main job; see the module docstring."""

    def __init__(self, args):
        self.args = args
        self.console = Console()
        self.children: list[Child] = []
        self.stop_signal: int | None = None
        self.stopping = False
        self.hurry = False
        self.context = None
        self.node = None
        self.executor = None
        self.domain_reservation = contextlib.ExitStack()   # of a domain we chose (not --domain-id)
        self.joined_domain_at = 0.0   # time.monotonic() when our node joined the domain
        self.observed = Observed()
        self.run_dir: Path | None = None
        self.executed = False   # a plan was executed and recorded: the bag has something to plot
        self.started = time.monotonic()

    # -- signals --

    def _on_signal(self, signum, _frame) -> None:
        if self.stopping:
            self.hurry = True   # reported by stop_children (no printing in a signal handler)
            return
        if self.stop_signal is None:
            self.stop_signal = signum

    def check_signal(self) -> None:
        if self.stop_signal is not None and not self.stopping:
            raise Interrupted(self.stop_signal)

    def sleep(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.check_signal()
            time.sleep(min(0.05, max(end - time.monotonic(), 0.0)))

    # -- main --

    def run(self) -> int:
        previous = {sig: signal.signal(sig, self._on_signal) for sig in STOP_SIGNALS}
        status = 1
        try:
            status = self._run()
        except Interrupted as exc:
            self.console.say(f"interrupted by {exc}: stopping")
            status = 128 + exc.signum
        except DemoError as exc:
            self.console.say(f"error: {exc}")
            status = 1
        finally:
            self.stopping = True
            self._shutdown()
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        if self.executed and status in (0, 1) and not self.args.no_plots:
            status = self._plots() or status
        if self.run_dir is not None:
            outcome = "done" if status == 0 else f"failed (exit status {status})"
            self.console.say(f"{outcome} in {time.monotonic() - self.started:.1f} s; "
                             f"run folder: {self.run_dir}")
        return status

    def _run(self) -> int:
        args = self.args
        from ctcr_planner.ocp.problem import InvalidProblem

        example_path = resolve_example(args.example)
        try:
            example = load_demo_example(example_path, args)
        except Exception as exc:   # noqa: BLE001 - any bad file content is the user's input error
            detail = str(exc) if isinstance(exc, InvalidProblem) else f"{type(exc).__name__}: {exc}"
            raise DemoError(f"cannot load example {example_path}: {detail}") from exc
        self.check_signal()
        duration = args.duration if args.duration is not None else (
            SHORT_DURATION if args.short else DEFAULT_DURATION)
        if not duration > 0:
            raise DemoError(f"--duration must be > 0, got {duration}")
        robot_file = (example_path.parent / example.data["robot"]).resolve()
        self.robot_file = robot_file
        if args.domain_id is not None and not 0 <= args.domain_id <= 101:
            raise DemoError(f"--domain-id must be in 0..101, got {args.domain_id}")

        self.run_dir = self._make_run_dir(example.name)
        self.bag_dir = self.run_dir / "bag"
        (self.run_dir / "logs").mkdir()
        target = example.problem.target_position
        self.console.say(
            f"example {example.name} ({example_path}): target "
            f"({', '.join(f'{c:.4g}' for c in target)}) m, m = {example.intervals}, "
            f"trajectory {duration:g} s, robot {robot_file.name}")
        domain = self._choose_domain(args.domain_id)
        self.console.say(f"run folder {self.run_dir}, ROS domain {domain} (localhost only)")

        env = self._child_env(domain)
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        initial = [float(v) for v in example.problem.initial_controls]
        parameters = {
            "recorder_node": {"bag": str(self.bag_dir), "discovery_period": 0.25},
            "sim_node": {"robot_file": str(robot_file), "frame_id": FRAME_ID,
                         "initial_controls": initial},
            "planner_node": {"robot_file": str(robot_file), "frame_id": FRAME_ID,
                             "trajectory_duration": float(duration),
                             # the solver it builds at start-up is the one our request needs
                             "intervals": int(example.intervals),
                             "volume_measure": example.problem.volume_measure.name.lower()},
        }
        self.console.say("starting " + ", ".join(NODE_EXECUTABLES))
        for exe in NODE_EXECUTABLES:
            self.check_signal()
            self._start_node(exe, parameters[exe], env)

        self.console.say("waiting for the nodes (planner, simulator, recorder subscriptions; "
                         f"at least {DOMAIN_SETTLE_TIME:g} s on the domain, so that any other node "
                         "on it shows up)")
        self._wait_until_ready(args.startup_timeout)
        self.console.say("nodes ready")

        request = self._request(example)
        self.console.say(f"planning: sending plan_request {request.request_id!r}")
        t_sent = time.monotonic()
        self.request_publisher.publish(request)
        result = self._wait_for_result(request.request_id, t_sent)
        time_to_result = time.monotonic() - t_sent
        status = plan_status(result.status)
        status_name = status.name if status is not None else str(result.status)
        self.console.say(f"plan result: {status_name} after {result.iterations} iterations, "
                         f"{result.solve_time:.3g} s ({result.message})")
        execution_time = None
        if status is not None and status.has_plan:
            self.console.say(f"executing the plan on the simulated robot ({duration:g} s)")
            execution_time = self._wait_for_execution(duration)
            self.executed = True
        self._wait_for_recording()
        self._write_results(result, status_name, execution_time, time_to_result, example, domain)
        self._print_summary(result, status_name, execution_time, time_to_result, example)
        if status is None or status.name != "SUCCEEDED":
            raise DemoError(f"the plan failed: status {status_name}: {result.message}")
        return 0

    # -- set-up --

    def _make_run_dir(self, example_name: str) -> Path:
        if self.args.out is not None:
            run_dir = self.args.out
        else:
            stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
            run_dir = Path("runs") / f"{stamp}-{example_name}"
        run_dir = run_dir.expanduser().absolute()
        if run_dir.exists() and (not run_dir.is_dir() or any(run_dir.iterdir())):
            raise DemoError(f"run folder {run_dir} exists and is not empty")
        run_dir.mkdir(parents=True, exist_ok=True)
        return run_dir

    @staticmethod
    def _child_env(domain: int) -> dict:
        """The nodes' environment: ours (the venv's LD_LIBRARY_PATH and bootstrap guard stay
        together, recipe pitfall 10) plus the private domain and unbuffered output."""
        env = localhost_discovery(dict(os.environ))
        env["ROS_DOMAIN_ID"] = str(domain)
        env["PYTHONUNBUFFERED"] = "1"
        env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
        env.setdefault("MPLBACKEND", "Agg")
        return env

    def _start_node(self, exe: str, parameters: dict, env: dict) -> None:
        from ctcr_planner.ros2_run import ros2_run_executable
        try:
            launcher = ros2_run_executable(PACKAGE, exe)
        except (LookupError, OSError) as exc:   # PackageNotFoundError is a LookupError too
            raise DemoError(f"ros2 run {PACKAGE} {exe}: {exc} (set up with scripts/env.sh)") from exc
        node_name = NODE_NAMES[exe]
        params_file = self.run_dir / f"{exe}.params.yaml"
        params_file.write_text(yaml.safe_dump({"/**": {"ros__parameters": parameters}},
                                              sort_keys=False))
        argv = [str(launcher), "--ros-args", "--params-file", str(params_file),
                "-r", f"__node:={node_name}"]
        child = Child(exe, argv, self.run_dir / "logs" / f"{exe}.log")
        self.children.append(child)
        child.start(env)
        self.console.say(f"  {exe}: pid {child.pid}, log {child.log_path.relative_to(self.run_dir)}")

    def _choose_domain(self, requested: int | None) -> int:
        """A ROS domain without other nodes on this machine (localhost discovery): ``requested``
        (an error if it is busy) or one that :func:`reserve_random_domain` reserved for this run.
        Leaves our node open on it."""
        tried = []
        for attempt in range(1 if requested is not None else 8):
            if requested is None:
                domain, reservation = reserve_random_domain(tried)
            else:
                domain, reservation = requested, contextlib.ExitStack()
            tried.append(domain)
            self._open_ros(domain)
            others = self._foreign_nodes(DOMAIN_PROBE_TIME)
            if not others:
                self._create_endpoints()
                self.domain = domain
                self.domain_reservation = reservation
                return domain
            self._close_ros()
            reservation.close()
            if requested is not None:
                raise DemoError(f"ROS domain {domain} is in use on this machine by {others}: "
                                "choose another --domain-id (or leave it out)")
            self.console.say(f"ROS domain {domain} is in use by {others[:3]}: trying another")
        raise DemoError(f"no free ROS domain found (tried {tried})")

    def _open_ros(self, domain: int) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        localhost_discovery(os.environ)   # read by rclpy.init
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain,
                   signal_handler_options=SignalHandlerOptions.NO, args=[])
        self.node = rclpy.create_node(DEMO_NODE_NAME, context=self.context)
        self.joined_domain_at = time.monotonic()
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def _close_ros(self) -> None:
        if self.node is not None:
            self.executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
            self.node = None
        if self.context is not None:
            self.context.try_shutdown()
            self.context.destroy()
            self.context = None

    def _foreign_nodes(self, seconds: float) -> list[str]:
        """Names of other nodes seen on the domain within ``seconds`` of discovery."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.check_signal()
            self.executor.spin_once(timeout_sec=0.05)
        return sorted(f"{ns.rstrip('/')}/{name}" for name, ns in
                      self.node.get_node_names_and_namespaces() if name != DEMO_NODE_NAME)

    def _create_endpoints(self) -> None:
        from ctcr_planner.msg import (ExecutionStatus, PlanProgress, PlanRequest, PlanResult,
                                      RecordingStatus)
        from ctcr_planner.nodes.topics import QOS, RECORDING_STATUS_TOPIC
        from trajectory_msgs.msg import JointTrajectory

        obs = self.observed
        recording_status = f"/{RECORDER_NAME}/{RECORDING_STATUS_TOPIC.removeprefix('~/')}"
        self.request_publisher = self.node.create_publisher(PlanRequest, "plan_request",
                                                            QOS["plan_request"])

        def create(msg_type, topic, callback):
            def counted(msg):
                obs.counts[topic] = obs.counts.get(topic, 0) + 1
                callback(msg)
            return self.node.create_subscription(msg_type, topic, counted, QOS[topic])

        self.subscriptions = {
            "plan_progress": create(PlanProgress, "plan_progress", obs.progress.append),
            "plan_result": create(PlanResult, "plan_result", self._on_result),
            "planned_trajectory": create(JointTrajectory, "planned_trajectory", self._on_trajectory),
            "execution_status": create(ExecutionStatus, "execution_status", obs.statuses.append),
            "recording_status": self.node.create_subscription(
                RecordingStatus, recording_status,
                lambda msg: setattr(obs, "recording", msg), QOS["recording_status"]),
        }

    def _on_result(self, msg) -> None:
        if self.observed.result is None and msg.request_id == getattr(self, "request_id", None):
            self.observed.result = msg

    def _on_trajectory(self, msg) -> None:
        self.observed.trajectory = msg

    def spin(self, seconds: float = 0.05) -> None:
        self.check_signal()
        self.executor.spin_once(timeout_sec=seconds)
        self._check_children()

    def _check_children(self) -> None:
        for child in self.children:
            if child.process is not None and child.process.poll() is not None:
                raise DemoError(f"{child.name} exited with status {child.process.returncode}; "
                                f"last lines of {child.log_path}:\n{child.log_tail()}")

    def _subscribers(self, topic: str) -> set[str]:
        return {info.node_name for info in self.node.get_subscriptions_info_by_topic("/" + topic)}

    def _wait_until_ready(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        missing = []
        while True:
            missing = self._not_ready()
            if not missing:
                return
            if time.monotonic() > deadline:
                raise DemoError(f"the nodes did not come up within {timeout:g} s: waiting for "
                                + "; ".join(missing) + f" (logs in {self.run_dir / 'logs'})")
            self.spin(0.1)

    def _check_domain_is_ours(self) -> None:
        """DemoError if a node that is not ours shows up on the domain (discovery can take longer
        than the initial probe of :meth:`_choose_domain`)."""
        names = [name for name, _ in self.node.get_node_names_and_namespaces()]
        ours = {DEMO_NODE_NAME, *NODE_NAMES.values()}
        foreign = sorted({n for n in names if n not in ours or names.count(n) > 1})
        if foreign:
            raise DemoError(f"ROS domain {self.domain} is in use on this machine by {foreign} "
                            "(other nodes, or a second set of ours): choose another --domain-id "
                            "(or leave it out)")

    def _not_ready(self) -> list[str]:
        """What is still missing before the request may be sent."""
        self._check_domain_is_ours()
        missing = []
        others = {RECORDER_NAME, DEMO_NODE_NAME}
        if not self._subscribers("plan_request") - others:
            missing.append("planner subscribed to plan_request")
        if not self._subscribers("planned_trajectory") - others:
            missing.append("simulator subscribed to planned_trajectory")
        published = {t for t in CONTRACT_TOPICS if self.node.count_publishers("/" + t) > 0}
        for topic in REQUIRED_RECORDED_TOPICS:
            if topic not in published:
                missing.append(f"a publisher of {topic}")
        for topic in sorted(published | set(REQUIRED_RECORDED_TOPICS)):
            if RECORDER_NAME not in self._subscribers(topic):
                missing.append(f"recorder subscribed to {topic}")
        if self.request_publisher.get_subscription_count() < 2:
            missing.append("plan_request matched by planner and recorder")
        for topic, subscription in self.subscriptions.items():
            if subscription.get_publisher_count() < 1:
                missing.append(f"our {topic} subscription matched")
        on_domain = time.monotonic() - self.joined_domain_at
        if on_domain < DOMAIN_SETTLE_TIME:
            missing.append(f"{DOMAIN_SETTLE_TIME - on_domain:.1f} s more on domain {self.domain} "
                           "(any other node there announces itself within one period)")
        return missing

    # -- request, progress, result --

    def _request(self, example):
        stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S")
        self.request_id = f"demo-{example.name}-{stamp}"
        problem = example.problem
        problem.request_id = self.request_id
        from ctcr_planner.nodes.plan_messages import request_from_problem
        request = request_from_problem(problem, example.intervals, FRAME_ID)
        request.header.stamp = self.node.get_clock().now().to_msg()
        if self.args.time_limit:
            request.time_limit = float(self.args.time_limit)
        return request

    def _wait_for_result(self, request_id: str, t_sent: float):
        obs = self.observed
        limit = self.args.time_limit or 300.0
        deadline = t_sent + limit + 60.0
        shown = 0
        while obs.result is None:
            if time.monotonic() > deadline:
                raise DemoError(f"no plan_result for {request_id!r} within {limit + 60:g} s")
            self.spin(0.05)
            for p in obs.progress[shown:]:
                if p.request_id == request_id:
                    self.console.progress(
                        f"solving  iteration {p.iteration:4d}  objective {p.objective:12.6g}  "
                        f"violation {p.constraint_violation:9.2e}  {p.elapsed:6.2f} s",
                        key=p.iteration)
            shown = len(obs.progress)
        self.console.end_line()
        return obs.result

    def _wait_for_recording(self) -> None:
        """Wait until the recorder reports at least the messages we received on each of our
        topics (at most RECORDING_TIMEOUT; then a warning names the topics the bag may lack)."""
        deadline = time.monotonic() + RECORDING_TIMEOUT
        while missing := unrecorded_topics(self.observed.counts, self.observed.recording):
            if time.monotonic() > deadline:
                self.console.say(f"warning: after {RECORDING_TIMEOUT:g} s the recorder still has "
                                 f"fewer messages than we received on {', '.join(missing)}: the "
                                 "bag may lack them")
                return
            self.spin(0.05)

    def _wait_for_execution(self, duration: float) -> float:
        """Follow execution_status of our trajectory until SUCCEEDED; returns the execution time
        [s] between its first EXECUTING and its SUCCEEDED status (the simulator's stamps)."""
        from ctcr_planner.msg import ExecutionStatus
        from ctcr_planner.nodes.plan_messages import stamp_seconds

        obs = self.observed
        deadline = time.monotonic() + duration * 3 + 30.0
        start = None
        shown = 0
        while True:
            if time.monotonic() > deadline:
                raise DemoError(f"the plan was not executed within {duration * 3 + 30:g} s")
            self.spin(0.05)
            statuses = obs.statuses[shown:]
            shown = len(obs.statuses)
            for status in statuses:
                if obs.trajectory is None or not same_stamp(status.trajectory_stamp,
                                                            obs.trajectory.header.stamp):
                    continue
                if status.state == ExecutionStatus.STATE_EXECUTING:
                    if start is None:
                        start = stamp_seconds(status.header.stamp)
                    self.console.progress(
                        f"executing {progress_bar(status.progress)} {status.progress * 100:5.1f} %"
                        f"  {status.progress * duration:5.2f} / {duration:g} s",
                        key=int(status.progress * 10))
                elif status.state == ExecutionStatus.STATE_SUCCEEDED:
                    self.console.progress(f"executing {progress_bar(1.0)} 100.0 %"
                                          f"  {duration:5.2f} / {duration:g} s", key="done")
                    self.console.end_line()
                    end = stamp_seconds(status.header.stamp)
                    return end - (start if start is not None else end - duration)
                elif status.state in (ExecutionStatus.STATE_REJECTED, ExecutionStatus.STATE_ABORTED):
                    self.console.end_line()
                    raise DemoError(f"the simulator did not execute the plan: {status.message}")

    # -- results --

    def _summary_rows(self, result, status_name: str, execution_time, time_to_result,
                      example) -> list[tuple]:
        unit = example.problem.length_unit
        unit_text = "m" if unit == 1.0 else f"{unit:g} m"
        tangent = result.tip_tangent_error
        return [
            ("status", status_name, result.message),
            ("objective J", fmt(result.objective), f"length unit {unit_text}"),
            ("  M1 final tip", fmt(result.m1), "eq. (10)/(11)"),
            ("  J1 path", fmt(result.j1), "eq. (12)"),
            ("  J2 volume", fmt(result.j2), "eq. (13)-(15)"),
            ("  J3 rates", fmt(result.j3), "integral |v|^2"),
            ("tip position error", fmt(result.tip_position_error),
             f"m ({result.tip_position_error * 1e3:.3g} mm)"),
            ("tip tangent error", fmt(tangent), f"rad ({math.degrees(tangent):.3g} deg)"),
            ("iterations", fmt(int(result.iterations)), ""),
            ("solve time", fmt(result.solve_time), "s (IPOPT)"),
            ("request to result", f"{time_to_result:.3g}", "s (wall clock: set-up, solve, checks)"),
            ("execution time", "-" if execution_time is None else fmt(execution_time),
             "s" if execution_time is not None else "not executed"),
            ("run folder", str(self.run_dir), ""),
        ]

    def _print_summary(self, result, status_name, execution_time, time_to_result, example) -> None:
        rows = self._summary_rows(result, status_name, execution_time, time_to_result, example)
        width = max(len(r[0]) for r in rows)
        value_width = max(len(r[1]) for r in rows[:-1])
        rule = "-" * (width + value_width + 30)
        self.console.print()
        self.console.print(f"summary: {example.name}, PlanResult {result.request_id!r}")
        self.console.print(rule)
        for label, value, note in rows:
            self.console.print(f"{label:<{width}}  {value:<{value_width}}  {note}".rstrip())
        self.console.print(rule)

    def _write_results(self, result, status_name, execution_time, time_to_result, example,
                       domain) -> None:
        plan = message_to_dict(result)
        (self.run_dir / "plan_result.json").write_text(json.dumps(plan, indent=1) + "\n")
        summary = {
            "example": example.name, "status": status_name, "message": result.message,
            "request_id": result.request_id,
            **{k: plan[k] for k in ("objective", "m1", "j1", "j2", "j3", "tip_position_error",
                                    "tip_tangent_error", "iterations", "solve_time")},
            "execution_time": execution_time, "time_to_result": time_to_result,
            "length_unit": example.problem.length_unit,
            "target_position": [float(c) for c in example.problem.target_position],
            "ros_domain_id": domain, "run_folder": str(self.run_dir), "bag": str(self.bag_dir),
        }
        (self.run_dir / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")

    # -- shutdown and plots --

    def _shutdown(self) -> None:
        if self.children:
            self.console.end_line()
            self.console.say("stopping planner_node and sim_node")
            others = [c for c in self.children if c.name != "recorder_node"]
            stop_children(others, 10.0, self.console, hurry=lambda: self.hurry)
            recorder = [c for c in self.children if c.name == "recorder_node"]
            if recorder and recorder[0].alive_members():
                self.console.say("stopping recorder_node (finishing the bag)")
            stop_children(recorder, 20.0, self.console, hurry=lambda: self.hurry,
                          hurry_timeout=3.0)   # the bag is finished in well under a second
        self._close_ros()
        self.domain_reservation.close()
        for child in self.children:
            if child.alive_members():
                self.console.say(f"warning: {child.name} (pgid {child.pid}) is still alive")
        if self.run_dir is not None and (self.bag_dir / "metadata.yaml").is_file():
            self.console.say(f"bag: {self.bag_dir}")

    def _plots(self) -> int:
        from ctcr_planner.bag.plots import plot_bag
        self.console.say("writing plots")
        try:
            paths = plot_bag(self.bag_dir, self.run_dir, str(self.robot_file))
        except KeyboardInterrupt:
            self.console.say("interrupted while plotting")
            return 130
        except Exception as exc:   # noqa: BLE001 - report any plotting failure as such
            self.console.say(f"error: plotting {self.bag_dir} failed: {type(exc).__name__}: {exc}")
            return 1
        for path in paths:
            self.console.say(f"  plot {Path(path).name}")
        return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ctcr_planner.demo")
    add_demo_parser(parser.add_subparsers(dest="verb", required=True))
    args = parser.parse_args(["demo", *(sys.argv[1:] if argv is None else argv)])
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
