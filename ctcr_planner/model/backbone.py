"""The result of forward kinematics: an equilibrium backbone at the discretisation samples."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Backbone:
    """Equilibrium backbone at the dense samples (every RK4 sub-step, segment ends included).

    s (n,) [m]; r (n, 3) [m]; q (n, 4) (q4 scalar); alpha, beta (n, N-1) [rad], [N m];
    segment_ends (N+1,) arclengths 0, L_N, L_N + L_{N-1}, ..., l_1; tip pose at s = l_1;
    X (nx, n_nodes) the shooting nodes (warm start), y the controls;
    jacobi_det (n,) det G(s) of the Jacobi criterion (model/stability.py) at the samples, and
    stability_margin = min_s det G(s): > 0 stable, 0 at a fold (snap), < 0 unstable.
    The arrays of one Backbone may be views of one buffer of its own (copy one before changing it).
    """

    s: np.ndarray
    r: np.ndarray
    q: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    segment_ends: np.ndarray
    tip_position: np.ndarray
    tip_quaternion: np.ndarray
    tip_tangent: np.ndarray
    X: np.ndarray
    y: np.ndarray
    jacobi_det: np.ndarray
    stability_margin: float

    @property
    def stable(self) -> bool:
        """True if the equilibrium is elastically stable (stability_margin > 0)."""
        return self.stability_margin > 0
