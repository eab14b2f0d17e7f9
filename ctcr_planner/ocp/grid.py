"""Pseudo-time grid of section 5: nodes t_0..t_m, trapezoid weights, resampling onto the nodes.

The central differences (18) are constraints of the NLP (nlp.py).
"""

from __future__ import annotations

import numpy as np


def time_nodes(intervals: int) -> np.ndarray:
    """Equidistant nodes 0 = t_0 < ... < t_m = 1 (section 5)."""
    return np.linspace(0.0, 1.0, intervals + 1)


def trapezoid_weights(intervals: int) -> np.ndarray:
    """Weights w_k of the trapezoid rule of section 5: (1/m) (1/2, 1, ..., 1, 1/2)."""
    weights = np.full(intervals + 1, 1.0 / intervals)
    weights[[0, -1]] *= 0.5
    return weights


def resample_in_time(points: np.ndarray, intervals: int) -> np.ndarray:
    """Points (P, d) evenly spaced over t in [0, 1], linearly interpolated to the m + 1 nodes.

    P = 1 is a constant; returns shape (m+1, d).
    """
    points = np.atleast_2d(points)
    if points.shape[0] == 1:
        return np.repeat(points, intervals + 1, axis=0)
    t_points = np.linspace(0.0, 1.0, points.shape[0])
    t = time_nodes(intervals)
    return np.column_stack([np.interp(t, t_points, points[:, i]) for i in range(points.shape[1])])


def resample_directions(directions: np.ndarray, intervals: int) -> np.ndarray:
    """Unit vectors (P, 3) over [0, 1] interpolated to the nodes and renormalised."""
    resampled = resample_in_time(directions, intervals)
    norms = np.linalg.norm(resampled, axis=1, keepdims=True)
    if np.any(norms < 1e-9):
        raise ValueError("path tangents interpolate through zero (opposite consecutive directions)")
    return resampled / norms
