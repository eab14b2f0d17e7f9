"""Layouts of the NLP (17): the parameter vector p and the decision variables w (``nlp.py``)."""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np


class ParameterLayout:
    """Named slices of the NLP parameter vector p: global entries, then per-node path data.

    ``GLOBAL`` lists the entries of fixed size; ``request_sizes`` adds y_FTL (2N) for N tubes:
    the entries the node and interval Functions read (the first ``n_request`` of the global
    ones); ``global_sizes`` adds the obstacles of the clearance rows last, so that the node
    Functions, compiled, do not depend on the scene (``node_blocks.py``).
    """

    GLOBAL = {
        "weights": 4,                  # lambda0..lambda3 of (17)
        "path_orientation_weight": 1,  # lambda of (12)
        "quaternion_weight": 1,        # lambda of (10); 0 unless a full orientation target
        "tangent_weight": 1,           # lambda of (11); 0 unless a tangent target
        "unit": 1,                     # objective length unit [m]
        "target_position": 3,
        "target_quaternion": 4,
        "target_tangent": 3,
        "cone_axis": 3,
        "distance_smoothing": 1,       # eps of the smoothed distance in (13), in the length unit
    }
    NODE = {"path_position": 3, "path_tangent": 3}   # r_path(t_k), n_path(t_k) (zero: no term)

    def __init__(self, intervals: int, n_tubes: int, n_obstacle_parameters: int = 0):
        self.nodes = intervals + 1
        self.request_sizes = {**self.GLOBAL, "reference_controls": 2 * n_tubes}   # y_FTL of (13)
        self.global_sizes = dict(self.request_sizes)
        if n_obstacle_parameters:   # the obstacles of the clearance rows (clearance.py)
            self.global_sizes["obstacles"] = n_obstacle_parameters
        self.n_request = sum(self.request_sizes.values())
        self.n_global = sum(self.global_sizes.values())
        self.n_node = sum(self.NODE.values())
        self.size = self.n_global + self.n_node * self.nodes

    @staticmethod
    def _slices(sizes: dict) -> dict:
        offsets = np.cumsum([0] + list(sizes.values()))
        return {name: slice(int(a), int(b)) for name, a, b in zip(sizes, offsets[:-1], offsets[1:])}

    def split(self, p):
        """(global parameter vector, node parameters n_node x (m+1)) of a symbolic p."""
        return p[:self.n_global], ca.reshape(p[self.n_global:], self.n_node, self.nodes)

    def split_global(self, p_global) -> dict:
        """The request entries (``request_sizes``) of the global parameters, or of their first
        ``n_request``."""
        return {name: p_global[s] for name, s in self._slices(self.request_sizes).items()}

    def split_node(self, p_node) -> dict:
        return {name: p_node[s] for name, s in self._slices(self.NODE).items()}

    def pack(self, global_values: dict, path_positions: np.ndarray, path_tangents: np.ndarray) -> np.ndarray:
        """Numeric p from a dict of global entries (missing ones are 0) and the path at the nodes,
        each (m+1, 3)."""
        p_global = np.zeros(self.n_global)
        slices = self._slices(self.global_sizes)
        for name, value in global_values.items():
            value = np.ravel(np.asarray(value, float))
            if value.size != slices[name].stop - slices[name].start:
                raise ValueError(f"parameter {name}: expected {self.global_sizes[name]} values, "
                                 f"got {value.size}")
            p_global[slices[name]] = value
        p_node = np.hstack([path_positions, path_tangents]).T
        return np.concatenate([p_global, np.ravel(p_node, order="F")])


@dataclass(frozen=True)
class VariableLayout:
    """w = [vec(Z), vec(V)], z_k = [y_k; vec(X_k)] (column-major vec throughout)."""

    n_controls: int
    nx: int
    n_nodes: int
    intervals: int

    @property
    def nz(self) -> int:
        return self.n_controls + self.nx * self.n_nodes

    @property
    def n_z(self) -> int:
        return self.nz * (self.intervals + 1)

    @property
    def size(self) -> int:
        return self.n_z + self.n_controls * self.intervals

    def split(self, w):
        """(Z, V) of a symbolic w."""
        return (ca.reshape(w[:self.n_z], self.nz, self.intervals + 1),
                ca.reshape(w[self.n_z:], self.n_controls, self.intervals))

    def unpack(self, w: np.ndarray):
        """Numeric (Y (2N x (m+1)), V (2N x m), [X_k] list of nx x n_nodes) from w."""
        w = np.asarray(w, float).ravel()
        Z = w[:self.n_z].reshape((self.nz, self.intervals + 1), order="F")
        V = w[self.n_z:].reshape((self.n_controls, self.intervals), order="F")
        X = [Z[self.n_controls:, k].reshape((self.nx, self.n_nodes), order="F")
             for k in range(self.intervals + 1)]
        return Z[:self.n_controls], V, X

    def pack(self, Y: np.ndarray, V: np.ndarray, X: list) -> np.ndarray:
        Z = np.vstack([Y, np.column_stack([np.ravel(Xk, order="F") for Xk in X])])
        return np.concatenate([np.ravel(Z, order="F"), np.ravel(V, order="F")])

    def controls_index(self, k: int) -> slice:
        """Positions of y(t_k) in w."""
        return slice(k * self.nz, k * self.nz + self.n_controls)
