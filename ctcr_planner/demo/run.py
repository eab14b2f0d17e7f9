"""One run of the main job, stage by stage (see :mod:`ctcr_planner.demo`): load the example, make
the run folder, choose the domain, start the nodes, wait until they are ready, send the request,
follow the solve and the execution, wait for the recording, summarise, stop, plot.

The parts live in their own modules: :mod:`.supervisor` (processes and signals), :mod:`.domain`
(the ROS domain and discovery), :mod:`.topics` (the demo node's endpoints), :mod:`.console`
(progress lines and the summary table) and :mod:`.run_folder`.
"""

from __future__ import annotations

import contextlib
import os
import time
from datetime import datetime, timezone
from pathlib import Path

from .cli import load_demo_example, plan_status, resolve_example, trajectory_duration
from .console import (Console, execution_progress_line, solver_progress_line, summary_rows,
                      summary_table)
from .domain import (DOMAIN_SETTLE_TIME, NODE_NAMES, RosSession, child_env, choose_domain,
                     missing_before_request)
from .errors import DemoError, Interrupted
from .run_folder import RunFolder
from .supervisor import Child, StopSignals, check_running, stop_children
from .topics import DemoEndpoints, same_stamp, unrecorded_topics

PACKAGE = "ctcr_planner"
NODE_EXECUTABLES = ("recorder_node", "sim_node", "planner_node")   # start order
FRAME_ID = "ctcr_base"            # the planner's and simulator's base frame (their default)
# [s] to wait after the plan (and its execution) for the recorder to report every message the demo
# received; the publishers are stopped only then (they take undelivered latched messages with them).
RECORDING_TIMEOUT = 5.0
OBSTACLES_TIMEOUT = 30.0         # s: the planner takes a published obstacle set (markers back)


class Demo:
    """One run of the main job; see the module docstring."""

    def __init__(self, args):
        self.args = args
        self.console = Console()
        self.signals = StopSignals()
        self.children: list[Child] = []
        self.ros = RosSession(check_signal=self.signals.check)
        self.endpoints: DemoEndpoints | None = None
        self.domain_reservation = contextlib.ExitStack()   # of a domain we chose (not --domain-id)
        self.folder: RunFolder | None = None
        self.executed = False   # a plan was executed and recorded: the bag has something to plot
        self.started = time.monotonic()

    @property
    def run_dir(self) -> Path | None:
        return None if self.folder is None else self.folder.path

    # -- main --

    def run(self) -> int:
        self.signals.install()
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
            self.signals.stopping = True
            self._shutdown()
            self.signals.restore()
        if self.executed and status in (0, 1) and not self.args.no_plots:
            status = self._plots() or status
        if self.run_dir is not None:
            outcome = "done" if status == 0 else f"failed (exit status {status})"
            self.console.say(f"{outcome} in {time.monotonic() - self.started:.1f} s; "
                             f"run folder: {self.run_dir}")
        return status

    def _run(self) -> int:
        args = self.args
        from ctcr_planner.ocp.problem import DEFAULT_STABILITY_MARGIN, InvalidProblem

        example_path = resolve_example(args.example)
        try:
            example = load_demo_example(example_path, args)
        except Exception as exc:   # noqa: BLE001 - any bad file content is the user's input error
            detail = str(exc) if isinstance(exc, InvalidProblem) else f"{type(exc).__name__}: {exc}"
            raise DemoError(f"cannot load example {example_path}: {detail}") from exc
        self.signals.check()
        duration = trajectory_duration(args)
        if not duration > 0:
            raise DemoError(f"--duration must be > 0, got {duration}")
        robot_file = (example_path.parent / example.data["robot"]).resolve()
        self.robot_file = robot_file
        if args.domain_id is not None and not 0 <= args.domain_id <= 101:
            raise DemoError(f"--domain-id must be in 0..101, got {args.domain_id}")

        if not (example.problem.stability_guard
                and example.problem.stability_margin == DEFAULT_STABILITY_MARGIN):
            self.console.say("note: planner_node plans with the stability guard and its default "
                             f"delta {DEFAULT_STABILITY_MARGIN:g} (the example's stability_guard "
                             "and stability_margin apply to the plan verb)")
        self.folder = RunFolder.create(args.out, example.name)
        target = example.problem.target_position
        self.console.say(
            f"example {example.name} ({example_path}): target "
            f"({', '.join(f'{c:.4g}' for c in target)}) m, m = {example.intervals}, "
            f"trajectory {duration:g} s, robot {robot_file.name}")
        domain, self.domain_reservation = choose_domain(self.ros, args.domain_id, self.console.say)
        self.endpoints = DemoEndpoints(self.ros.node)
        self.console.say(f"run folder {self.run_dir}, ROS domain {domain} (localhost only)")

        env = child_env(domain)
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        initial = [float(v) for v in example.problem.initial_controls]
        parameters = {
            "recorder_node": {"bag": str(self.folder.bag), "discovery_period": 0.25},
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
            self.signals.check()
            self._start_node(exe, parameters[exe], env)

        self.console.say("waiting for the nodes (planner, simulator, recorder subscriptions; "
                         f"at least {DOMAIN_SETTLE_TIME:g} s on the domain, so that any other node "
                         "on it shows up)")
        self._wait_until_ready(args.startup_timeout)
        self.console.say("nodes ready")

        if example.problem.obstacles:
            self._send_obstacles(example.problem.obstacles)
        request = self._request(example)
        self.console.say(f"planning: sending plan_request {request.request_id!r}")
        t_sent = time.monotonic()
        self.endpoints.request_publisher.publish(request)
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
        unit = example.problem.length_unit
        self.folder.write_results(
            result, example=example.name, status=status_name, execution_time=execution_time,
            time_to_result=time_to_result, length_unit=unit,
            target_position=[float(c) for c in example.problem.target_position],
            ros_domain_id=domain)
        executed = [s.min_clearance for s in self.endpoints.observed.statuses
                    if s.state == s.STATE_SUCCEEDED]
        rows = summary_rows(result, status_name, execution_time, time_to_result, unit, self.run_dir,
                            executed[-1] if executed else None)
        for line in summary_table(f"summary: {example.name}, PlanResult {result.request_id!r}", rows):
            self.console.print(line)
        if status is None or status.name != "SUCCEEDED":
            raise DemoError(f"the plan failed: status {status_name}: {result.message}")
        return 0

    # -- nodes --

    def _start_node(self, exe: str, parameters: dict, env: dict) -> None:
        from ctcr_planner.ros2_run import ros2_run_executable
        try:
            launcher = ros2_run_executable(PACKAGE, exe)
        except (LookupError, OSError) as exc:   # PackageNotFoundError is a LookupError too
            raise DemoError(f"ros2 run {PACKAGE} {exe}: {exc} (set up with scripts/env.sh)") from exc
        params_file = self.folder.write_parameters(exe, parameters)
        argv = [str(launcher), "--ros-args", "--params-file", str(params_file),
                "-r", f"__node:={NODE_NAMES[exe]}"]
        child = Child(exe, argv, self.folder.log_file(exe))
        self.children.append(child)
        child.start(env)
        self.console.say(f"  {exe}: pid {child.pid}, log {child.log_path.relative_to(self.run_dir)}")

    def spin(self, seconds: float = 0.05) -> None:
        self.ros.spin_once(seconds)
        check_running(self.children)

    def _wait_until_ready(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while missing := missing_before_request(self.ros, self.endpoints.request_publisher,
                                                self.endpoints.subscriptions):
            if time.monotonic() > deadline:
                raise DemoError(f"the nodes did not come up within {timeout:g} s: waiting for "
                                + "; ".join(missing) + f" (logs in {self.run_dir / 'logs'})")
            self.spin(0.1)

    # -- request, progress, result --

    def _send_obstacles(self, scene) -> None:
        """Publish the example's scene on ``obstacles`` (latched) and wait until the planner has
        taken it (its obstacle markers arrive)."""
        from std_msgs.msg import Header

        from ctcr_planner.nodes.obstacles import obstacle_message

        self.console.say(f"obstacles: publishing {len(scene)} obstacle(s)")
        self.endpoints.obstacle_publisher.publish(obstacle_message(scene, Header(frame_id=FRAME_ID)))
        deadline = time.monotonic() + OBSTACLES_TIMEOUT
        while self.endpoints.observed.obstacle_markers is None:
            if time.monotonic() > deadline:
                raise DemoError(f"the planner did not take the obstacles within "
                                f"{OBSTACLES_TIMEOUT:g} s (no obstacle_markers)")
            self.spin(0.05)

    def _request(self, example):
        stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S")
        request_id = self.endpoints.request_id = f"demo-{example.name}-{stamp}"
        problem = example.problem
        problem.request_id = request_id
        from ctcr_planner.nodes.plan_messages import request_from_problem
        request = request_from_problem(problem, example.intervals, FRAME_ID)
        request.header.stamp = self.ros.node.get_clock().now().to_msg()
        time_limit = self.args.time_limit or example.data.get("time_limit", 0.0)
        if time_limit:
            request.time_limit = float(time_limit)
        return request

    def _wait_for_result(self, request_id: str, t_sent: float):
        obs = self.endpoints.observed
        limit = self.args.time_limit or 300.0
        deadline = t_sent + limit + 60.0
        shown = 0
        while obs.result is None:
            if time.monotonic() > deadline:
                raise DemoError(f"no plan_result for {request_id!r} within {limit + 60:g} s")
            self.spin(0.05)
            for p in obs.progress[shown:]:
                if p.request_id == request_id:
                    self.console.progress(solver_progress_line(p), key=p.iteration)
            shown = len(obs.progress)
        self.console.end_line()
        return obs.result

    def _wait_for_recording(self) -> None:
        """Wait until the recorder reports at least the messages we received on each of our
        topics (at most RECORDING_TIMEOUT; then a warning names the topics the bag may lack)."""
        obs = self.endpoints.observed
        deadline = time.monotonic() + RECORDING_TIMEOUT
        while missing := unrecorded_topics(obs.counts, obs.recording):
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

        obs = self.endpoints.observed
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
                    self.console.progress(execution_progress_line(status.progress, duration),
                                          key=int(status.progress * 10))
                elif status.state == ExecutionStatus.STATE_SUCCEEDED:
                    self.console.progress(execution_progress_line(1.0, duration), key="done")
                    self.console.end_line()
                    if status.snap_count:
                        self.console.say(f"warning: the simulated robot snapped: {status.message}")
                    end = stamp_seconds(status.header.stamp)
                    return end - (start if start is not None else end - duration)
                elif status.state in (ExecutionStatus.STATE_REJECTED, ExecutionStatus.STATE_ABORTED):
                    self.console.end_line()
                    raise DemoError(f"the simulator did not execute the plan: {status.message}")

    # -- shutdown and plots --

    def _shutdown(self) -> None:
        say, hurry = self.console.say, (lambda: self.signals.hurry)
        if self.children:
            self.console.end_line()
            say("stopping planner_node and sim_node")
            others = [c for c in self.children if c.name != "recorder_node"]
            stop_children(others, 10.0, say, hurry=hurry)
            recorder = [c for c in self.children if c.name == "recorder_node"]
            if recorder and recorder[0].alive_members():
                say("stopping recorder_node (finishing the bag)")
            stop_children(recorder, 20.0, say, hurry=hurry,
                          hurry_timeout=3.0)   # the bag is finished in well under a second
        self.ros.close()
        self.domain_reservation.close()
        for child in self.children:
            if child.alive_members():
                say(f"warning: {child.name} (pgid {child.pid}) is still alive")
        if self.folder is not None and (self.folder.bag / "metadata.yaml").is_file():
            say(f"bag: {self.folder.bag}")

    def _plots(self) -> int:
        from ctcr_planner.bag.plots import plot_bag
        self.console.say("writing plots")
        bag = self.folder.bag
        try:
            paths = plot_bag(bag, self.run_dir, str(self.robot_file))
        except KeyboardInterrupt:
            self.console.say("interrupted while plotting")
            return 130
        except Exception as exc:   # noqa: BLE001 - report any plotting failure as such
            self.console.say(f"error: plotting {bag} failed: {type(exc).__name__}: {exc}")
            return 1
        for path in paths:
            self.console.say(f"  plot {Path(path).name}")
        return 0
