"""Discretised BVP (6)-(7) in CasADi: residual for the NLP, and forward kinematics by Newton.

Discretisation: multiple shooting with fixed-step RK4 in normalised arclength. Segment S_k
(k tubes, length L_k) is mapped to sigma in [0, 1] with d/dsigma = L_k f_k(x), so L_k is a smooth
variable and L_k = 0 is exact (the segment's map is the identity). Each segment has
``intervals_per_segment`` shooting intervals, each integrated by ``substeps`` RK4 steps.
Segments are ordered from the base: S_N, S_{N-1}, ..., S_1 (tip); shooting nodes sit on every
segment boundary, so the coefficient jumps of (4) never fall inside an RK4 step (section 2).

Unknowns: X (nx x n_nodes), node 0 at s = 0, node n_nodes-1 at the tip s = l_1,
n_nodes = N * intervals_per_segment + 1. Residual g (nx * n_nodes entries)::

    g = [ x_0[:7+N-1] - (r(0), q(0), alpha(0))       base conditions (7), notes item 1
          x_{j+1} - Phi_j(x_j),  j = 0..n_nodes-2      continuity of r, q, alpha, beta
          beta(l_1) ]                                  natural conditions beta_i(l_i) = 0

The stand-alone solve (``KinematicsModel.solve``) condenses this system onto beta(0) and runs
Newton inside one call of the robot-independent forward-kinematics Function (model/fk_function.py,
compiled to C by model/compiled.py where a compiler is there); its nodes satisfy the residual to
rounding.
Measured (test_kinematics_reference, bench/fk.py): tip error ~ h^4 (observed order 3.97-3.99);
1 interval x 8 RK4 steps per segment gives ~5e-9 m on the Table 1 robot, 44 unknowns per solve.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterator

import casadi as ca
import numpy as np

from . import compiled as compiled_numerics
from . import equations as eq
from . import stability
from .backbone import Backbone
from .fk_function import FkLayout, fk_function, moment_scale
from .robot import Robot
from .shooting import ShootingGrid

__all__ = ["Backbone", "KinematicsError", "KinematicsModel", "shared_model"]


class KinematicsError(RuntimeError):
    """The forward-kinematics BVP could not be solved (non-finite input or no convergence)."""


class KinematicsModel:
    """CasADi model of the BVP (6)-(7) for one robot; builds its Functions once.

    Options: ``intervals_per_segment`` shooting intervals per segment, ``substeps`` RK4 steps per
    interval, ``tol`` Newton tolerance on the max-norm of the residual, ``max_iter`` Newton steps,
    ``compiled``: forward kinematics compiled to C (True), in CasADi's VM (False), or the default
    (None: compiled if a C compiler is there, unless ``CTCR_COMPILED=0``; model/compiled.py).
    ``evaluation`` records which path :meth:`solve` uses; both give the same results.
    """

    def __init__(self, robot: Robot, intervals_per_segment: int = 1, substeps: int = 8,
                 tol: float = 1e-12, max_iter: int = 25, compiled: bool | None = None):
        if intervals_per_segment < 1 or substeps < 1:
            raise ValueError("intervals_per_segment and substeps must be >= 1")
        self.robot = robot
        self.n_tubes = n = robot.n_tubes
        self.intervals_per_segment = intervals_per_segment
        self.substeps = substeps
        self.grid = ShootingGrid(n, intervals_per_segment, substeps)
        self.nx, self.n_nodes, self.n_samples = self.grid.nx, self.grid.n_nodes, self.grid.n_samples
        self.params = robot.params()
        self.tol = tol
        self.max_iter = max_iter
        self._step_jacobians = [stability.rk4_step_jacobian(n, k) for k in range(1, n + 1)]

        X = ca.SX.sym("X", self.nx, self.n_nodes)
        y = ca.SX.sym("y", 2 * n)
        p = ca.SX.sym("p", self.params.size)
        self.residual = ca.Function("bvp_residual", [X, y, p], [self._residual_expr(X, y, p)],
                                    ["X", "y", "p"], ["g"])
        self._guess = ca.Function("fk_guess", [y], [self.sweep_expressions(y, ca.SX.zeros(n - 1))])
        g = self._residual_expr(X, y, self.params)
        self._jacobians = ca.Function("fk_jac", [X, y], [ca.jacobian(g, ca.vec(X)),
                                                         ca.jacobian(g, y)])
        self._layout = FkLayout(self.grid)
        self._fk, self.evaluation = _fk_evaluation(self.grid, tol, max_iter,
                                                   compiled_numerics.requested(compiled))
        self._fk_call = compiled_numerics.BufferedCall(self._fk, {2: self.params})
        self._fk_columns = compiled_numerics.MappedCall(self._fk, {2: self.params})

    # ---- symbolic building blocks -------------------------------------------------------------

    def _residual_expr(self, X, y, p):
        return self.residual_from_samples(X, y, self.sample_expressions(X, y, p))

    def residual_from_samples(self, X, y, S):
        """The residual g of the module docstring from the nodes X, the controls y and the states
        S (nx x n_samples) at every sample of the intervals started at the nodes
        (:meth:`sample_expressions`): the end of interval j is sample (j + 1) * substeps."""
        n = self.n_tubes
        base = eq.base_conditions(y, n)
        g = [X[:base.shape[0], 0] - base]
        for j in range(self.n_nodes - 1):
            g.append(X[:, j + 1] - S[:, (j + 1) * self.substeps])
        g.append(X[7 + (n - 1):, -1])
        return ca.vertcat(*g)

    def sample_expressions(self, X, y, p=None):
        """States (nx x n_samples) at node 0 and after every RK4 sub-step, each shooting interval
        integrated from its node X_j (MX or SX)."""
        p = self.params if p is None else p
        grid = self.grid
        return ca.horzcat(X[:, 0], *[grid.interval(k)(X[:, j], L, p)
                                     for j, (k, L) in enumerate(grid.intervals_along(y))])

    def backbone_expressions(self, X, y, p=None) -> dict:
        """Backbone as CasADi expressions of the nodes X and controls y (MX or SX).

        Keys: 's' (1 x n_samples), 'r' (3 x n_samples), 'q' (4 x n_samples), 'alpha', 'beta'
        ((N-1) x n_samples), 'tip_position' (3), 'tip_quaternion' (4), 'tip_tangent' (3, d3 of
        eq. 2c at the tip), 'segment_ends' (1 x (N+1)). Samples: node 0 and every RK4 sub-step.
        Tip quantities are read from the last node, so they are linear in X (except d3).
        """
        return self.backbone_from_samples(self.sample_expressions(X, y, p), X, y)

    def backbone_from_samples(self, S, X, y) -> dict:
        """:meth:`backbone_expressions` from the states S at the samples (nx x n_samples)."""
        n, grid = self.n_tubes, self.grid
        q_tip = X[3:7, -1]
        return {
            "s": grid.sample_arclengths(y),
            "r": S[0:3, :],
            "q": S[3:7, :],
            "alpha": S[7:7 + n - 1, :],
            "beta": S[7 + n - 1:, :],
            "tip_position": X[0:3, -1],
            "tip_quaternion": q_tip,
            "tip_tangent": eq.directors(q_tip)[2],
            "segment_ends": grid.segment_ends(y),
        }

    def jacobi_determinant_expressions(self, X, y, p=None):
        """det G(s) of the Jacobi criterion (model/stability.py) at every backbone sample, as a
        CasADi row vector (1 x n_samples) of the nodes X and controls y: the discrete Jacobi
        fields of the model's own RK4 steps, integrated back from G(l_1) = I, dbeta(l_1) = 0.
        The stability margin is its minimum; rows det G(s_j) >= delta constrain it smoothly."""
        p = self.params if p is None else p
        bb = self.backbone_expressions(X, y, p)

        def back_step(k, z, h, W):
            return stability.jacobi_back_step(self._step_jacobians[k - 1], z, h, p, W)

        return stability.jacobi_determinants(ca.vertcat(bb["alpha"], bb["beta"]),
                                             self.grid.sample_steps(y), back_step, self.n_tubes)

    def sweep_expressions(self, y, beta0, p=None):
        """Nodes (nx x n_nodes) of the forward sweep from x(0) = (7) with beta(0) = beta0, as
        CasADi expressions (single shooting: the base conditions and continuity hold exactly;
        y is an equilibrium iff the natural conditions beta(l_1) = nodes[-(N-1):, -1] vanish)."""
        return self.grid.sweep_nodes(y, beta0, self.params if p is None else p)

    @functools.cached_property
    def moment_scale(self) -> float:
        """K33_1 max|u_hat_1| [N m]: the scale that makes the twist moments beta dimensionless."""
        return float(moment_scale(ca.DM(self.params), self.n_tubes))

    # ---- numeric functions ---------------------------------------------------------------------

    def _check_controls(self, y) -> np.ndarray:
        y = np.asarray(y, dtype=float).ravel()
        if y.size != 2 * self.n_tubes:
            raise KinematicsError(f"y must have 2N = {2 * self.n_tubes} entries, got {y.size}")
        if not (math.isfinite(y.sum()) and y[:self.n_tubes].min() >= 0):   # one cheap test
            self._check_values(y[None, :], numbered=False)                 # raises, with why
        return y

    def checked_controls(self, Y, numbered: bool = True) -> np.ndarray:
        """Y as a float array of rows of controls (m x 2N), each finite with L >= 0, else
        KinematicsError about the first bad row (``numbered``: its index is in the message)."""
        return self._check_values(self._rows(Y, 2 * self.n_tubes, "Y"), numbered)

    def _check_values(self, Y: np.ndarray, numbered: bool = True) -> np.ndarray:
        """Y (m x 2N) if every row is finite with L >= 0, else KinematicsError about the first
        bad row (``numbered``: its index is in the message)."""
        for bad, what in ((~np.all(np.isfinite(Y), axis=1), "non-finite controls y"),
                          (np.any(Y[:, :self.n_tubes] < 0, axis=1), "negative segment lengths in y")):
            if bad.any():
                row = int(np.argmax(bad))
                where = f"configuration {row}: " if numbered else ""
                raise KinematicsError(f"{where}{what} = {Y[row].tolist()}")
        return Y

    def initial_guess(self, y) -> np.ndarray:
        """Numeric X0 (nx x n_nodes): the forward sweep with beta(0) = 0 (exact if planar)."""
        return np.array(self._guess(self._check_controls(y)))

    def solve(self, y, X0=None, beta0=None) -> Backbone:
        """Forward kinematics y -> Backbone by Newton's method (exact AD Jacobian) from
        beta(0) = 0, from beta(0) of the warm start X0 (e.g. a neighbouring solution's X), or from
        the given ``beta0`` (N-1).

        Never an unstable equilibrium when a stable one is found: if Newton lands on one with
        stability_margin <= 0 (issue 16), or does not converge, the equilibria of
        :meth:`equilibria` are searched and the stable one nearest the guess (in beta(0)) is
        returned. An unstable one is returned (its margin says so) only if none of those is
        stable. A stable solve costs one call of the forward-kinematics Function (the margin is
        part of it), through buffers allocated once. Raises KinematicsError on bad input or if no
        equilibrium is found."""
        return self._stable_solution(self._check_controls(y), self._beta0_guess(X0, beta0))

    def solve_many(self, Y) -> list[Backbone]:
        """:meth:`solve` of every row of Y (m x 2N controls, each from beta(0) = 0), the input
        checked at once (:meth:`solve_each`): workspace sampling, the ``fk`` verb.
        KinematicsError names the row."""
        Y = self.checked_controls(Y)
        solutions = []
        try:
            for backbone in self.solve_each(Y):
                solutions.append(backbone)
        except KinematicsError as exc:
            raise KinematicsError(f"configuration {len(solutions)}: {exc}") from exc
        return solutions

    def solve_each(self, Y, X0s=None) -> Iterator[Backbone]:
        """:meth:`solve` of every row of Y (m x 2N controls) warm-started from the matching X0 of
        ``X0s`` (m arrays nx x n_nodes, e.g. a plan's node states; None: from beta(0) = 0), as an
        iterator over the rows. The first Newton of every row runs at once, in one call of the
        forward-kinematics Function mapped over the rows; solve's search for a stable
        equilibrium runs only for a row whose Newton failed or is unstable, when that row is
        reached, so each row gives solve's Backbone or raises its KinematicsError there (the rows
        before it were given). Bad input (controls, X0s) raises at once."""
        Y = self.checked_controls(Y, numbered=False)
        X0s = [None] * len(Y) if X0s is None else list(X0s)
        if len(X0s) != len(Y):
            raise KinematicsError(f"{len(X0s)} warm starts X0s for {len(Y)} rows of Y")
        guesses = np.array([self._beta0_guess(X0, None) for X0 in X0s],
                           dtype=float).reshape(len(Y), self.n_tubes - 1)
        firsts = self._newton_rows(Y, guesses) if len(Y) else []
        return (self._stable_from(y, guess, first) for y, guess, first in zip(Y, guesses, firsts))

    def _stable_solution(self, y, guess) -> Backbone:
        """:meth:`solve` of checked controls y from the beta(0) ``guess``."""
        return self._stable_from(y, guess, self._solve_from(y, guess[:, None])[0])

    def _stable_from(self, y, guess, first: Backbone | None) -> Backbone:
        """:meth:`solve` of checked controls y from the beta(0) ``guess``, where Newton from the
        guess gave ``first`` (None: it did not converge)."""
        if first is not None and first.stable:
            return first
        found = self.equilibria(y)
        candidates = [b for b in found if b.stable] or ([first] if first is not None else found)
        if not candidates:
            raise KinematicsError(
                f"forward kinematics did not converge for y = {y.tolist()} (from the guess and from "
                f"{self._starts_per_axis ** (self.n_tubes - 1)} starts in beta(0), at most "
                f"{self.max_iter} Newton steps each); the configuration may be close to an elastic "
                "instability (snapping)")
        return min(candidates, key=lambda b: np.linalg.norm(self.beta0(b) - guess))

    def equilibria(self, y) -> list[Backbone]:
        """Every distinct equilibrium at the controls y found by Newton from a grid of beta(0)
        over the box that holds all of them (stability.beta0_bound), most stable first."""
        y = self._check_controls(y)
        n = self.n_tubes
        if n == 1:
            return [b for b in self._solve_from(y, np.zeros((0, 1))) if b is not None]
        bound = stability.beta0_bound(self.robot, np.cumsum(y[:n][::-1])[::-1])
        axes = [np.linspace(-b, b, self._starts_per_axis) for b in bound]
        starts = np.array(np.meshgrid(*axes, indexing="ij")).reshape(n - 1, -1)
        found = []
        for b in self._solve_from(y, starts):
            if b is not None and all(np.abs(self.beta0(b) - self.beta0(o)).max()
                                     > 1e-6 * self.moment_scale for o in found):
                found.append(b)
        return sorted(found, key=lambda b: -b.stability_margin)

    def beta0(self, backbone: Backbone) -> np.ndarray:
        """beta(0) (N-1) [N m] of a solution: its unknown of the shooting problem."""
        return backbone.X[7 + self.n_tubes - 1:, 0]

    @property
    def _starts_per_axis(self) -> int:
        """Grid points per beta_i(0) of :meth:`equilibria` (odd: beta(0) = 0 is one of them)."""
        return {1: 1, 2: 33, 3: 11}.get(self.n_tubes, 5)

    def _beta0_guess(self, X0, beta0) -> np.ndarray:
        """beta(0) to start Newton from: ``beta0``, else that of X0, else 0 (checked)."""
        nb = self.n_tubes - 1
        if beta0 is not None:
            beta0 = np.asarray(beta0, dtype=float).ravel()
            if beta0.shape != (nb,) or not np.all(np.isfinite(beta0)):
                raise KinematicsError(f"beta0 must be {nb} finite numbers, got {beta0.tolist()}")
            return beta0
        if X0 is None:
            return np.zeros(nb)
        X0 = np.asarray(X0, dtype=float)
        if X0.shape != (self.nx, self.n_nodes) or not np.all(np.isfinite(X0)):
            raise KinematicsError(f"X0 must be finite with shape {(self.nx, self.n_nodes)}")
        return X0[7 + nb:, 0]

    def newton(self, y, beta0) -> Backbone | None:
        """The equilibrium Newton converges to from exactly ``beta0`` (no search, no stability
        check: it may be unstable or on another branch), or None (model/continuation.py)."""
        return self._solve_from(self._check_controls(y), self._beta0_guess(None, beta0)[:, None])[0]

    def newton_many(self, Y, beta0s) -> list[Backbone | None]:
        """:meth:`newton` at every row of Y (m x 2N controls) from the matching row of ``beta0s``
        (m x (N-1)), in one call of the forward-kinematics Function mapped over the rows (each
        row's result is :meth:`newton`'s, bit for bit): the continuation of many intervals at once
        (``continuation.follow_many``). KinematicsError names a bad row."""
        Y = self.checked_controls(Y)
        B = self._rows(beta0s, self.n_tubes - 1, "beta0s")
        if len(B) != len(Y) or not np.all(np.isfinite(B)):
            raise KinematicsError(f"beta0s must be {len(Y)} rows of finite numbers, got {B.tolist()}")
        return self._newton_rows(Y, B) if len(Y) else []

    def _rows(self, A, columns: int, name: str) -> np.ndarray:
        """A as a float array of rows with ``columns`` columns, else KinematicsError."""
        A = np.array(A, dtype=float)
        A = A.reshape(0, columns) if A.size == 0 and A.ndim < 2 else np.array(A, ndmin=2)
        if A.ndim != 2 or A.shape[1] != columns:
            raise KinematicsError(f"{name} must have {columns} columns, got shape {A.shape}")
        return A

    def _solve_from(self, y, starts) -> list:
        """Newton at the controls y from each column of ``starts`` ((N-1) x m) in one call: the
        Backbone of each start, or None where Newton did not converge."""
        return self._newton_rows(np.tile(y, (starts.shape[1], 1)), starts.T)

    def _newton_rows(self, Y, starts) -> list:
        """Newton at each row of Y (m >= 1 rows of checked controls) from the matching row of
        ``starts`` (m x (N-1)) in one call: the Backbone of each, or None where Newton did not
        converge. One row goes through the buffers of the single call, more through the map."""
        if len(Y) == 1:
            return [self._converged(self._fk_call(Y[0], starts[0]).copy(), Y[0])]
        out = self._fk_columns(len(Y), Y.ravel(), starts.ravel())   # row i: row i of Y
        return [self._converged(row.copy(), y) for row, y in zip(out, Y)]

    def _converged(self, flat: np.ndarray, y) -> Backbone | None:
        """The Backbone of one output of the forward-kinematics Function (views of ``flat``), or
        None if Newton did not converge (non-finite, or residual above 1e3 tol)."""
        if math.isfinite(flat.sum()) and self._layout.residual(flat) <= 1e3 * self.tol:
            return self._layout.backbone(flat, y)
        return None

    def tip_jacobian(self, y, X=None) -> np.ndarray:
        """d tip_position / d y (3 x 2N) by the implicit function theorem on the residual:
        dX/dy = -(dg/dX)^{-1} dg/dy, with both Jacobians from CasADi AD."""
        y = self._check_controls(y)
        X = self.solve(y).X if X is None else np.asarray(X, dtype=float)
        gX, gy = (np.array(ca.DM(J)) for J in self._jacobians(X, y))
        dX = -np.linalg.solve(gX, gy)
        last = (self.n_nodes - 1) * self.nx
        return dX[last:last + 3, :]


def shared_model(robot: Robot, intervals_per_segment: int = 1, substeps: int = 8,
                 tol: float = 1e-12, max_iter: int = 25,
                 compiled: bool | None = None) -> KinematicsModel:
    """The process's one :class:`KinematicsModel` of ``robot`` (a frozen, hashable Robot) with
    these options, built on first use (at most 16 are kept, least recently used dropped).

    Safe to share between nodes and threads: a built model is never modified (its CasADi
    Functions and numbers are fixed at construction), CasADi evaluates one Function from
    several threads at once, each call with its own work memory (the pinned wheel is built with
    CASADI_WITH_THREAD and CASADI_WITH_THREADSAFE_SYMBOLICS; test_kinematics checks concurrent
    solves against serial ones), and :meth:`KinematicsModel.solve` keeps its buffers per thread.
    sim_node and planner_node take their models from here, so the nodes of one process
    (composed, or the in-process tests) build each model once.
    """
    return _cached_model(robot, intervals_per_segment, substeps, tol, max_iter, compiled,
                         compiled_numerics.requested(compiled))


@functools.lru_cache(maxsize=16)
def _cached_model(robot, intervals_per_segment, substeps, tol, max_iter, compiled,
                  mode) -> KinematicsModel:
    """The cache behind :func:`shared_model`, keyed by all its arguments in order (so that a
    default and the same value given by keyword are one key) and by the evaluation ``mode``
    that ``compiled`` stands for (``CTCR_COMPILED`` may change it)."""
    return KinematicsModel(robot, intervals_per_segment, substeps, tol, max_iter, compiled)


@functools.lru_cache(maxsize=32)
def _fk_evaluation(grid: ShootingGrid, tol: float, max_iter: int, mode: str):
    """(Function, Evaluation) of the forward kinematics: one per grid, tolerance and mode in the
    process, shared by every robot of N tubes (p is an input)."""
    interpreted = fk_function(grid, tol, max_iter, for_c=False)
    if mode == "interpreted":
        return compiled_numerics.evaluate(interpreted, mode)
    return compiled_numerics.evaluate(fk_function(grid, tol, max_iter, for_c=True), mode,
                                      interpreted)
