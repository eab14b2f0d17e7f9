"""The shooting grid of the discretised BVP (6)-(7): RK4 steps, intervals and backbone samples.

Segments are ordered from the base: S_N, S_{N-1}, ..., S_1 (tip). Segment S_k (length L_k) has
``intervals_per_segment`` shooting intervals of ``substeps`` RK4 steps each, step
h = L_k / (intervals_per_segment * substeps) (normalised arclength, so L_k = 0 is exact). The
samples of a backbone are node 0 and the end of every RK4 step. Everything here is generic in the
parameter vector p (``Robot.params``) and in the CasADi symbol type: SX arguments inline the step
Functions (the NLP's expressions), MX arguments call them (the compiled forward kinematics of
``fk_function``, whose C code then holds each step once).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca

from . import equations as eq


@dataclass(frozen=True)
class ShootingGrid:
    """Sizes and maps of the grid for N = ``n_tubes`` tubes (independent of the robot)."""

    n_tubes: int
    intervals_per_segment: int
    substeps: int

    @property
    def nx(self) -> int:
        return eq.state_size(self.n_tubes)

    @property
    def n_nodes(self) -> int:
        return self.n_tubes * self.intervals_per_segment + 1

    @property
    def n_samples(self) -> int:
        return self.n_tubes * self.steps_per_segment + 1

    @property
    def steps_per_segment(self) -> int:
        return self.intervals_per_segment * self.substeps

    @functools.cache
    def rk4_step(self, k: int) -> ca.Function:
        """One classical RK4 step of dx/ds = f_k(x) (eq. 6 in S_k): (x, h, p) -> x(s + h)."""
        nx = self.nx
        x, h = ca.SX.sym("x", nx), ca.SX.sym("h")
        p = ca.SX.sym("p", eq.param_size(self.n_tubes))
        # dx/ds as a Function: calling it on SX inlines the same expression graph, built once in
        # C++ instead of 4 * substeps times in Python (KinematicsModel of Table 1: 0.54 s -> 0.11 s).
        rhs = ca.Function(f"rhs_S{k}", [x, p], [eq.rhs(x, p, self.n_tubes, k)])
        k1 = rhs(x, p)
        k2 = rhs(x + h / 2 * k1, p)
        k3 = rhs(x + h / 2 * k2, p)
        k4 = rhs(x + h * k3, p)
        return ca.Function(f"rk4_step_S{k}", [x, h, p], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])

    @functools.cache
    def interval(self, k: int) -> ca.Function:
        """RK4 over one shooting interval of S_k: (x, L_k, p) -> the states after each of the
        ``substeps`` steps (nx x substeps), the steps inlined (SX)."""
        x, L = ca.SX.sym("x", self.nx), ca.SX.sym("L")
        p = ca.SX.sym("p", eq.param_size(self.n_tubes))
        return ca.Function(f"rk4_interval_S{k}", [x, L, p],
                           [ca.horzcat(*self.steps_from(x, k, L / self.steps_per_segment, p))])

    def steps_from(self, x, k: int, h, p) -> list:
        """States after each of the ``substeps`` RK4 steps of length h in S_k from x."""
        states = []
        for _ in range(self.substeps):
            x = self.rk4_step(k)(x, h, p)
            states.append(x)
        return states

    def intervals_along(self, y) -> list:
        """(k, L_k) for each shooting interval from the base to the tip."""
        n, m = self.n_tubes, self.intervals_per_segment
        return [(k, y[k - 1]) for k in range(n, 0, -1) for _ in range(m)]

    def sample_steps(self, y) -> list:
        """(k, h) of every RK4 step from the base to the tip (between consecutive samples)."""
        steps = self.steps_per_segment
        return [(k, L / steps) for k, L in self.intervals_along(y) for _ in range(self.substeps)]

    def segment_ends(self, y):
        """Arclengths 0, L_N, L_N + L_{N-1}, ..., l_1 of the segment boundaries (row vector)."""
        ends = [0]
        for k in range(self.n_tubes, 0, -1):
            ends.append(ends[-1] + y[k - 1])
        return ca.horzcat(*ends)

    def sample_arclengths(self, y):
        """Arclength of every sample (node 0 and each RK4 step), row vector."""
        steps = self.steps_per_segment
        s = [0]
        for k in range(self.n_tubes, 0, -1):
            s += [s[-1] + y[k - 1] * (i + 1) / steps for i in range(steps)]
            s[-1] = s[-steps - 1] + y[k - 1]
        return ca.horzcat(*s)

    def sweep_nodes(self, y, beta0, p):
        """Nodes (nx x n_nodes) of the forward sweep from x(0) = (7) with beta(0) = beta0, each
        interval through :meth:`interval` (single shooting: base conditions and continuity hold
        exactly; y is an equilibrium iff beta(l_1) = nodes[-(N-1):, -1] vanishes)."""
        x = ca.vertcat(eq.base_conditions(y, self.n_tubes), beta0)
        nodes = [x]
        for k, L in self.intervals_along(y):
            x = self.interval(k)(x, L, p)[:, -1]
            nodes.append(x)
        return ca.horzcat(*nodes)

    def sweep_samples(self, y, beta0, p):
        """States at every sample (nx x n_samples) of the forward sweep from beta(0) = beta0, one
        :meth:`rk4_step` call per step (with MX arguments: calls, not inlined)."""
        x = ca.vertcat(eq.base_conditions(y, self.n_tubes), beta0)
        samples = [x]
        for k, L in self.intervals_along(y):
            samples += self.steps_from(samples[-1], k, L / self.steps_per_segment, p)
        return ca.horzcat(*samples)
