"""planner_node: plans concentric tube robot motions by optimal control (ctcr_planner.ocp).

Requests come from ``target_pose`` (PoseStamped: tip target; with orientation_mode 'tangent' its
z axis is the tip-tangent target, with 'full' its orientation), ``target_path`` (nav_msgs/Path:
the tip path over pseudo-time, last pose = final target; tangents below),
``plan_request`` (PlanRequest, full control) and the ``compute_plan`` service (ComputePlan, the
same planner answered synchronously). Topic requests take weights, mode, m and limits from the
parameters; lambda1 (path tracking) applies to target_path requests only. The initial condition
of every plan is the latest ``joint_states`` (joint convention of ctcr_planner.model.joints)
unless a PlanRequest gives initial_controls; without either the request is INVALID_REQUEST.

For ``target_path`` the poses' z axes are the path tangents n_path(t) of J1's tangent term when
lambda_orientation > 0 (its weight); with lambda_orientation = 0 the path is position only and its
orientations are not read (the last pose's still gives the tangent/full target). A PlanRequest
says it explicitly (``path_has_tangents``); its zero fields (intervals, length_unit,
position_tolerance, time_limit) take the parameters.

Every request gets exactly one ``plan_result`` (a service call also its response). Checks that
need no solver (frames, finite and well-formed fields, fields in their parameters' ranges, joint
state) answer INVALID_REQUEST at once and leave a running solve alone. Valid requests are
solved one at a time in a worker thread; a new valid request, by topic or service, preempts the
running or queued one, which is answered PREEMPTED. No callback waits for a solve: the service's
response is sent by the worker (:class:`~.deferred_service.DeferredService`), so parameters,
joint_states and invalid requests are served during a solve, with any executor. At shutdown
(destroy_node) the running and the queued request are answered CANCELLED. At start-up
the worker first builds the solver of the default configuration (parameters intervals and
volume_measure; logged when ready), so the first plan is fast; earlier requests wait for it.
Progress is published on ``plan_progress`` from the solver's iteration callback. By default
(terminal_mode constraint) a target is reached within position_tolerance (1 mm) and
orientation_tolerance (1 deg), or answered UNREACHABLE with a plan to the nearest reachable tip;
y_FTL is derived per request unless the reference_controls parameter sets one
(ctcr_planner.ocp.planner, Reach). Plans (SUCCEEDED and
UNREACHABLE, the best reachable plan) are published as ``planned_trajectory`` and
``planned_backbone`` markers before their result, all in the frame the request was validated in.
The trajectory's point k < m carries the velocity of the interval [t_k, t_{k+1}] (the plan's y(t)
is piecewise linear, eq. 18), the last point velocity 0: a driver holding each point's velocity
until the next (zero-order hold, as sim_node) passes through every planned y(t_k).

Solvers are cached per m: the default m's (parameter intervals) and the last one used, at most.
Their model and transcriptions come from the process-wide caches (``Planner(share_builds=True)``):
a planner node started next to another of the same robot in one process (composed, or the
in-process tests) builds only its IPOPT instances. Memory: a transcription takes 10-55 MB (m up
to 200); the cached planners hold at most 4 and the process-wide cache keeps the last 4.
"""

from __future__ import annotations

import itertools
import threading
import time
from dataclasses import dataclass

import numpy as np
from geometry_msgs.msg import PoseStamped, Vector3
from nav_msgs.msg import Path
from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from ctcr_planner.model import load_robot
from ctcr_planner.model.ftl import check_follow_the_leader
from ctcr_planner.model.joints import joints_to_controls, order_by_name
from ctcr_planner.msg import PlanProgress, PlanRequest
from ctcr_planner.msg import PlanResult as PlanResultMsg
from ctcr_planner.ocp import (InvalidProblem, OrientationMode, Planner, PlanProblem, PlanResult,
                              PlanStatus, TerminalMode, VolumeMeasure)
from ctcr_planner.ocp.problem import NAVIGATION_DISTANCE_SMOOTHING, check_controls, validate_problem
from ctcr_planner.srv import ComputePlan

from .common import (DEFAULT_ROBOT_FILE, ParamSpec, array_parameter, check_choice, check_range,
                     declare_parameters, resolve_robot_file, run_node, usage_text)
from .deferred_service import DeferredService, PendingCall
from .markers import plan_markers
from .obstacles import ObstacleInput
from .plan_messages import (position_array, problem_from_request, progress_message, result_message,
                            trajectory_message, z_axis)
from .topics import COMPUTE_PLAN_SERVICE, QOS

WEIGHT_RANGE = (0.0, 1e6)
MAX_INTERVALS = 200
STATE_POLL_PERIOD = 0.05         # s: how often a request waiting for the first state is checked
WORKER_STOP_TIMEOUT = 30.0       # s: shutdown waits this long for a solve to stop
RESULT_DELIVERY_TIMEOUT = 2.0    # s: and this long for the subscribers to acknowledge the results
VOLUME_MEASURES = {"ftl_deviation": VolumeMeasure.FTL_DEVIATION, "swept_area": VolumeMeasure.SWEPT_AREA}
ORIENTATION_MODES = {"none": OrientationMode.NONE, "tangent": OrientationMode.TANGENT,
                     "full": OrientationMode.FULL}
TERMINAL_MODES = {"constraint": TerminalMode.CONSTRAINT, "penalty": TerminalMode.PENALTY}

PARAMETERS = (
    ParamSpec("robot_file", DEFAULT_ROBOT_FILE,
              "robot YAML: absolute, relative to the working directory or to "
              "share/ctcr_planner/config", read_only=True),
    ParamSpec("frame_id", "ctcr_base", "robot base frame: targets must be given in it, outputs use it"),
    ParamSpec("lambda0", 400.0, "weight of the final tip penalty M1, eqs. (10)/(11)", WEIGHT_RANGE),
    ParamSpec("lambda1", 400.0, "weight of path tracking J1, eq. (12) (target_path requests only)",
              WEIGHT_RANGE),
    ParamSpec("lambda2", 50.0, "weight of the working volume J2, eqs. (13)-(15)", WEIGHT_RANGE),
    ParamSpec("lambda3", 5.0, "weight of the rate regularisation J3", WEIGHT_RANGE),
    ParamSpec("lambda_orientation", 0.0,
              "lambda of (10)-(12): orientation versus position (tangent/full modes, path tangents)",
              WEIGHT_RANGE),
    ParamSpec("volume_measure", "ftl_deviation", "working-volume measure J2",
              choices=tuple(VOLUME_MEASURES)),
    ParamSpec("orientation_mode", "none",
              "tip orientation target of target_pose/target_path: none, tangent (z axis), full",
              choices=tuple(ORIENTATION_MODES)),
    ParamSpec("intervals", 10, "number m of pseudo-time intervals", (1, MAX_INTERVALS)),
    ParamSpec("time_limit", 3.0, "wall-clock limit of a request [s] (inverse kinematics, solves "
              "and fallbacks)", (0.01, 3600.0)),
    ParamSpec("state_timeout", 2.0,
              "how long a request waits for the first joint_states before it is rejected [s]",
              (0.0, 60.0)),
    ParamSpec("trajectory_duration", 5.0,
              "duration of the published trajectory: time_from_start = t * duration [s]",
              (0.01, 3600.0)),
    ParamSpec("reference_controls", [],
              "follow-the-leader reference y_FTL = [L (m), theta (rad)] of J2 (13); empty: per "
              "request, the follow-the-leader configuration that reaches the target"),
    ParamSpec("length_unit", 0.1,
              "length [m] in which the objective and the weights are evaluated (paper: 0.1 m)",
              (1e-6, 1e3)),
    ParamSpec("distance_smoothing", NAVIGATION_DISTANCE_SMOOTHING,
              "eps of the smoothed FTL distance of J2 (13), in length_unit (1e-4: the paper's "
              "section 6.1; 1e-2: robust solves from any start, bench/reach.py)", (1e-8, 1.0)),
    ParamSpec("terminal_mode", "constraint",
              "how the target enters: constraint (reach it within the tolerances) or penalty "
              "(the paper's M1, eqs. (10)/(11))", choices=tuple(TERMINAL_MODES)),
    ParamSpec("position_tolerance", 0.001,
              "tip error [m] allowed at t = 1 (the reach constraint; beyond it a plan is "
              "UNREACHABLE)", (1e-9, 10.0)),
    ParamSpec("orientation_tolerance", float(np.radians(1.0)),
              "tip tangent/orientation angle [rad] allowed at t = 1 by the reach constraint",
              (1e-6, 3.14)),
    ParamSpec("clearance", 0.001, "clearance [m] of the robot's surface from the obstacles of the "
              "latest obstacles set (issue 21)", (0.0, 0.1)),
)

# PlanRequest fields that stand for the parameter of the same name (0: the parameter's value):
# a request's non-zero value must be in the parameter's range (PARAMETERS: one source of ranges).
PARAMETER_FIELDS = ("intervals", "time_limit", "length_unit", "position_tolerance",
                    "orientation_tolerance", "distance_smoothing", "clearance")

INTERFACES = (
    ("subscribes", "target_pose", "geometry_msgs/PoseStamped"),
    ("subscribes", "target_path", "nav_msgs/Path"),
    ("subscribes", "plan_request", "ctcr_planner/PlanRequest"),
    ("subscribes", "joint_states", "sensor_msgs/JointState (initial condition)"),
    ("subscribes", "obstacles", "ctcr_planner/ObstacleSet (transient_local; the scene)"),
    ("publishes", "obstacle_markers", "visualization_msgs/MarkerArray (transient_local)"),
    ("publishes", "planned_trajectory", "trajectory_msgs/JointTrajectory (transient_local)"),
    ("publishes", "planned_backbone", "visualization_msgs/MarkerArray (transient_local)"),
    ("publishes", "plan_result", "ctcr_planner/PlanResult (transient_local)"),
    ("publishes", "plan_progress", "ctcr_planner/PlanProgress"),
    ("service", COMPUTE_PLAN_SERVICE, "ctcr_planner/srv/ComputePlan"),
)


@dataclass
class PlanJob:
    """One accepted request: the problem for the planner and what the outputs need."""

    request_id: str
    problem: PlanProblem | None        # None for a request answered without solving
    frame_id: str                      # the planner frame the request was validated in
    intervals: int
    time_limit: float
    duration: float
    received: float                    # time.monotonic() at reception
    call: PendingCall | None = None    # the service call that waits for the PlanResult
    preempted_by: str | None = None    # set (under the node's lock) to stop the running solve
    answered: bool = False


class PlannerNode(Node):
    """The planner node; see the module docstring. ``**kwargs`` go to rclpy's Node."""

    def __init__(self, **kwargs):
        super().__init__("planner_node", **kwargs)
        self.add_on_set_parameters_callback(self._check_parameters)
        self.robot = None   # the parameter check needs it; read-only robot_file comes first
        declare_parameters(self, PARAMETERS[:1])
        self.robot = load_robot(resolve_robot_file(self._parameter("robot_file")))
        self.n_tubes = self.robot.n_tubes
        declare_parameters(self, PARAMETERS[1:])
        self._planners: dict[int, Planner] = {}
        self._joint_controls: np.ndarray | None = None
        self._ids = itertools.count(1)
        self._lock = threading.Condition()
        self._pending: PlanJob | None = None
        self._awaiting: tuple[PlanRequest, PlanJob] | None = None   # waits for the first state
        self._state_timer = None
        self._running: PlanJob | None = None
        self._closing = False
        self.solver_ready = threading.Event()   # set once the worker built the default solver

        self._result_pub = self.create_publisher(PlanResultMsg, "plan_result", QOS["plan_result"])
        self._progress_pub = self.create_publisher(PlanProgress, "plan_progress", QOS["plan_progress"])
        self._trajectory_pub = self.create_publisher(JointTrajectory, "planned_trajectory",
                                                     QOS["planned_trajectory"])
        self._marker_pub = self.create_publisher(MarkerArray, "planned_backbone",
                                                 QOS["planned_backbone"])
        self.create_subscription(PoseStamped, "target_pose", self._on_target_pose, QOS["target_pose"])
        self.create_subscription(Path, "target_path", self._on_target_path, QOS["target_path"])
        self.create_subscription(PlanRequest, "plan_request", self._on_plan_request,
                                 QOS["plan_request"])
        self.create_subscription(JointState, "joint_states", self._on_joint_state, QOS["joint_states"])
        self.obstacles = ObstacleInput(self, lambda: self._parameter("frame_id"), markers=True)
        DeferredService(self, ComputePlan, COMPUTE_PLAN_SERVICE, self._on_compute_plan,
                        QOS["compute_plan"])
        self._worker = threading.Thread(target=self._work, name="planner_worker", daemon=True)
        self._worker.start()
        self.get_logger().info(f"planning for {self.robot.name!r} ({self.n_tubes} tubes) in frame "
                               f"{self._parameter('frame_id')!r}")

    # ---- parameters ------------------------------------------------------------------------------

    def _parameter(self, name: str):
        return self.get_parameter(name).value

    def _check_parameters(self, parameters) -> SetParametersResult:
        """Run-time validation of values the descriptors' ranges cannot express."""
        for parameter in parameters:
            reason = check_choice(PARAMETERS, parameter.name, parameter.value)
            if parameter.name == "frame_id" and not parameter.value:
                reason = "frame_id must not be empty"
            if (parameter.name == "reference_controls" and self.robot is not None
                    and parameter.value is not None and len(parameter.value)):
                reason = self._reference_problem(parameter.value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _reference_problem(self, value) -> str | None:
        """Why ``value`` is not a follow-the-leader reference y_FTL of this robot (None if it is)."""
        try:
            check_follow_the_leader(self.robot, check_controls("reference_controls", self.robot, value))
        except ValueError as exc:
            return str(exc)
        return None

    # ---- inputs ----------------------------------------------------------------------------------

    def _on_joint_state(self, msg: JointState) -> None:
        try:
            joints = order_by_name(msg.name, msg.position, self.n_tubes)
            if not np.all(np.isfinite(joints)):
                raise ValueError(f"non-finite positions {joints.tolist()}")
        except ValueError as exc:
            self.get_logger().warning(f"joint_states ignored: {exc}", throttle_duration_sec=5.0)
            return
        self._joint_controls = joints_to_controls(joints, self.n_tubes)
        if self._awaiting is not None:
            self._retry_awaiting()

    def _request_from_parameters(self, header: Header, target_pose) -> PlanRequest:
        """A PlanRequest with the parameters' weights, mode and limits for the tip target
        ``target_pose`` (geometry_msgs/Pose); raises InvalidProblem for a bad orientation."""
        p = self._parameter
        mode = ORIENTATION_MODES[p("orientation_mode")]
        request = PlanRequest(
            header=header, target_position=target_pose.position, orientation_mode=int(mode),
            target_orientation=target_pose.orientation,
            lambda0=p("lambda0"), lambda1=0.0, lambda2=p("lambda2"), lambda3=p("lambda3"),
            lambda_orientation=p("lambda_orientation"),
            volume_measure=int(VOLUME_MEASURES[p("volume_measure")]),
            intervals=p("intervals"), length_unit=p("length_unit"),
            position_tolerance=p("position_tolerance"), time_limit=p("time_limit"))
        if mode == OrientationMode.TANGENT:
            tangent = z_axis("target orientation", target_pose.orientation)
            request.target_tangent = Vector3(x=tangent[0], y=tangent[1], z=tangent[2])
        return request

    def _path_request(self, msg: Path) -> PlanRequest:
        if not msg.poses:
            raise InvalidProblem("target_path: the path is empty (at least one pose is needed)")
        request = self._request_from_parameters(msg.header, msg.poses[-1].pose)
        request.path = msg
        request.path_has_tangents = request.lambda_orientation > 0
        request.lambda1 = self._parameter("lambda1")
        return request

    def _on_target_pose(self, msg: PoseStamped) -> None:
        self._handle("target_pose", lambda: self._request_from_parameters(msg.header, msg.pose))

    def _on_target_path(self, msg: Path) -> None:
        self._handle("target_path", lambda: self._path_request(msg))

    def _on_plan_request(self, msg: PlanRequest) -> None:
        self._handle("plan_request", lambda: msg)

    def _on_compute_plan(self, request, call: PendingCall) -> None:
        """Service: the same path as plan_request; ``call`` is answered with the request's one
        PlanResult (returns at once: the executor never waits for a solve)."""
        self._handle("compute_plan", lambda: request.request, call)

    # ---- requests --------------------------------------------------------------------------------

    def _handle(self, source: str, make_request, call: PendingCall | None = None) -> None:
        """Build a request, then check it (:meth:`_accept`)."""
        received = time.monotonic()
        request_id = f"plan-{next(self._ids)}"
        try:
            request = make_request()
        except InvalidProblem as exc:
            self._reject(self._unsolved_job(request_id, received, call), exc)
            return
        request_id = request.request_id or request_id
        self.get_logger().info(
            f"request {request_id} from {source}: target "
            f"{np.round(position_array(request.target_position), 4).tolist()} m, "
            f"{len(request.path.poses)} path poses")
        self._accept(request, self._unsolved_job(request_id, received, call))

    def _accept(self, request: PlanRequest, unsolved: PlanJob) -> None:
        """Answer INVALID_REQUEST at once, queue the request for the worker, or, if it needs the
        robot's state before the first joint_states (and state_timeout has not passed since its
        reception), keep it until that state arrives."""
        try:
            job = self._job(request, unsolved.request_id, unsolved.received)
        except _AwaitingState:
            self._await_state(request, unsolved)
            return
        except InvalidProblem as exc:
            self._reject(unsolved, exc)
            return
        job.call = unsolved.call
        self._preempt_awaiting(job.request_id)
        self._submit(job)

    def _unsolved_job(self, request_id: str, received: float, call) -> PlanJob:
        """The job of a request before (or without) its validation: what an answer needs."""
        return PlanJob(request_id, None, self._parameter("frame_id"), 0, 0.0, 0.0, received, call)

    def _reject(self, unsolved: PlanJob, exc: InvalidProblem) -> None:
        self._answer(unsolved, PlanResult(PlanStatus.INVALID_REQUEST, str(exc),
                                          request_id=unsolved.request_id))

    # ---- requests that wait for the robot's state ---------------------------------------------------

    def _await_state(self, request: PlanRequest, unsolved: PlanJob) -> None:
        """Keep ``request`` until the first joint_states (one at a time: a newer request replaces
        it, answered PREEMPTED); retried on every joint state and every STATE_POLL_PERIOD."""
        self._preempt_awaiting(unsolved.request_id)
        self._awaiting = (request, unsolved)
        self.get_logger().info(f"request {unsolved.request_id}: waiting up to "
                               f"{self._parameter('state_timeout'):g} s for the first joint_states")
        if self._state_timer is None:
            self._state_timer = self.create_timer(STATE_POLL_PERIOD, self._retry_awaiting)

    def _preempt_awaiting(self, request_id: str) -> None:
        if self._awaiting is not None:
            replaced, self._awaiting = self._awaiting[1], None
            self._answer(replaced, PlanResult(
                PlanStatus.PREEMPTED, f"preempted by {request_id} while waiting for the first "
                "joint_states", request_id=replaced.request_id))

    def _retry_awaiting(self) -> None:
        """Check the waiting request again: planned once a state is there, rejected once
        state_timeout has passed; the poll timer goes when nothing waits."""
        if self._awaiting is not None:
            request, unsolved = self._awaiting
            waited = time.monotonic() - unsolved.received
            if self._joint_controls is not None or waited >= self._parameter("state_timeout"):
                self._awaiting = None
                self._accept(request, unsolved)
        if self._awaiting is None and self._state_timer is not None:
            self.destroy_timer(self._state_timer)
            self._state_timer = None

    def _job(self, request: PlanRequest, request_id: str, received: float) -> PlanJob:
        """The validated job of a request; raises InvalidProblem with the reason."""
        frame = self._parameter("frame_id")
        if not request.header.frame_id:
            self.get_logger().warning(f"a request with an empty frame_id is taken in the planner's "
                                      f"frame {frame!r}", once=True)
        elif request.header.frame_id != frame:
            raise InvalidProblem(f"frame {request.header.frame_id!r}: targets must be given in the "
                                 f"planner's frame {frame!r}")
        if request.path.poses and request.path.header.frame_id not in ("", frame):
            raise InvalidProblem(f"path frame {request.path.header.frame_id!r} is not {frame!r}")
        _check_request_fields(request, frame)
        if len(request.initial_controls) == 0 and self._joint_controls is None:
            timeout = self._parameter("state_timeout")
            if time.monotonic() - received < timeout:
                raise _AwaitingState()
            raise InvalidProblem(f"no initial condition: no joint_states within state_timeout = "
                                 f"{timeout:g} s and the request gives no initial_controls")
        problem = problem_from_request(
            request, request_id, initial_controls=self._joint_controls,
            reference_controls=array_parameter(self, "reference_controls") or None,
            position_tolerance=self._parameter("position_tolerance"),
            length_unit=self._parameter("length_unit"),
            terminal_mode=TERMINAL_MODES[self._parameter("terminal_mode")],
            orientation_tolerance=self._parameter("orientation_tolerance"),
            distance_smoothing=self._parameter("distance_smoothing"),
            obstacles=self.obstacles.current(), clearance=self._parameter("clearance"))
        intervals = int(request.intervals) or self._parameter("intervals")
        problem = validate_problem(problem, self.robot, intervals)
        time_limit = request.time_limit or self._parameter("time_limit")
        return PlanJob(request_id, problem, frame, intervals, time_limit,
                       self._parameter("trajectory_duration"), received)

    def _submit(self, job: PlanJob) -> None:
        """Queue ``job``; a queued job is answered PREEMPTED, a running one is asked to stop."""
        with self._lock:
            dropped, self._pending = self._pending, job
            if self._running is not None:
                self._running.preempted_by = job.request_id
            self._lock.notify()
        if dropped is not None:
            self._answer(dropped, PlanResult(PlanStatus.PREEMPTED, f"preempted by {job.request_id} "
                                             "before its solve started", request_id=dropped.request_id))

    # ---- solving (worker thread) -----------------------------------------------------------------

    def _work(self) -> None:
        self._prebuild()
        while True:
            with self._lock:
                while self._pending is None and not self._closing:
                    self._lock.wait()
                if self._closing:
                    return
                job, self._pending = self._pending, None
                self._running = job
            result = self._solve(job)
            with self._lock:
                self._running = None
            self._answer(job, result)

    def _prebuild(self) -> None:
        """Build the solver of the default configuration (parameters intervals, volume_measure)
        so that the first request does not pay for it; requests wait in the queue meanwhile."""
        intervals = self._parameter("intervals")
        measure = VOLUME_MEASURES[self._parameter("volume_measure")]
        start = time.monotonic()
        try:
            self._planner(intervals).built_nlp(PlanProblem(
                np.zeros(2 * self.n_tubes), np.zeros(3), volume_measure=measure,
                terminal_mode=TERMINAL_MODES[self._parameter("terminal_mode")]))
        except Exception as exc:  # noqa: BLE001 -- a request then builds (and reports) it
            self.get_logger().error(f"building the default solver failed: {exc!r}")
        else:
            self.get_logger().info(f"solver ready (m = {intervals}, {measure.name.lower()}) in "
                                   f"{time.monotonic() - start:.2f} s")
        finally:
            self.solver_ready.set()

    def _planner(self, intervals: int) -> Planner:
        """The Planner of m = ``intervals`` (worker thread only). The cache keeps the default m's
        planner (parameter intervals, prebuilt) and the last one used: each holds NLPs of tens of
        MB, and m may be anything up to MAX_INTERVALS."""
        planner = self._planners.get(intervals)
        if planner is None:
            planner = Planner(self.robot, intervals=intervals, share_builds=True)
        keep = {self._parameter("intervals"), intervals}
        self._planners = {m: p for m, p in self._planners.items() if m in keep}
        self._planners[intervals] = planner
        return planner

    def _solve(self, job: PlanJob) -> PlanResult:
        def on_iteration(progress):
            if self._closing or not self.context.ok():
                return PlanStatus.CANCELLED
            self._progress_pub.publish(progress_message(job.request_id, progress))
            return PlanStatus.PREEMPTED if job.preempted_by else None

        try:
            result = self._planner(job.intervals).solve(job.problem, callback=on_iteration,
                                                        time_limit=job.time_limit)
        except Exception as exc:  # noqa: BLE001 -- a planner bug must not kill the worker
            self.get_logger().error(f"request {job.request_id}: planner raised {exc!r}")
            return PlanResult(PlanStatus.SOLVER_ERROR, f"planner raised {exc!r}",
                              request_id=job.request_id)
        if result.status == PlanStatus.PREEMPTED:
            result.message = f"preempted by {job.preempted_by}"
        if result.status == PlanStatus.CANCELLED:
            result.message = "cancelled: the planner is shutting down"
        return result

    # ---- outputs ---------------------------------------------------------------------------------

    def _answer(self, job: PlanJob, result: PlanResult) -> None:
        """Publish the one PlanResult of ``job`` (after its trajectory and markers, if a plan)."""
        with self._lock:
            if job.answered or not self.context.ok():
                return
            job.answered = True
        header = Header(stamp=self.get_clock().now().to_msg(), frame_id=job.frame_id)
        message = result_message(result, header, self.n_tubes)
        self.get_logger().info(f"request {job.request_id}: {_summary(message)}")
        if result.status.has_plan:
            self._trajectory_pub.publish(trajectory_message(result, header, self.n_tubes, job.duration))
            self._marker_pub.publish(plan_markers(header, result.backbones, self.n_tubes,
                                                  job.problem.target_position,
                                                  job.problem.path_positions))
        self._result_pub.publish(message)
        self.get_logger().info(f"request {job.request_id}: published result"
                               f"{' and trajectory' if result.status.has_plan else ''} "
                               f"{time.monotonic() - job.received:.3f} s after reception")
        if job.call is not None:
            job.call.respond(ComputePlan.Response(result=message))

    def _cancel(self, job: PlanJob, reason: str) -> None:
        self._answer(job, PlanResult(PlanStatus.CANCELLED, reason, request_id=job.request_id))

    def destroy_node(self):
        """Answer every request before the node goes: the queued one CANCELLED at once, the running
        one CANCELLED by the worker when its solve stops at its next iteration (or here, if the
        solver does not stop within WORKER_STOP_TIMEOUT); then wait until the results are
        acknowledged (at most RESULT_DELIVERY_TIMEOUT) and destroy. Call it after the executor has
        stopped (run_node does), while the context is valid."""
        with self._lock:
            self._closing = True
            queued, self._pending = self._pending, None
            running = self._running
            self._lock.notify()
        if queued is not None:
            self._cancel(queued, "cancelled before its solve started: the planner is shutting down")
        if self._awaiting is not None:
            self._cancel(self._awaiting[1], "cancelled while waiting for the first joint_states: "
                         "the planner is shutting down")
        if running is not None:
            self.get_logger().info(f"shutting down: cancelling the solve of {running.request_id}")
        self._worker.join(timeout=WORKER_STOP_TIMEOUT)
        if running is not None:
            self._cancel(running, "cancelled: the planner shut down before its solve stopped")
        self._result_pub.wait_for_all_acked(Duration(seconds=RESULT_DELIVERY_TIMEOUT))
        super().destroy_node()


class _AwaitingState(Exception):
    """The request needs the robot's state, none has arrived yet, and state_timeout has not
    passed since its reception (planner_node keeps it)."""


def _check_request_fields(request: PlanRequest, frame: str) -> None:
    """The checks of a PlanRequest that need no node state beyond ``frame``: every path pose in
    ``frame`` (or without one), the PARAMETER_FIELDS in their parameters' ranges; raises
    InvalidProblem naming the field."""
    for index, stamped in enumerate(request.path.poses):
        if stamped.header.frame_id not in ("", frame):
            raise InvalidProblem(f"path pose {index}: frame {stamped.header.frame_id!r} is not "
                                 f"{frame!r}")
    for name in PARAMETER_FIELDS:
        value = getattr(request, name)
        reason = value and check_range(PARAMETERS, name, value)
        if reason:
            raise InvalidProblem(f"{reason} (0: the planner's parameter)")


def _summary(message: PlanResultMsg) -> str:
    """One log line of a PlanResult: status, and the solve's numbers if it ran."""
    status = PlanStatus(message.status).name
    if message.iterations == 0:
        return f"{status}: {message.message}"
    return (f"{status} (J = {message.objective:.6g}, tip error "
            f"{1e3 * message.tip_position_error:.3f} mm, {message.iterations} iterations, solve "
            f"{message.solve_time:.3f} s): {message.message}")


def main(args=None) -> int:
    usage = usage_text("planner_node", __doc__.split("\n\n")[0], PARAMETERS, INTERFACES)
    return run_node(PlannerNode, usage, args)
