"""planner_node: plans concentric tube robot motions by optimal control (ctcr_planner.ocp).

Requests come from ``target_pose`` (PoseStamped: tip target; with orientation_mode 'tangent' its
z axis is the tip-tangent target, with 'full' its orientation), ``target_path`` (nav_msgs/Path:
the tip path over pseudo-time, last pose = final target; tangents below),
``plan_request`` (PlanRequest, full control), the ``compute_plan`` service (ComputePlan, the
same planner answered synchronously) and the ``plan`` action (Plan: feedback per iteration,
cancel; :mod:`.plan_action`). Topic requests take weights, mode, m and limits from the
parameters; lambda1 (path tracking) applies to target_path requests only. The initial condition
of every plan is the latest ``joint_states`` (joint convention of ctcr_planner.model.joints), if
at most state_max_age old, unless a PlanRequest gives initial_controls; a request without either
waits for a joint state up to state_timeout, then is INVALID_REQUEST. An empty frame_id is the planner's.

For ``target_path`` the poses' z axes are the path tangents n_path(t) of J1's tangent term when
lambda_orientation > 0 (its weight); with lambda_orientation = 0 the path is position only and its
orientations are not read (the last pose's still gives the tangent/full target). A PlanRequest
says it explicitly (``path_has_tangents``); its zero fields (intervals, length_unit,
position_tolerance, time_limit) take the parameters.

Every request gets exactly one ``plan_result`` (a service call also its response, a goal its
result). Checks that need no solver (frames, finite and well-formed fields, fields in their
parameters' ranges, joint state) answer INVALID_REQUEST at once and leave a running solve alone.
Valid requests are solved one at a time in a worker thread; a new valid request, by topic,
service or action, preempts the running or queued one, which is answered PREEMPTED (a running
solve stops at its next iteration, as it does for a goal's cancel). No callback waits for a solve
(:class:`~.deferred_service.DeferredService`, :mod:`.plan_action`), so parameters, joint_states
and invalid requests are served during a solve, with any executor. At shutdown the running and
the queued request are answered CANCELLED. At start-up the worker first builds the solver of the
default configuration (parameters intervals and volume_measure; logged when ready), so the first
plan is fast; earlier requests wait for it. Progress is published on ``plan_progress`` from the
solver's iteration callback. By default (terminal_mode constraint) a target is reached within
position_tolerance (1 mm) and orientation_tolerance (1 deg), or answered UNREACHABLE with a plan
to the nearest reachable tip; y_FTL is derived per request unless the reference_controls parameter
sets one (ctcr_planner.ocp.planner, Reach). Plans (SUCCEEDED and UNREACHABLE, the best reachable
plan) are published as ``planned_trajectory`` and ``planned_backbone`` markers before their
result, all in the frame the request was validated in. The trajectory's point k < m carries the
velocity of the interval [t_k, t_{k+1}] (the plan's y(t) is piecewise linear, eq. 18), the last
point velocity 0: a driver holding each point's velocity until the next (zero-order hold, as
sim_node) passes through every planned y(t_k).

Solvers: :mod:`.planner_queue`; the managed variant: :mod:`.planner_lifecycle_node`.
"""

from __future__ import annotations

import itertools
import time
from functools import partial

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from ctcr_planner.model import load_robot
from ctcr_planner.model.ftl import check_follow_the_leader
from ctcr_planner.msg import PlanProgress, PlanRequest
from ctcr_planner.msg import PlanResult as PlanResultMsg
from ctcr_planner.ocp import InvalidProblem, PlanResult, PlanStatus
from ctcr_planner.ocp.problem import check_controls, validate_problem
from ctcr_planner.srv import ComputePlan

from .common import (array_parameter, check_choice, declare_parameters, resolve_robot_file,
                     run_node, usage_text)
from .deferred_service import DeferredService, PendingCall
from .diagnostics import Diagnostics, PlannerDiagnostics
from .plan_action import Caller, PlanActionServer, ServiceCaller
from .obstacles import ObstacleInput, scene_from_message
from .plan_messages import position_array, problem_from_request
from .planner_parameters import (PARAMETERS, TERMINAL_MODES, check_request_fields, path_request,
                                 request_from_parameters, streamed_request)
from .planner_queue import NO_CALLER, SHUTTING_DOWN, PlanJob, PlanQueue
from .robot_state import AwaitingState, RobotStateInput
from .topics import COMPUTE_PLAN_SERVICE, PLAN_ACTION, QOS

WORKER_STOP_TIMEOUT = 30.0       # s: shutdown waits this long for a solve to stop
RESULT_DELIVERY_TIMEOUT = 2.0    # s: and this long for the subscribers to acknowledge the results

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
    ("action", PLAN_ACTION, "ctcr_planner/action/Plan"),
    ("publishes", "/diagnostics", "diagnostic_msgs/DiagnosticArray (1 Hz)"),
)


class PlannerBase(RobotStateInput, PlanQueue):
    """The planner of planner_node and planner_lifecycle_node, mixed into an rclpy Node or
    LifecycleNode: :meth:`_init_planner`, the robot (:meth:`_load_robot`), the parameters, then
    :meth:`_open` creates the interfaces and the worker and :meth:`_close` answers and removes
    them. While ``_refusal`` is set, requests are answered INVALID_REQUEST with it."""

    def _init_planner(self) -> None:
        """State, the parameter check, and robot_file (the other parameters' checks need the
        robot: declare them after :meth:`_load_robot` to check their overrides against it)."""
        self.add_on_set_parameters_callback(self._check_parameters)
        self.robot = None
        declare_parameters(self, PARAMETERS[:1])
        self._init_queue()
        self._init_state()
        self._ids = itertools.count(1)
        self._refusal: str | None = None
        self._removals: list = []   # what removes each interface of _open

    def _load_robot(self) -> None:
        self.robot = load_robot(resolve_robot_file(self._parameter("robot_file")))
        self.n_tubes = self.robot.n_tubes

    def _open(self, prebuild_in_worker: bool = True) -> None:
        """Publishers, subscriptions, the service, the action and the worker thread, which first
        builds the default solver (unless ``prebuild_in_worker`` is False: built here, now)."""
        publisher, subscription = self.create_publisher, self.create_subscription
        self._result_pub = publisher(PlanResultMsg, "plan_result", QOS["plan_result"])
        self._progress_pub = publisher(PlanProgress, "plan_progress", QOS["plan_progress"])
        self._trajectory_pub = publisher(JointTrajectory, "planned_trajectory",
                                         QOS["planned_trajectory"])
        self._marker_pub = publisher(MarkerArray, "planned_backbone", QOS["planned_backbone"])
        subscriptions = [
            subscription(PoseStamped, "target_pose", self._on_target_pose, QOS["target_pose"]),
            subscription(Path, "target_path", self._on_target_path, QOS["target_path"]),
            subscription(PlanRequest, "plan_request", self._on_plan_request, QOS["plan_request"]),
            subscription(JointState, "joint_states", self._on_joint_state, QOS["joint_states"])]
        service = DeferredService(self, ComputePlan, COMPUTE_PLAN_SERVICE, self._on_compute_plan,
                                  QOS["compute_plan"]).service
        action = PlanActionServer(self, self._submit_goal, self._cancel_goal, lambda: self._refusal)
        self.obstacles = ObstacleInput(self, lambda: self._parameter("frame_id"), markers=True)
        self.diagnostics = PlannerDiagnostics()
        diagnostics = Diagnostics(self, "planner", self.robot.name,
                                  lambda: self.diagnostics.status(self._refusal))
        self._removals = [
            *(partial(self.destroy_publisher, p) for p in (
                self._result_pub, self._progress_pub, self._trajectory_pub, self._marker_pub)),
            *(partial(self.destroy_subscription, s) for s in subscriptions),
            partial(self.destroy_service, service), action.destroy, diagnostics.destroy,
            self.obstacles.destroy]
        if not prebuild_in_worker:
            self._prebuild()
        self._start_worker(prebuild_in_worker)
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

    def _on_target_pose(self, msg: PoseStamped) -> None:
        streaming = self._parameter("streaming")
        make = streamed_request if streaming else request_from_parameters
        self._handle("target_pose", lambda: make(self._parameter, msg.header, msg.pose),
                     streaming=streaming)

    def _on_target_path(self, msg: Path) -> None:
        self._handle("target_path", lambda: path_request(self._parameter, msg))

    def _on_plan_request(self, msg: PlanRequest) -> None:
        self._handle("plan_request", lambda: msg)

    def _on_compute_plan(self, request, call: PendingCall) -> None:
        """Service: the same path as plan_request; ``call`` is answered with the request's one
        PlanResult (returns at once: the executor never waits for a solve)."""
        self._handle("compute_plan", lambda: request.request, ServiceCaller(call))

    def _submit_goal(self, request: PlanRequest, caller: Caller) -> None:
        self._handle("plan action", lambda: request, caller)

    def _cancel_goal(self, caller: Caller) -> None:
        self._stop_requests("the client cancelled the goal", caller)

    # ---- requests --------------------------------------------------------------------------------

    def _handle(self, source: str, make_request, caller: Caller = NO_CALLER,
                streaming: bool = False) -> None:
        """Build a request, then check it (:meth:`_accept`); refused while ``_refusal`` is set.
        ``streaming``: a streamed target (:mod:`.planner_queue`, Streaming)."""
        received = time.monotonic()
        unsolved = self._unsolved_job(f"plan-{next(self._ids)}", received, caller)
        unsolved.streaming = streaming
        try:
            request = make_request()
            unsolved.request_id = request.request_id or unsolved.request_id
            if self._refusal is not None:
                raise InvalidProblem(f"refused: {self._refusal}")
        except InvalidProblem as exc:
            self._reject(unsolved, exc)
            return
        (self.get_logger().debug if streaming else self.get_logger().info)(
            f"request {unsolved.request_id} from {source}: target "
            f"{np.round(position_array(request.target_position), 4).tolist()} m, "
            f"{len(request.path.poses)} path poses")
        self._accept(request, unsolved)

    def _accept(self, request: PlanRequest, unsolved: PlanJob) -> None:
        """Answer INVALID_REQUEST at once, queue the request for the worker, or, if it needs the
        robot's state before the first joint_states (and state_timeout has not passed since its
        reception), keep it until that state arrives."""
        try:
            job = self._job(request, unsolved.request_id, unsolved.received)
        except AwaitingState:
            self._await_state(request, unsolved)
            return
        except InvalidProblem as exc:
            self._reject(unsolved, exc)
            return
        job.caller, job.streaming = unsolved.caller, unsolved.streaming
        self._preempt_awaiting(job.request_id)
        self._submit(job)

    def _unsolved_job(self, request_id: str, received: float, caller: Caller) -> PlanJob:
        """The job of a request before (or without) its validation: what an answer needs."""
        return PlanJob(request_id, None, self._parameter("frame_id"), 0, 0.0, 0.0, received, caller)

    def _reject(self, unsolved: PlanJob, exc: InvalidProblem) -> None:
        self._answer(unsolved, PlanResult(PlanStatus.INVALID_REQUEST, str(exc),
                                          request_id=unsolved.request_id))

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
        check_request_fields(request, frame)
        state = self._current_state()
        if len(request.initial_controls) == 0 and state is None:
            timeout = self._parameter("state_timeout")
            if time.monotonic() - received < timeout:
                raise AwaitingState()
            raise InvalidProblem(f"no initial condition: no joint_states within state_timeout = "
                                 f"{timeout:g} s and the request gives no initial_controls")
        problem = problem_from_request(
            request, request_id, initial_controls=state,
            reference_controls=array_parameter(self, "reference_controls") or None,
            position_tolerance=self._parameter("position_tolerance"),
            length_unit=self._parameter("length_unit"),
            terminal_mode=TERMINAL_MODES[self._parameter("terminal_mode")],
            orientation_tolerance=self._parameter("orientation_tolerance"),
            distance_smoothing=self._parameter("distance_smoothing"),
            obstacles=(scene_from_message(request.obstacles, frame)
                       if request.use_request_obstacles else self.obstacles.current()),
            clearance=self._parameter("clearance"))
        intervals = int(request.intervals) or self._parameter("intervals")
        problem = validate_problem(problem, self.robot, intervals)
        time_limit = request.time_limit or self._parameter("time_limit")
        return PlanJob(request_id, problem, frame, intervals, time_limit,
                       self._parameter("trajectory_duration"), received)

    def _stop_requests(self, reason: str, caller: Caller | None = None) -> PlanJob | None:
        """Answer the queued request and the one waiting for the first state CANCELLED
        (``reason``) and ask the running solve to stop at its next iteration; only ``caller``'s
        requests if given. Returns the running job that was asked to stop."""
        def stopped(job: PlanJob | None) -> bool:
            return job is not None and (caller is None or job.caller is caller)

        queued, running = self._take_jobs(stopped, reason)
        awaiting = self._awaiting[1] if self._awaiting and stopped(self._awaiting[1]) else None
        if awaiting is not None:
            self._awaiting = None
        for job, when in ((queued, "before its solve started"),
                          (awaiting, "while waiting for the first joint_states")):
            if job is not None:
                self._cancel(job, f"cancelled {when}: {reason}")
        return running

    def _close(self, reason: str) -> None:
        """Answer every request CANCELLED (``reason``): the waiting ones at once, the running one
        by the worker when its solve stops at its next iteration (or here, if the solver does not
        stop within WORKER_STOP_TIMEOUT); wait until the results are acknowledged (at most
        RESULT_DELIVERY_TIMEOUT); then remove the interfaces. While the context is valid."""
        running = self._stop_requests(reason)
        if running is not None:
            self.get_logger().info(f"{reason}: cancelling the solve of {running.request_id}")
        self._stop_worker(WORKER_STOP_TIMEOUT)
        if running is not None:
            self._cancel(running, f"cancelled: {reason} before its solve stopped")
        self._result_pub.wait_for_all_acked(Duration(seconds=RESULT_DELIVERY_TIMEOUT))
        self._retry_awaiting()   # removes the poll timer
        for remove in self._removals:
            remove()
        self._removals = []


class PlannerNode(PlannerBase, Node):
    """The planner node; see the module docstring. ``**kwargs`` go to rclpy's Node."""

    def __init__(self, **kwargs):
        Node.__init__(self, "planner_node", **kwargs)
        self._init_planner()
        self._load_robot()
        declare_parameters(self, PARAMETERS[1:])
        self._open()

    def destroy_node(self):
        """Answer every request (:meth:`_close`), then destroy the node. Call it after the executor
        has stopped (run_node does), while the context is valid."""
        self._close(SHUTTING_DOWN)
        super().destroy_node()


def main(args=None) -> int:
    usage = usage_text("planner_node", __doc__.split("\n\n")[0], PARAMETERS, INTERFACES)
    return run_node(PlannerNode, usage, args)
