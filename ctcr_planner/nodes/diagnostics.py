"""``/diagnostics`` (diagnostic_msgs/DiagnosticArray) of the nodes, as ROS's diagnostic_updater
publishes it (that package has no PyPI wheel): every DIAGNOSTICS_PERIOD (1 s) one
DiagnosticStatus per node, named ``<node name>: <task>``, with a hardware_id, a level and
key/value pairs; an aggregator or rqt_robot_monitor shows them.

Levels follow the diagnostics conventions: OK, WARN (degraded: the node works, something needs
a look), ERROR (the node's function failed), STALE (the values are not current: the node is not
serving). Each node's level rules are its status function's docstring:
:class:`PlannerDiagnostics`, :class:`SimDiagnostics`, :func:`recorder_status`.
"""

from __future__ import annotations

from collections.abc import Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from ctcr_planner.msg import ExecutionStatus
from ctcr_planner.msg import PlanResult as PlanResultMsg

from .topics import QOS

DIAGNOSTICS_TOPIC = "/diagnostics"
DIAGNOSTICS_PERIOD = 1.0   # s, diagnostic_updater's default
OK, WARN, ERROR, STALE = (DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR,
                          DiagnosticStatus.STALE)

Status = tuple[bytes, str, dict[str, object]]   # level, message, values


class Diagnostics:
    """Publishes ``status()`` of ``node`` as its one DiagnosticStatus (task ``task``) on
    /diagnostics every DIAGNOSTICS_PERIOD, and on :meth:`publish`."""

    def __init__(self, node: Node, task: str, hardware_id: str, status: Callable[[], Status]):
        self._node, self._status = node, status
        self._name = f"{node.get_name()}: {task}"
        self._hardware_id = hardware_id
        self._publisher = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                                QOS["diagnostics"])
        self._timer = node.create_timer(DIAGNOSTICS_PERIOD, self.publish)

    def publish(self) -> None:
        level, message, values = self._status()
        status = DiagnosticStatus(level=level, name=self._name, message=message,
                                  hardware_id=self._hardware_id,
                                  values=[KeyValue(key=k, value=_text(v)) for k, v in values.items()])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self._node.get_clock().now().to_msg()
        self._publisher.publish(array)

    def destroy(self) -> None:
        self._node.destroy_timer(self._timer)
        self._node.destroy_publisher(self._publisher)


def _text(value) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


SOLVED_WARNINGS = {PlanResultMsg.STATUS_UNREACHABLE: "target unreachable",
                   PlanResultMsg.STATUS_TIME_LIMIT: "time limit hit",
                   PlanResultMsg.STATUS_UNSTABLE: "plan would snap"}
NOT_SOLVED = (PlanResultMsg.STATUS_INVALID_REQUEST, PlanResultMsg.STATUS_PREEMPTED,
              PlanResultMsg.STATUS_CANCELLED)


class PlannerDiagnostics:
    """The planner's status from its answers (:meth:`record`, any thread).

    Level: ERROR if the last solve ended SOLVER_ERROR or the default solver could not be built;
    WARN while the default solver is being built, or if the last solve was UNREACHABLE,
    TIME_LIMIT or UNSTABLE; STALE while the node is not active (lifecycle: requests refused);
    otherwise OK. Rejected (INVALID_REQUEST), preempted and cancelled requests are counted but
    do not set the level: they say nothing of the solver."""

    def __init__(self):
        self.solver = "building"          # building | ready | failed
        self.counts = {"requests": 0, "succeeded": 0, "rejected": 0, "solver errors": 0}
        self.solve_times: list[float] = []
        self.last: PlanResultMsg | None = None       # last answer
        self.last_solved: PlanResultMsg | None = None   # last answer that a solve produced

    def record(self, message: PlanResultMsg) -> None:
        self.counts["requests"] += 1
        self.counts["succeeded"] += message.status == PlanResultMsg.STATUS_SUCCEEDED
        self.counts["rejected"] += message.status == PlanResultMsg.STATUS_INVALID_REQUEST
        self.counts["solver errors"] += message.status == PlanResultMsg.STATUS_SOLVER_ERROR
        self.last = message
        if message.status == PlanResultMsg.STATUS_SUCCEEDED:
            self.solver = "ready"   # also after a failed default build: a request built one
        if message.status not in NOT_SOLVED:
            self.last_solved = message
            if message.iterations:
                self.solve_times.append(message.solve_time)

    def status(self, refusal: str | None = None) -> Status:
        """The status now; ``refusal``: why the node refuses requests (None: it serves them)."""
        values: dict[str, object] = {"solver ready": self.solver == "ready", **self.counts}
        if self.last is not None:
            values["last request"] = self.last.request_id
            values["last status"] = _status_name(self.last.status)
            values["last message"] = self.last.message
        if self.solve_times:
            values.update({"solves": len(self.solve_times),
                           "solve time last [s]": self.solve_times[-1],
                           "solve time mean [s]": sum(self.solve_times) / len(self.solve_times),
                           "solve time max [s]": max(self.solve_times)})
        return (*self._level(refusal), values)

    def _level(self, refusal: str | None) -> tuple[bytes, str]:
        last = self.last_solved
        if self.solver == "failed":
            return ERROR, "the default solver could not be built"
        if last is not None and last.status == PlanResultMsg.STATUS_SOLVER_ERROR:
            return ERROR, f"solver error in {last.request_id}: {last.message}"
        if refusal is not None:
            return STALE, refusal
        if self.solver == "building":
            return WARN, "building the default solver"
        if last is not None and last.status in SOLVED_WARNINGS:
            return WARN, f"{SOLVED_WARNINGS[last.status]} in {last.request_id}"
        return OK, "ready" if last is None else f"last plan {_status_name(last.status)}"


def _status_name(status: int) -> str:
    names = {getattr(PlanResultMsg, n): n.removeprefix("STATUS_") for n in dir(PlanResultMsg)
             if n.startswith("STATUS_")}
    return names.get(status, str(status))


class SimDiagnostics:
    """The simulated driver's status from its ExecutionStatus messages (:meth:`observe`).

    Level: WARN if the last trajectory was rejected, aborted or clamped by a joint limit (the
    driver works, the command did not); otherwise OK."""

    def __init__(self):
        self.counts = {"trajectories": 0, "rejected": 0, "clamped": 0, "aborted": 0, "succeeded": 0}
        self.last: ExecutionStatus | None = None
        self._clamped_stamp = None   # trajectory_stamp whose clamp was counted

    def observe(self, status: ExecutionStatus) -> None:
        state, last = status.state, self.last
        if state == ExecutionStatus.STATE_EXECUTING and (
                last is None or last.state != state or last.trajectory_stamp != status.trajectory_stamp):
            self.counts["trajectories"] += 1
        key = {ExecutionStatus.STATE_REJECTED: "rejected", ExecutionStatus.STATE_ABORTED: "aborted",
               ExecutionStatus.STATE_SUCCEEDED: "succeeded"}.get(state)
        if key is not None:
            self.counts[key] += 1
        if status.clamped and status.trajectory_stamp != self._clamped_stamp:
            self._clamped_stamp = status.trajectory_stamp
            self.counts["clamped"] += 1
        self.last = status

    def status(self) -> Status:
        last = self.last
        values: dict[str, object] = dict(self.counts)
        if last is None:
            return OK, "idle", values
        values.update({"state": _state_name(last.state), "last message": last.message,
                       "clamped joints": ", ".join(last.clamped_joints)})
        if last.state == ExecutionStatus.STATE_REJECTED:
            return WARN, f"last trajectory rejected: {last.message}", values
        if last.clamped:
            return WARN, f"joint limits clamped {list(last.clamped_joints)}", values
        if last.state == ExecutionStatus.STATE_ABORTED:
            return WARN, f"last trajectory aborted: {last.message}", values
        return OK, _state_name(last.state).lower(), values


def _state_name(state: int) -> str:
    names = {getattr(ExecutionStatus, n): n.removeprefix("STATE_") for n in dir(ExecutionStatus)
             if n.startswith("STATE_")}
    return names.get(state, str(state))


def recorder_status(written: int, dropped: int, skipped: list[str], topics: int) -> Status:
    """The recorder's status. Level: ERROR if messages could not be written (the bag misses
    them); WARN if topics are skipped (not recorded: no single type, or no definition); OK."""
    values = {"messages written": written, "messages dropped": dropped, "topics recorded": topics,
              "topics skipped": ", ".join(skipped)}
    if dropped:
        return ERROR, f"{dropped} messages could not be written", values
    if skipped:
        return WARN, f"not recording {', '.join(skipped)}", values
    return OK, f"recording {topics} topics", values
