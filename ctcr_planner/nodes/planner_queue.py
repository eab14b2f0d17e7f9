"""The planner's one request queue and its worker thread (a mixin of planner_node's node).

Valid requests of every kind (topics, service, action) are :class:`PlanJob` s in one queue of
length one: a new job replaces the queued one (answered PREEMPTED) and asks the running solve to
stop at its next solver iteration (the iteration callback returns the job's ``stop`` status). The
worker solves one job at a time and answers it: its trajectory and markers, then its one
PlanResult, then its :class:`~.plan_action.Caller` (service response, action result).

Solvers are cached per m: the default m's (parameter intervals) and the last one used, at most.
Their model and transcriptions come from the process-wide caches (``Planner(share_builds=True)``):
a planner node started next to another of the same robot in one process (composed, or the
in-process tests) builds only its IPOPT instances. Memory: a transcription takes 10-55 MB (m up
to 200); the cached planners hold at most 4 and the process-wide cache keeps the last 4.
"""

from __future__ import annotations

import dataclasses
import itertools
import threading
import time
from dataclasses import dataclass

import numpy as np
from std_msgs.msg import Header

from ctcr_planner.ocp import (Planner, PlannerOptions, PlanProblem, PlanResult, PlanStatus,
                              TerminalMode)

from .execution import NS, ns_stamp, stamp_ns, trajectory_profile
from .markers import plan_markers
from .plan_action import Caller
from .plan_messages import progress_message, result_message, result_summary, trajectory_message
from .planner_parameters import TERMINAL_MODES, VOLUME_MEASURES

SHUTTING_DOWN = "the planner is shutting down"
NO_CALLER = Caller()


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
    caller: Caller = NO_CALLER                  # who waits for it besides plan_result
    stop: tuple[PlanStatus, str] | None = None  # set (under the node's lock) to stop its solve
    answered: bool = False
    streaming: bool = False                     # a streamed target (module docstring)
    trajectory_start: int | None = None         # [ns] a streamed trajectory's header.stamp


class PlanQueue:
    """The queue and the worker of a planner node (mixed into it: it uses the node's parameters,
    logger, context and the publishers ``_result_pub``, ``_progress_pub``, ``_trajectory_pub``,
    ``_marker_pub``)."""

    def _init_queue(self) -> None:
        self._planners: dict[int, Planner] = {}
        self._lock = threading.Condition()
        self._pending: PlanJob | None = None
        self._running: PlanJob | None = None
        self._closing = False
        self.solver_ready = threading.Event()   # set once the default solver was built
        self._streamed_plan: PlanResult | None = None   # the warm start of the next streamed job

    def _submit(self, job: PlanJob) -> None:
        """Queue ``job``; a queued job is answered PREEMPTED, a running one is asked to stop."""
        with self._lock:
            dropped, self._pending = self._pending, job
            running = self._running
            if (running is not None and running.stop is None
                    and not (job.streaming and running.streaming)):
                running.stop = (PlanStatus.PREEMPTED, f"preempted by {job.request_id}")
            self._lock.notify()
        if dropped is not None:
            self._answer(dropped, PlanResult(PlanStatus.PREEMPTED, f"preempted by {job.request_id} "
                                             "before its solve started", request_id=dropped.request_id))

    def _take_jobs(self, stopped, reason: str) -> tuple[PlanJob | None, PlanJob | None]:
        """The queued job (taken out of the queue) and the running one (asked to stop, CANCELLED
        with ``reason``), each None unless ``stopped(job)``."""
        with self._lock:
            queued = self._pending if stopped(self._pending) else None
            if queued is not None:
                self._pending = None
            running = self._running if stopped(self._running) else None
            if running is not None:
                running.stop = (PlanStatus.CANCELLED, f"cancelled: {reason}")
        return queued, running

    def _start_worker(self, prebuild: bool) -> None:
        self._closing = False
        self._worker = threading.Thread(target=self._work, args=(prebuild,),
                                        name="planner_worker", daemon=True)
        self._worker.start()

    def _stop_worker(self, timeout: float) -> None:
        """End the worker once its job (if any) is answered, waiting at most ``timeout`` s."""
        with self._lock:
            self._closing = True
            self._lock.notify()
        self._worker.join(timeout=timeout)

    # ---- solving (worker thread) -----------------------------------------------------------------

    def _work(self, prebuild: bool) -> None:
        if prebuild:
            self._prebuild()
        while True:
            with self._lock:
                while self._pending is None and not self._closing:
                    self._lock.wait()
                if self._closing:
                    return
                job, self._pending = self._pending, None
                self._running = job
            job.caller.started()
            result = self._solve(job)
            with self._lock:
                self._running = None
            self._answer(job, result)

    def _prebuild(self) -> bool:
        """Build the solvers of the default configuration (parameters intervals, volume_measure,
        terminal_mode; with streaming also streaming_intervals) so that the first request does
        not pay for it; requests wait in the queue meanwhile. With compiled_nlp and reach mode
        also the penalty-mode NLP of reach mode's last fallback (``reach.best_reachable``):
        compiled on first use, it would stop a request for a compile of 5-90 s. False (logged) if
        it failed: a request then builds and reports it."""
        measure = VOLUME_MEASURES[self._parameter("volume_measure")]
        modes = [TERMINAL_MODES[self._parameter("terminal_mode")]]
        if self._parameter("compiled_nlp") and modes[0] == TerminalMode.CONSTRAINT:
            modes.append(TerminalMode.PENALTY)
        start = time.monotonic()
        try:
            for intervals, mode in itertools.product(sorted(self._default_intervals()), modes):
                built = self._planner(intervals).built_nlp(PlanProblem(
                    np.zeros(2 * self.n_tubes), np.zeros(3), volume_measure=measure,
                    terminal_mode=mode))
        except Exception as exc:  # noqa: BLE001 -- a request then builds (and reports) it
            self.get_logger().error(f"building the default solver failed: {exc!r}")
            self.diagnostics.solver = "failed"
            return False
        else:
            self.diagnostics.solver = "ready"
            self.get_logger().info(f"solver ready (m = {sorted(self._default_intervals())}, "
                                   f"{measure.name.lower()}, {_evaluation(built.ocp.evaluation)}) "
                                   f"in {time.monotonic() - start:.2f} s")
            return True
        finally:
            self.solver_ready.set()

    def _default_intervals(self) -> set[int]:
        """The m of the prebuilt, always cached solvers: intervals (and streaming_intervals)."""
        streaming = {self._parameter("streaming_intervals")} if self._parameter("streaming") else set()
        return {self._parameter("intervals")} | streaming

    def _planner(self, intervals: int) -> Planner:
        """The Planner of m = ``intervals`` (worker thread only). The cache keeps the default m's
        planners (:meth:`_default_intervals`, prebuilt) and the last one used: each holds NLPs of
        tens of MB, and m may be anything up to MAX_INTERVALS."""
        planner = self._planners.get(intervals)
        if planner is None:
            options = PlannerOptions(compiled=None if self._parameter("compiled_nlp") else False)
            planner = Planner(self.robot, intervals=intervals, options=options, share_builds=True)
        keep = self._default_intervals() | {intervals}
        self._planners = {m: p for m, p in self._planners.items() if m in keep}
        self._planners[intervals] = planner
        return planner

    def _solve(self, job: PlanJob) -> PlanResult:
        def on_iteration(progress):
            if not self.context.ok():
                return PlanStatus.CANCELLED
            message = progress_message(job.request_id, progress)
            self._progress_pub.publish(message)
            job.caller.progress(message)
            return job.stop[0] if job.stop else None

        try:
            warm = {"warm_start": self._stream(job)} if job.streaming else {}
            result = self._planner(job.intervals).solve(job.problem, callback=on_iteration,
                                                        time_limit=job.time_limit, **warm)
        except Exception as exc:  # noqa: BLE001 -- a planner bug must not kill the worker
            self.get_logger().error(f"request {job.request_id}: planner raised {exc!r}")
            return PlanResult(PlanStatus.SOLVER_ERROR, f"planner raised {exc!r}",
                              request_id=job.request_id)
        if job.streaming and result.status.has_plan:
            self._streamed_plan = result
        if job.stop is not None and result.status == job.stop[0]:
            result.message = job.stop[1]
        elif result.status == PlanStatus.CANCELLED:
            result.message = f"cancelled: {SHUTTING_DOWN}"
        return result

    def _stream(self, job: PlanJob) -> PlanResult | None:
        """A streamed job starts where the robot will be streaming_lookahead from now, when its
        trajectory takes over (its header.stamp); its warm start is the previous streamed plan,
        if of the same NLP (none among obstacles, whose rows differ from solve to solve)."""
        start = (self.get_clock().now().nanoseconds
                 + round(NS * self._parameter("streaming_lookahead")))
        job.trajectory_start = start
        job.problem = dataclasses.replace(job.problem,
                                          initial_controls=self._predicted_controls(start))
        previous = self._streamed_plan
        if previous is None or previous.solver_state is None or job.problem.obstacles:
            return None
        built = self._planner(job.intervals).built_nlp(job.problem)
        return previous if previous.solver_state.key == built.key else None

    # ---- outputs (any thread) ---------------------------------------------------------------------------------

    def _answer(self, job: PlanJob, result: PlanResult) -> None:
        """Publish the one PlanResult of ``job`` (after its trajectory and markers, if a plan)."""
        with self._lock:
            if job.answered or not self.context.ok():
                return
            job.answered = True
        header = Header(stamp=self.get_clock().now().to_msg(), frame_id=job.frame_id)
        message = result_message(result, header, self.n_tubes)
        self.get_logger().info(f"request {job.request_id}: {result_summary(message)}")
        if result.status.has_plan:
            now = stamp_ns(header.stamp)
            start = job.trajectory_start or now   # streamed: the future start (_stream)
            trajectory = trajectory_message(result, Header(stamp=ns_stamp(start),
                                                           frame_id=job.frame_id),
                                            self.n_tubes, job.duration)
            self._trajectory_pub.publish(trajectory)
            self.commanded.add(max(start, now), trajectory_profile(trajectory))
            self._marker_pub.publish(plan_markers(header, result.backbones, self.n_tubes,
                                                  job.problem.target_position,
                                                  job.problem.path_positions))
        self._result_pub.publish(message)
        self.diagnostics.record(message)
        self.get_logger().info(f"request {job.request_id}: published result"
                               f"{' and trajectory' if result.status.has_plan else ''} "
                               f"{time.monotonic() - job.received:.3f} s after reception")
        job.caller.answer(message)

    def _cancel(self, job: PlanJob, reason: str) -> None:
        self._answer(job, PlanResult(PlanStatus.CANCELLED, reason, request_id=job.request_id))


def _evaluation(evaluation) -> str:
    """How the NLP's node blocks are evaluated, for the log (compiled_nlp)."""
    if not evaluation.compiled:
        return f"NLP in CasADi's VM: {evaluation.detail}"
    return "NLP compiled" + (" (cache hit)" if evaluation.cache_hit
                             else f" in {evaluation.compile_seconds:.1f} s")
