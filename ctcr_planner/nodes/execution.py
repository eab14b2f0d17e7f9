"""What a trajectory commands over time: sim_node's executions and planner_node's record of the
trajectories it published (streaming mode, issue 17), on one model of trajectory replacement.

Replacement follows ros2_control's joint_trajectory_controller ("Understanding trajectory
replacement"): a trajectory starts at its ``header.stamp`` (zero: when it arrives); the one
executing goes on until then, and a new one drops the trajectories that would start at or after
its own start. One difference: a trajectory whose stamp has passed when it arrives starts on
arrival and is executed whole (the controller drops its points in the past); sim_node integrates
the commanded velocities from the state it holds, so a dropped part would only offset the end.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from builtin_interfaces.msg import Time
from trajectory_msgs.msg import JointTrajectory

from .plan_messages import stamp_seconds

NS = 1_000_000_000


@dataclass
class VelocityProfile:
    """Joint velocities piecewise constant (zero-order hold): point i's velocity from t_i until
    t_{i+1} (times (P,), velocities (P, 2N)), the first point's also before t_0, the last point's
    at t_{P-1} (where the execution ends); :meth:`displacement` integrates it exactly."""

    times: np.ndarray
    velocities: np.ndarray
    _integral: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        steps = np.diff(self.times)[:, None]
        pieces = self.velocities[:-1] * steps
        self._integral = np.vstack([np.zeros((1, self.velocities.shape[1])), np.cumsum(pieces, 0)])

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def _segment(self, t: float) -> int:
        """Index i of the point whose velocity holds at t (t_i <= t < t_{i+1}; 0 before t_0)."""
        return max(int(np.searchsorted(self.times, t, side="right")) - 1, 0)

    def velocity(self, t: float) -> np.ndarray:
        return self.velocities[self._segment(t)].copy()

    def _antiderivative(self, t: float) -> np.ndarray:
        """int_{t_0}^t v (negative before t_0, where v is the first point's velocity)."""
        if t <= self.times[0]:
            return (t - self.times[0]) * self.velocities[0]
        i = min(self._segment(t), len(self.times) - 1)
        return self._integral[i] + self.velocities[i] * (t - self.times[i])

    def displacement(self, t0: float, t1: float) -> np.ndarray:
        """int_{t0}^{t1} v(t) dt for 0 <= t0 <= t1 <= duration."""
        return self._antiderivative(t1) - self._antiderivative(t0)


@dataclass
class Execution:
    """A trajectory being executed (or waiting for its start): its profile, stamp, first and last
    positions, its start on the sim's clock [ns], trajectory time elapsed [s], clamped joints, the
    tip jumps [m] of the snaps during it, the lowest stability margin of the equilibria followed
    (every continuation step; inf before the first), and its smallest clearance to the obstacles
    so far [m]."""

    profile: VelocityProfile
    stamp: Time
    final_positions: np.ndarray
    start: int = 0
    first_positions: np.ndarray | None = None
    elapsed: float = 0.0
    clamped: set = field(default_factory=set)
    snap_jumps: list = field(default_factory=list)
    lowest_margin: float = math.inf
    min_clearance: float = math.inf

    @property
    def progress(self) -> float:
        return 1.0 if self.profile.duration == 0 else min(self.elapsed / self.profile.duration, 1.0)

    @property
    def snap_summary(self) -> str:
        """'' without snaps, else their number and the largest tip jump."""
        if not self.snap_jumps:
            return ""
        return (f"the robot snapped {len(self.snap_jumps)} time(s), largest tip jump "
                f"{max(self.snap_jumps):.3g} m")


def stamp_ns(stamp: Time) -> int:
    return stamp.sec * NS + stamp.nanosec


def ns_stamp(t: int) -> Time:
    return Time(sec=t // NS, nanosec=t % NS)


def trajectory_profile(msg: JointTrajectory) -> VelocityProfile:
    """The velocity profile of a JointTrajectory whose joints are in the joint convention's order."""
    return VelocityProfile(np.array([stamp_seconds(p.time_from_start) for p in msg.points]),
                           np.array([p.velocities for p in msg.points], float))


class CommandedMotion:
    """The joint velocities that the trajectories command over time, replaced as sim_node replaces
    them (module docstring): :meth:`add` each trajectory with its start [ns], :meth:`displacement`
    integrates the commanded velocity between two clock times (0 outside the trajectories). Times
    asked for must not decrease: a trajectory replaced before the last time asked is dropped."""

    def __init__(self):
        self._entries: list[tuple[int, VelocityProfile]] = []

    def add(self, start: int, profile: VelocityProfile) -> None:
        self._entries = [entry for entry in self._entries if entry[0] < start]
        self._entries.append((start, profile))

    def forget_before(self, t: int) -> None:
        """Drop the trajectories replaced before ``t`` [ns] (no later time asked needs them). The
        list is rebound, never changed in place: :meth:`displacement` may be walking it in
        another thread (planner_node's worker, while joint states arrive on the executor)."""
        entries = self._entries
        first = 0
        while first + 1 < len(entries) and entries[first + 1][0] <= t:
            first += 1
        self._entries = entries[first:]

    def displacement(self, t0: int, t1: int, width: int) -> np.ndarray:
        """int_{t0}^{t1} of the commanded joint velocity (``width`` joints; t0 <= t1, ns)."""
        self.forget_before(t0)
        entries = self._entries   # one list throughout, whatever another thread rebinds
        total = np.zeros(width)
        ends = [start for start, _ in entries[1:]] + [math.inf]
        for (start, profile), end in zip(entries, ends):
            a, b = max(t0, start), min(t1, end)
            if b > a:
                total += profile.displacement(min((a - start) / NS, profile.duration),
                                              min((b - start) / NS, profile.duration))
        return total
