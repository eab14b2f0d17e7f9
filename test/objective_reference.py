"""Independent numpy/scipy evaluation of a plan's objective terms (10), (13)-(15), J3, for tests only.

Written from the paper and the conventions the README states, not from ``ctcr_planner.ocp``: the
follow-the-leader curve of (13)-(14) as arcs of the homogeneous twist (scipy.linalg.expm, not the
closed form of model/ftl.py), the trapezoid rule of section 5 by numpy.trapezoid, the rates from
the controls by (18), the swept area (15) as the vector areas of the quadrilaterals between two
time nodes (and, to check that formula, as triangle areas). Everything is evaluated from a plan's
controls y(t_k) and its verified forward-kinematics backbones, in the objective's length unit.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

# README, "Reproducing the paper": the area density of (15) is smoothed as sqrt(x^2 + eps^2) - eps
# with eps = 1e-6 (length unit)^2 per quadrilateral.
AREA_SMOOTHING = 1e-6


def smoothed(x, eps):
    """sqrt(x^2 + eps^2) - eps, the README's smoothing of a norm."""
    return np.sqrt(np.square(x) + eps**2) - eps


def _twist(u) -> np.ndarray:
    """4 x 4 generator of r' = R e3, R' = R [u]x."""
    ux, uy, uz = u
    return np.array([[0, -uz, uy, 0], [uz, 0, -ux, 0], [-uy, ux, 0, 1], [0, 0, 0, 0]], float)


def segment_curvatures(robot, y) -> list[np.ndarray]:
    """u of the segments S_N, ..., S_1 (from the base) of controls y with beta = 0: u_xy =
    sum K11_i R_z(alpha_i) u_hat_i,xy / sum K11_i over the tubes present, u_z = u_hat_1,z."""
    n = robot.n_tubes
    alpha = np.asarray(y[n:], float) - y[n]
    curvatures = []
    for k in range(n, 0, -1):   # S_k holds tubes 1..k
        tubes = robot.tubes[:k]
        bending = sum(t.K11 for t in tubes)
        u_xy = sum(t.K11 * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
                   @ np.asarray(t.precurvature[:2], float) for t, a in zip(tubes, alpha)) / bending
        curvatures.append(np.array([u_xy[0], u_xy[1], robot.tubes[0].precurvature[2]]))
    return curvatures


def ftl_curve(robot, y_ftl, s) -> np.ndarray:
    """r(y_FTL, s) (len(s), 3) of (13)-(14): from R(0) = R_z(theta_1) at r(0) = 0, the arcs of
    S_N..S_1, the innermost tube continued beyond l_1 along its last arc."""
    n = robot.n_tubes
    lengths = np.asarray(y_ftl[n - 1::-1], float)   # L_N, ..., L_1: from the base
    starts = np.concatenate([[0.0], np.cumsum(lengths)])[:n]
    curvatures = segment_curvatures(robot, y_ftl)
    c, si = np.cos(y_ftl[n]), np.sin(y_ftl[n])
    at_starts = [np.array([[c, -si, 0, 0], [si, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])]
    for length, u in zip(lengths[:-1], curvatures[:-1]):
        at_starts.append(at_starts[-1] @ expm(length * _twist(u)))
    s = np.atleast_1d(np.asarray(s, float))
    segment = np.searchsorted(starts, s, side="right") - 1
    twists = np.array([_twist(u) for u in curvatures])[segment]
    poses = np.array(at_starts)[segment] @ expm((s - starts[segment])[:, None, None] * twists)
    return poses[:, :3, 3]


def ftl_deviation(result, robot, y_ftl, unit, eps) -> float:
    """J2 (13): int_0^1 int_0^{l_1(t)} d(r_FTL, r(y(t), s)) ds dt, the distance (14) at equal
    arclength, smoothed with ``eps``; trapezoid in s over the backbone samples and in t."""
    inner = [np.trapezoid(smoothed(np.linalg.norm(b.r - ftl_curve(robot, y_ftl, b.s), axis=1) / unit,
                                   eps), b.s / unit)
             for b in result.backbones]
    return float(np.trapezoid(inner, result.times))


def _quadrilaterals(result, unit):
    """Corners (a_j, a_j+1, b_j, b_j+1) of the surface quadrilaterals between consecutive time nodes."""
    for before, after in zip(result.backbones[:-1], result.backbones[1:]):
        a, b = before.r / unit, after.r / unit
        yield a[:-1], a[1:], b[:-1], b[1:]


def swept_area(result, unit, eps=AREA_SMOOTHING) -> float:
    """J2 (15): the area of the surface the backbone sweeps, quadrilateral by quadrilateral as the
    half norm of the cross product of its diagonals (its vector area), smoothed with ``eps``."""
    return float(sum(smoothed(np.linalg.norm(np.cross(b1 - a0, b0 - a1), axis=1) / 2, eps).sum()
                     for a0, a1, b0, b1 in _quadrilaterals(result, unit)))


def swept_area_by_triangles(result, unit) -> float:
    """The same surface's area as two triangles per quadrilateral (no smoothing)."""
    def area(p, q, r):
        return np.linalg.norm(np.cross(q - p, r - p), axis=1) / 2
    return float(sum((area(a0, a1, b0) + area(a1, b1, b0)).sum()
                     for a0, a1, b0, b1 in _quadrilaterals(result, unit)))


def rate_regularisation(result, unit) -> float:
    """J3 = int_0^1 |v(t)|^2 dt with v_{k+1/2} = (y_{k+1} - y_k) / (t_{k+1} - t_k) (18) from the
    controls: lengths in unit per pseudo-time, angles in rad per pseudo-time."""
    n = result.controls.shape[1] // 2
    steps = np.diff(result.times)
    rates = np.diff(result.controls, axis=0) / steps[:, None]
    rates[:, :n] /= unit
    return float(np.sum(steps * np.sum(rates**2, axis=1)))


def position_penalty(result, target, unit) -> float:
    """M1 (10) without orientation: |r(y(1), l_1) - r_tar|^2 in unit^2."""
    return float(np.sum(((result.backbones[-1].tip_position - target) / unit) ** 2))
