"""The forward-kinematics Function behind ``KinematicsModel.solve``, one for every robot of N tubes.

``fk_function(grid, tol, max_iter, for_c)``: (y, beta0 guess, p) -> one flat vector
(``FkLayout``). The robot's parameters p (``Robot.params``) are an input, so one Function, and
one compiled library (model/compiled.py), serves every robot with the grid's N, intervals and
RK4 steps.

The forward solve condenses the multiple-shooting residual onto its only free unknowns beta(0):
the base conditions (7) and continuity hold exactly along the sweep through the RK4 steps, and
Newton's method with a backtracking line search (exact AD Jacobian) solves beta(l_1)(beta(0)) = 0,
made dimensionless by the moment scale K33_1 max|u_hat_1| (at least K33_1). Then one sweep from
the root gives every sample, the Jacobi determinants of the stability criterion
(model/stability.py) and the final residual max-norm. The Newton solver: CasADi's ``newton``
rootfinder for the VM (``for_c=False``), the same algorithm built from Functions that generate
to C (model/newton.py) for compilation; the two agree to rounding (1e-16 in beta(0)).

Structure, for the generated C: every loop over RK4 steps calls one SX Function per step and
segment (MX), so the C holds each of those once and its size hardly grows with the steps: the
Newton step integrates the torsion rows alone (the others do not enter beta(l_1)) with forward
sensitivities, the final sweep the whole state, the Jacobi sweep its back steps. Table 1 robot,
8 RK4 steps: 165 kB of C, 0.6 s of gcc -O1, 26-28 us a call; with every step inlined into SX
instead, 797 kB, 4.2 s and about 30 us (full-step Newton; calling CasADi's generic AD of the
step Functions in Newton instead of the sensitivity steps: 2.5x slower solves).
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from . import equations as eq
from . import stability
from .backbone import Backbone
from .newton import damped_newton
from .shooting import ShootingGrid


def moment_scale(p, n_tubes: int):
    """K33_1 max(max_c |u_hat_1,c|, 1) [N m] of the parameter vector p (a CasADi vector): the
    scale that makes the twist moments beta dimensionless."""
    return p[n_tubes] * ca.fmax(ca.mmax(ca.fabs(p[2 * n_tubes:2 * n_tubes + 3])), 1)


def shooting_residual(grid: ShootingGrid) -> ca.Function:
    """(beta0, y, p) -> beta(l_1) / moment scale of the sweep from beta(0) = beta0 (SX, steps
    inlined): Newton's residual."""
    n, nb = grid.n_tubes, grid.n_tubes - 1
    beta0, y = ca.SX.sym("beta0", nb), ca.SX.sym("y", 2 * n)
    p = ca.SX.sym("p", eq.param_size(n))
    return ca.Function("fk_shoot", [beta0, y, p],
                       [grid.sweep_nodes(y, beta0, p)[7 + nb:, -1] / moment_scale(p, n)])


def newton_step(grid: ShootingGrid) -> ca.Function:
    """(beta0, y, p) -> (g, J^-1 g) of the residual g of :func:`shooting_residual`: the torsion
    rows alone (they do not depend on r or q, model/stability.py), their Jacobian J by forward
    sensitivities through each RK4 step (MX calls of one SX Function per segment, so the
    generated C holds each once) and a closed-form (SX) solve."""
    n, nb = grid.n_tubes, grid.n_tubes - 1
    J, g = ca.SX.sym("J", nb, nb), ca.SX.sym("g", nb)
    solve = ca.Function("fk_newton_solve", [J, g], [ca.solve(J, g)])
    beta0, y = ca.MX.sym("beta0", nb), ca.MX.sym("y", 2 * n)
    p = ca.MX.sym("p", eq.param_size(n))
    z = ca.vertcat(eq.base_conditions(y, n)[7:], beta0)
    D = ca.vertcat(ca.DM.zeros(nb, nb), ca.DM.eye(nb))          # d z(0) / d beta(0)
    for k, h in grid.sample_steps(y):
        z, D = _torsion_step_sensitivity(n, k)(z, D, h, p)
    scale = moment_scale(p, n)
    g, J = z[nb:] / scale, D[nb:, :] / scale
    return ca.Function("fk_newton_step", [beta0, y, p], [g, solve(J, g)])


@functools.cache
def _torsion_step_sensitivity(n_tubes: int, k: int) -> ca.Function:
    """(z, D, h, p) -> (Phi(z), dPhi/dz D): a torsion RK4 step with forward sensitivities."""
    step = stability.torsion_rk4_step(n_tubes, k)
    z, h, p = step.sx_in()
    D = ca.SX.sym("D", z.numel(), n_tubes - 1)
    z_next = step(z, h, p)
    return ca.Function(f"torsion_step_sensitivity_S{k}", [z, D, h, p],
                       [z_next, ca.jtimes(z_next, z, D)])


@functools.lru_cache(maxsize=32)
def fk_function(grid: ShootingGrid, tol: float, max_iter: int, for_c: bool) -> ca.Function:
    """(y (2N), beta0 guess (N-1), p (5N)) -> the flat output of :class:`FkLayout`; Newton stops
    at max-norm residual ``tol`` or after ``max_iter`` steps (no error: the residual is returned).
    ``for_c``: the Newton solver that generates to C (module docstring)."""
    n, nb = grid.n_tubes, grid.n_tubes - 1
    y, guess = ca.MX.sym("y", 2 * n), ca.MX.sym("beta0", nb)
    p = ca.MX.sym("p", eq.param_size(n))
    if nb and for_c:
        root = damped_newton(newton_step(grid), tol, max_iter, name="fk_newton")(guess, y, p)
    elif nb:
        root = ca.rootfinder("fk_newton", "newton", shooting_residual(grid), {
            "abstol": tol, "abstolStep": 1e-300, "max_iter": max_iter, "error_on_fail": False,
            "linear_solver": "csparse"})(guess, y, p)
    else:
        root = guess
    S = grid.sweep_samples(y, root, p)

    def back_step(k, z, h, W):
        return stability.jacobi_back_step_function(n, k)(z, h, p, W)

    dets = stability.jacobi_determinants(S[7:, :], grid.sample_steps(y), back_step, n)
    out = ca.vertcat(ca.vec(S), ca.vec(grid.sample_arclengths(y)), ca.vec(grid.segment_ends(y)),
                     eq.directors(S[3:7, -1])[2], ca.vec(dets),
                     ca.norm_inf(S[7 + nb:, -1] / moment_scale(p, n)))
    name = f"ctcr_fk_N{n}_I{grid.intervals_per_segment}_S{grid.substeps}" + ("_c" if for_c else "")
    return ca.Function(name, [y, guess, p], [out], ["y", "beta0", "p"], ["out"])


class FkLayout:
    """Positions in the flat output of :func:`fk_function`: the states at every sample
    (nx x n_samples, column-major), their arclengths s, the segment ends, the tip tangent d3
    (eq. 2c), det G at every sample, and last the max-norm of the scaled residual beta(l_1)."""

    def __init__(self, grid: ShootingGrid):
        self.grid = grid
        sizes = {"samples": grid.nx * grid.n_samples, "s": grid.n_samples,
                 "segment_ends": grid.n_tubes + 1, "tip_tangent": 3, "jacobi_det": grid.n_samples}
        offsets = np.cumsum([0, *sizes.values()])
        self.slices = {key: slice(int(a), int(b))
                       for key, a, b in zip(sizes, offsets[:-1], offsets[1:])}
        self.size = int(offsets[-1]) + 1
        self._slices = tuple(self.slices.values())

    @staticmethod
    def residual(flat: np.ndarray) -> float:
        """The max-norm of the scaled natural conditions beta(l_1) of one output."""
        return flat[-1]

    def backbone(self, flat: np.ndarray, y: np.ndarray) -> Backbone:
        """The Backbone of one output, its arrays views of ``flat`` (which it then owns)."""
        g = self.grid
        samples, s, ends, tangent, dets = (flat[sl] for sl in self._slices)
        samples = samples.reshape(g.n_samples, g.nx)   # row j: the state at sample j
        nb = g.n_tubes - 1
        return Backbone(s=s, r=samples[:, 0:3], q=samples[:, 3:7], alpha=samples[:, 7:7 + nb],
                        beta=samples[:, 7 + nb:], segment_ends=ends,
                        tip_position=samples[-1, 0:3], tip_quaternion=samples[-1, 3:7],
                        tip_tangent=tangent, X=samples[::g.substeps].T, y=y, jacobi_det=dets,
                        stability_margin=float(dets.min()))
