"""Joint convention of the ROS interface: controls y <-> joint positions (doc/ARCHITECTURE.md).

For tube k = 1..N (tube 1 innermost), joint ``tube<k>_extension`` is the tube's exposed length
beyond the base, l_k = L_k + ... + L_N [m], and joint ``tube<k>_rotation`` is theta_k [rad]. Joint
vectors are ordered like y: [extension_1..extension_N, rotation_1..rotation_N].

The map y -> joints is linear, so the same functions convert rates v = dy/dt into joint
velocities. This is the only place of the conversion; both ROS nodes use it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .robot import Robot

CLAMP_REPORT_TOLERANCE = 1e-8   # [m]


def joint_names(n_tubes: int) -> list[str]:
    """Joint names in y order: ``tube1_extension..tubeN_extension, tube1_rotation..tubeN_rotation``."""
    return ([f"tube{k}_extension" for k in range(1, n_tubes + 1)]
            + [f"tube{k}_rotation" for k in range(1, n_tubes + 1)])


def _split(vector, n_tubes: int) -> tuple[np.ndarray, np.ndarray]:
    vector = np.asarray(vector, dtype=float).ravel()
    if vector.size != 2 * n_tubes:
        raise ValueError(f"expected 2N = {2 * n_tubes} values, got {vector.size}")
    return vector[:n_tubes], vector[n_tubes:]


def controls_to_joints(y, n_tubes: int) -> np.ndarray:
    """[L, theta] -> [l, theta] with l_k = sum_{i>=k} L_i (also rates -> joint velocities)."""
    L, theta = _split(y, n_tubes)
    return np.concatenate([np.cumsum(L[::-1])[::-1], theta])


def joints_to_controls(joints, n_tubes: int) -> np.ndarray:
    """[l, theta] -> [L, theta] with L_k = l_k - l_{k+1}, L_N = l_N (inverse of controls_to_joints)."""
    l, theta = _split(joints, n_tubes)
    return np.concatenate([l - np.append(l[1:], 0.0), theta])


def order_by_name(names: Sequence[str], values: Sequence[float], n_tubes: int) -> np.ndarray:
    """The robot's joint values in y order, picked by name from a (names, values) message pair.

    Extra names are ignored (a joint_states topic may carry other joints); a missing robot joint, a
    repeated name or a size mismatch raises ValueError naming it.
    """
    names = list(names)
    if len(values) != len(names):
        raise ValueError(f"{len(names)} joint names but {len(values)} values")
    if len(set(names)) != len(names):
        raise ValueError(f"repeated joint names in {names}")
    index = {name: i for i, name in enumerate(names)}
    missing = [name for name in joint_names(n_tubes) if name not in index]
    if missing:
        raise ValueError(f"missing joints {missing} (got {names})")
    return np.array([values[index[name]] for name in joint_names(n_tubes)], dtype=float)


def clamp_joints(robot: Robot, joints, report_tolerance: float = CLAMP_REPORT_TOLERANCE
                 ) -> tuple[np.ndarray, list[str]]:
    """Project joint positions onto the length bounds (9): 0 <= l_N <= ... <= l_1, l_k <= max_k.

    Works from the outermost tube inwards: l_N into [0, max_N], then l_k into [l_{k+1}, max_k].
    Rotations are unbounded. Returns the clamped joints and the names of the joints that moved by
    more than ``report_tolerance`` [m] (a plan on a bound may exceed it by the solver's tolerance).
    """
    n = robot.n_tubes
    l, theta = _split(joints, n)
    clamped = l.copy()
    lower = 0.0
    for k in range(n - 1, -1, -1):
        clamped[k] = min(max(clamped[k], lower), robot.max_lengths[k])
        lower = clamped[k]
    names = [joint_names(n)[k] for k in range(n) if not abs(clamped[k] - l[k]) <= report_tolerance]
    return np.concatenate([clamped, theta]), names
