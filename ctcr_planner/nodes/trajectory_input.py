"""Reading and checking a JointTrajectory for sim_node (its ``planned_trajectory`` input).

:func:`parse_trajectory` reads the serialised message (CDR) with numpy when all points have the
same sizes (the planner's and any sane trajectory: 100,000 points in tens of ms, where rclpy's
deserialisation took 2.6 s and stalled joint_states), else deserialises it, and checks it like
:func:`check_trajectory`: joint names, point sizes, finite values, increasing times, each joint's
travel at most MAX_TRAVEL (so that the integrated state stays finite). A refusal is a
:class:`TrajectoryRejected` with the reason.
"""

from __future__ import annotations

import struct
from operator import attrgetter

import numpy as np
from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message
from trajectory_msgs.msg import JointTrajectory

from ctcr_planner.model.joints import joint_names, order_by_name


# [m or rad] the largest travel (integral of |v|) of a joint in one trajectory: beyond it the
# trajectory is rejected, so the integrated state stays finite (1.7e308 rad/s overflowed to NaN).
MAX_TRAVEL = 1e6


class TrajectoryRejected(ValueError):
    """A JointTrajectory the driver refuses to execute (the message is the reason; ``stamp``: its
    header stamp when it could be read)."""

    def __init__(self, reason: str, stamp: Time | None = None):
        super().__init__(reason)
        self.stamp = stamp



def _ordering(names: list[str], n_tubes: int) -> np.ndarray:
    """Column of each robot joint (y order) in a trajectory with joint names ``names``."""
    expected = joint_names(n_tubes)
    unknown = sorted(set(names) - set(expected))
    if unknown:
        raise TrajectoryRejected(f"unknown joint names {unknown} (expected {expected})")
    try:
        return order_by_name(names, range(len(names)), n_tubes).astype(int)
    except ValueError as exc:
        raise TrajectoryRejected(str(exc)) from exc


def _check_sizes(position_sizes: np.ndarray, velocity_sizes: np.ndarray, width: int) -> None:
    """The first point whose positions or velocities are not one per joint name: rejected."""
    for kind, sizes in (("position", position_sizes), ("velocity", velocity_sizes)):
        wrong = np.flatnonzero(sizes != width)
        if wrong.size:
            i = int(wrong[0])
            raise TrajectoryRejected(f"point {i}: {width} joint names but {int(sizes[i])} {kind} "
                                     "values (positions and velocities needed)")


def _check_values(order: np.ndarray, times: np.ndarray, positions: np.ndarray,
                  velocities: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(times, positions, velocities) in the robot's joint order, after the value checks: finite,
    times >= 0 and increasing, and an integration that stays in range (every joint's travel, the
    integral of |v| over the execution, at most MAX_TRAVEL: the state stays finite)."""
    positions, velocities = positions[:, order], velocities[:, order]
    if not (np.all(np.isfinite(positions)) and np.all(np.isfinite(velocities))):
        raise TrajectoryRejected("positions or velocities contain NaN or inf")
    if times[0] < 0:
        raise TrajectoryRejected(f"time_from_start must be >= 0, got {times[0]} s")
    steps = np.diff(times)
    if np.any(steps <= 0):
        i = int(np.flatnonzero(steps <= 0)[0])
        raise TrajectoryRejected("time_from_start must increase strictly, got "
                                 f"{times[i]} s then {times[i + 1]} s at points {i}, {i + 1}")
    with np.errstate(over="ignore", invalid="ignore"):
        # the first point's velocity also holds over [0, t_0]; the last one's at t_{P-1} only
        travel = np.abs(velocities[0]) * times[0] + np.sum(np.abs(velocities[:-1]) * steps[:, None], 0)
    if not np.all(travel <= MAX_TRAVEL):   # also NaN and inf (overflow)
        joint = int(np.argmax(np.where(np.isfinite(travel), travel, np.inf)))
        raise TrajectoryRejected(
            f"the integration leaves the finite range: {joint_names(len(order) // 2)[joint]} would "
            f"travel {travel[joint]:.3g} (at most {MAX_TRAVEL:g} m or rad)")
    return times, positions, velocities


def check_trajectory(msg: JointTrajectory, n_tubes: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(times (P,), positions (P, 2N), velocities (P, 2N)) in the robot's joint order, or
    TrajectoryRejected with the reason. Vectorised: no Python code of this package runs per point
    (100,000 points in well under a second, not 2.9 s)."""
    names = list(msg.joint_names)
    order = _ordering(names, n_tubes)
    points = msg.points
    if not points:
        raise TrajectoryRejected("trajectory has no points")
    count, width = len(points), len(names)
    position_lists = list(map(_POSITIONS, points))
    velocity_lists = list(map(_VELOCITIES, points))
    _check_sizes(np.fromiter(map(len, position_lists), int, count),
                 np.fromiter(map(len, velocity_lists), int, count), width)
    durations = list(map(_TIME_FROM_START, points))
    times = (np.fromiter(map(_SEC, durations), float, count)
             + np.fromiter(map(_NANOSEC, durations), float, count) * 1e-9)
    positions = np.frombuffer(b"".join(position_lists), float).reshape(count, width)
    velocities = np.frombuffer(b"".join(velocity_lists), float).reshape(count, width)
    return _check_values(order, times, positions, velocities)


_POSITIONS, _VELOCITIES = attrgetter("positions"), attrgetter("velocities")
_TIME_FROM_START, _SEC, _NANOSEC = attrgetter("time_from_start"), attrgetter("sec"), attrgetter("nanosec")


# ---- the serialised message (CDR), read without building 100,000 Python points -----------------

def _align(offset, alignment: int):
    return (offset + alignment - 1) // alignment * alignment


def _point_layout(offset: int, counts) -> tuple[list[int], list[int], int, int]:
    """CDR layout of a JointTrajectoryPoint at body ``offset`` whose four float64 sequences
    (positions, velocities, accelerations, effort) have ``counts`` elements: (offsets of the
    counts, offsets of the first elements, offset of time_from_start, end)."""
    count_offsets, data_offsets = [], []
    for n in counts:
        offset = _align(offset, 4)
        count_offsets.append(offset)
        offset += 4
        if n:
            offset = _align(offset, 8)   # an empty sequence has no padding
        data_offsets.append(offset)
        offset += 8 * n
    offset = _align(offset, 4)
    return count_offsets, data_offsets, offset, offset + 8


def parse_uniform_cdr(data: bytes):
    """(stamp, joint names, times, positions, velocities) read with numpy from a serialised
    JointTrajectory (plain CDR, either byte order) whose points all have the sizes of the first
    one (the planner's and any sane trajectory), or None (another layout: deserialise it)."""
    if len(data) < 12 or data[0] != 0 or data[1] not in (0, 1):
        return None
    order = "<" if data[1] == 1 else ">"
    body = bytes(data[4:])
    u32 = struct.Struct(order + "I")
    sec, nanosec = struct.unpack_from(order + "iI", body, 0)
    offset = 8 + 4 + u32.unpack_from(body, 8)[0]                 # frame_id
    offset = _align(offset, 4)
    names = []
    name_count = u32.unpack_from(body, offset)[0]
    offset += 4
    if name_count > 1000:
        return None
    for _ in range(name_count):
        offset = _align(offset, 4)
        size = u32.unpack_from(body, offset)[0]
        names.append(body[offset + 4:offset + 4 + max(size - 1, 0)].decode())
        offset += 4 + size
    offset = _align(offset, 4)
    count = u32.unpack_from(body, offset)[0]
    offset += 4
    stamp = Time(sec=sec, nanosec=nanosec)
    if count == 0:
        return stamp, names, np.zeros(0), np.zeros((0, len(names))), np.zeros((0, len(names)))
    counts = [u32.unpack_from(body, offset)[0]]
    for _ in range(3):   # the first point's sizes (each after the previous sequence)
        layout = _point_layout(offset, counts + [0] * (4 - len(counts)))
        counts.append(u32.unpack_from(body, layout[0][len(counts)])[0])
    if 8 * sum(counts) * count > len(body):
        return None
    # A point's layout depends on its offset modulo 8 only; offsets 0 and 4 modulo 8 alternate or
    # settle after the first point, so points 1, 3, 5, ... and 2, 4, 6, ... are evenly spaced.
    relative = {phase: _point_layout(phase, counts) for phase in (0, 4)}
    first = [offset]
    for _ in range(3):
        first.append(first[-1] - first[-1] % 8 + relative[first[-1] % 8][3])
    k = np.arange(count)
    offsets = np.empty(count, np.int64)
    offsets[0] = first[0]
    if count > 1:
        j = k[1:] - 1
        offsets[1:] = np.where(j % 2 == 0, first[1], first[2]) + (j // 2) * (first[3] - first[1])
    phase = offsets % 8
    base = offsets - phase
    last = int(base[-1] + relative[int(phase[-1])][3])
    if last > len(body):
        return None

    def field(i: int) -> tuple[np.ndarray, np.ndarray]:
        """(count offsets, data offsets) of sequence i of every point."""
        return tuple(base + np.where(phase == 0, relative[0][part][i], relative[4][part][i])
                     for part in (0, 1))

    words = np.frombuffer(body, order + "u4", len(body) // 4)
    doubles = np.frombuffer(body, order + "f8", len(body) // 8)
    for i, n in enumerate(counts):
        if np.any(words[field(i)[0] // 4] != n):
            return None   # not uniform after all
    time_offsets = base + np.where(phase == 0, relative[0][2], relative[4][2])
    times = (words[time_offsets // 4].view(order + "i4").astype(float)
             + words[time_offsets // 4 + 1].astype(float) * 1e-9)

    def values(i: int) -> np.ndarray:
        return doubles[field(i)[1][:, None] // 8 + np.arange(counts[i])].astype(float)

    return stamp, names, times, values(0), values(1)


def parse_trajectory(data: bytes, n_tubes: int) -> tuple[Time, np.ndarray, np.ndarray, np.ndarray]:
    """(stamp, times, positions, velocities) of a serialised JointTrajectory, checked like
    :func:`check_trajectory` (TrajectoryRejected carries the stamp). Uniform points are read with
    numpy (100,000 in tens of ms); others are deserialised by rclpy (2.6 s for 100,000 points)."""
    parsed = parse_uniform_cdr(data)
    if parsed is None:
        try:
            msg = deserialize_message(data, JointTrajectory)
        except Exception as exc:   # noqa: BLE001 (rclpy raises several kinds)
            raise TrajectoryRejected(f"cannot deserialise the message: {exc}") from exc
        try:
            return (msg.header.stamp, *check_trajectory(msg, n_tubes))
        except TrajectoryRejected as exc:
            exc.stamp = msg.header.stamp
            raise
    stamp, names, times, positions, velocities = parsed
    try:
        order = _ordering(names, n_tubes)
        if not len(times):
            raise TrajectoryRejected("trajectory has no points")
        _check_sizes(np.array([positions.shape[1]]), np.array([velocities.shape[1]]), len(names))
        return (stamp, *_check_values(order, times, positions, velocities))
    except TrajectoryRejected as exc:
        exc.stamp = stamp
        raise
