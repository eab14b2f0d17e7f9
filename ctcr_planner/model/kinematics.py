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
Newton inside one CasADi call; its nodes satisfy the residual to rounding.
Measured (test_kinematics_reference, bench/fk.py): tip error ~ h^4 (observed order 3.97-3.99);
1 interval x 8 RK4 steps per segment gives ~5e-9 m on the Table 1 robot, 44 unknowns per solve.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import equations as eq
from . import stability
from .robot import Robot


class KinematicsError(RuntimeError):
    """The forward-kinematics BVP could not be solved (non-finite input or no convergence)."""


@dataclass
class Backbone:
    """Equilibrium backbone at the dense samples (every RK4 sub-step, segment ends included).

    s (n,) [m]; r (n, 3) [m]; q (n, 4) (q4 scalar); alpha, beta (n, N-1) [rad], [N m];
    segment_ends (N+1,) arclengths 0, L_N, L_N + L_{N-1}, ..., l_1; tip pose at s = l_1;
    X (nx, n_nodes) the shooting nodes (warm start), y the controls;
    jacobi_det (n,) det G(s) of the Jacobi criterion (model/stability.py) at the samples, and
    stability_margin = min_s det G(s): > 0 stable, 0 at a fold (snap), < 0 unstable.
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


class KinematicsModel:
    """CasADi model of the BVP (6)-(7) for one robot; builds its Functions once.

    Options: ``intervals_per_segment`` shooting intervals per segment, ``substeps`` RK4 steps per
    interval, ``tol`` Newton tolerance on the max-norm of the residual, ``max_iter`` Newton steps.
    """

    def __init__(self, robot: Robot, intervals_per_segment: int = 1, substeps: int = 8,
                 tol: float = 1e-12, max_iter: int = 25):
        if intervals_per_segment < 1 or substeps < 1:
            raise ValueError("intervals_per_segment and substeps must be >= 1")
        self.robot = robot
        self.n_tubes = n = robot.n_tubes
        self.intervals_per_segment = intervals_per_segment
        self.substeps = substeps
        self.nx = eq.state_size(n)
        self.n_nodes = n * intervals_per_segment + 1
        self.n_samples = n * intervals_per_segment * substeps + 1
        self.params = robot.params()
        self.tol = tol
        self.max_iter = max_iter
        self._intervals = [self._interval_function(k) for k in range(1, n + 1)]
        self._step_jacobians = [stability.rk4_step_jacobian(n, k) for k in range(1, n + 1)]

        X = ca.SX.sym("X", self.nx, self.n_nodes)
        y = ca.SX.sym("y", 2 * n)
        p = ca.SX.sym("p", self.params.size)
        self.residual = ca.Function("bvp_residual", [X, y, p], [self._residual_expr(X, y, p)],
                                    ["X", "y", "p"], ["g"])
        self._numeric_setup(X, y)

    # ---- symbolic building blocks -------------------------------------------------------------

    def _interval_function(self, k: int) -> ca.Function:
        """RK4 over one shooting interval of segment S_k: (x, L_k, p) -> states after each of
        the ``substeps`` steps (nx x substeps), step h = L_k / (intervals_per_segment * substeps)."""
        x = ca.SX.sym("x", self.nx)
        L = ca.SX.sym("L")
        p = ca.SX.sym("p", self.params.size)
        h = L / (self.intervals_per_segment * self.substeps)
        # dx/ds as a Function: calling it on SX inlines the same expression graph, built once in
        # C++ instead of 4 * substeps times in Python (KinematicsModel of Table 1: 0.54 s -> 0.11 s).
        rhs = ca.Function(f"rhs_S{k}", [x, p], [eq.rhs(x, p, self.n_tubes, k)])

        def f(z):
            return rhs(z, p)

        states, z = [], x
        for _ in range(self.substeps):
            k1 = f(z)
            k2 = f(z + h / 2 * k1)
            k3 = f(z + h / 2 * k2)
            k4 = f(z + h * k3)
            z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            states.append(z)
        return ca.Function(f"rk4_interval_S{k}", [x, L, p], [ca.horzcat(*states)])

    def _intervals_along(self, y):
        """(k, L_k) for each shooting interval from the base to the tip."""
        n, m = self.n_tubes, self.intervals_per_segment
        return [(k, y[k - 1]) for k in range(n, 0, -1) for _ in range(m)]

    def _residual_expr(self, X, y, p):
        n = self.n_tubes
        base = eq.base_conditions(y, n)
        g = [X[:base.shape[0], 0] - base]
        for j, (k, L) in enumerate(self._intervals_along(y)):
            g.append(X[:, j + 1] - self._intervals[k - 1](X[:, j], L, p)[:, -1])
        g.append(X[7 + (n - 1):, -1])
        return ca.vertcat(*g)

    def backbone_expressions(self, X, y, p=None) -> dict:
        """Backbone as CasADi expressions of the nodes X and controls y (MX or SX).

        Keys: 's' (1 x n_samples), 'r' (3 x n_samples), 'q' (4 x n_samples), 'alpha', 'beta'
        ((N-1) x n_samples), 'tip_position' (3), 'tip_quaternion' (4), 'tip_tangent' (3, d3 of
        eq. 2c at the tip), 'segment_ends' (1 x (N+1)). Samples: node 0 and every RK4 sub-step.
        Tip quantities are read from the last node, so they are linear in X (except d3).
        """
        p = self.params if p is None else p
        n = self.n_tubes
        states = [X[:, 0]] + [self._intervals[k - 1](X[:, j], L, p)
                              for j, (k, L) in enumerate(self._intervals_along(y))]
        S = ca.horzcat(*states)
        q_tip = X[3:7, -1]
        return {
            "s": self._sample_arclengths(y),
            "r": S[0:3, :],
            "q": S[3:7, :],
            "alpha": S[7:7 + n - 1, :],
            "beta": S[7 + n - 1:, :],
            "tip_position": X[0:3, -1],
            "tip_quaternion": q_tip,
            "tip_tangent": eq.directors(q_tip)[2],
            "segment_ends": self._segment_ends(y),
        }

    def jacobi_determinant_expressions(self, X, y, p=None):
        """det G(s) of the Jacobi criterion (model/stability.py) at every backbone sample, as a
        CasADi row vector (1 x n_samples) of the nodes X and controls y: the discrete Jacobi
        fields of the model's own RK4 steps, integrated back from G(l_1) = I, dbeta(l_1) = 0.
        The stability margin is its minimum; rows det G(s_j) >= delta constrain it smoothly."""
        p = self.params if p is None else p
        bb = self.backbone_expressions(X, y, p)
        Z = ca.vertcat(bb["alpha"], bb["beta"])
        return stability.jacobi_determinants(Z, self._sample_steps(y), self._step_jacobians,
                                             self.n_tubes, p)

    def _sample_steps(self, y):
        """(k, h) of every RK4 sub-step from the base to the tip (between consecutive samples)."""
        steps = self.intervals_per_segment * self.substeps
        return [(k, L / steps) for k, L in self._intervals_along(y) for _ in range(self.substeps)]

    def _segment_ends(self, y):
        """Arclengths 0, L_N, L_N + L_{N-1}, ..., l_1 of the segment boundaries (row vector)."""
        ends = [0]
        for k in range(self.n_tubes, 0, -1):
            ends.append(ends[-1] + y[k - 1])
        return ca.horzcat(*ends)

    def _sample_arclengths(self, y):
        """Arclength of every sample (node 0 and each RK4 sub-step), row vector."""
        steps = self.intervals_per_segment * self.substeps
        s = [0]
        for k in range(self.n_tubes, 0, -1):
            s += [s[-1] + y[k - 1] * (i + 1) / steps for i in range(steps)]
            s[-1] = s[-steps - 1] + y[k - 1]
        return ca.horzcat(*s)

    # ---- numeric functions ---------------------------------------------------------------------

    def sweep_expressions(self, y, beta0, p=None):
        """Nodes (nx x n_nodes) of the forward sweep from x(0) = (7) with beta(0) = beta0, as
        CasADi expressions (single shooting: the base conditions and continuity hold exactly;
        y is an equilibrium iff the natural conditions beta(l_1) = nodes[-(N-1):, -1] vanish)."""
        return self._sweep_expr(y, beta0, self.params if p is None else p)

    @property
    def moment_scale(self) -> float:
        """K33_1 max|u_hat_1| [N m]: the scale that makes the twist moments beta dimensionless."""
        return self.robot.tubes[0].K33 * max(np.abs(self.robot.tubes[0].precurvature).max(), 1.0)

    def _sweep_expr(self, y, beta0, p):
        """Nodes (nx x n_nodes) of the forward sweep from x(0) = (7) with beta(0) = beta0."""
        x = ca.vertcat(eq.base_conditions(y, self.n_tubes), beta0)
        nodes = [x]
        for k, L in self._intervals_along(y):
            x = self._intervals[k - 1](x, L, p)[:, -1]
            nodes.append(x)
        return ca.horzcat(*nodes)

    def _numeric_setup(self, X, y):
        """Build, with p fixed, one Function ``_fk``: (y, beta0 guess) -> flat vector of the
        solved nodes, the backbone samples and the final shooting residual.

        The forward solve condenses the multiple-shooting residual onto its only free unknowns
        beta(0): the continuity and base rows are satisfied exactly by the sweep through the same
        RK4 interval maps, and Newton (exact AD Jacobian, inside CasADi) solves
        beta(l_1)(beta(0)) = 0, made dimensionless by K33_1 max|u_hat|. The returned nodes thus
        satisfy ``residual == 0`` to rounding; only N-1 unknowns need a linear solve.
        """
        p, nb = self.params, self.n_tubes - 1
        beta0 = ca.SX.sym("beta0", nb)
        nodes = self._sweep_expr(y, beta0, p)
        shoot = ca.Function("fk_shoot", [beta0, y], [nodes[7 + nb:, -1] / self.moment_scale])
        sweep = ca.Function("fk_sweep", [beta0, y], [nodes])
        self._guess = ca.Function("fk_guess", [y], [self._sweep_expr(y, ca.SX.zeros(nb), p)])
        bb = self.backbone_expressions(X, y, p)
        bb["jacobi_det"] = self.jacobi_determinant_expressions(X, y, p)
        self._backbone_keys = [("s", 1), ("r", 3), ("q", 4), ("alpha", nb), ("beta", nb),
                               ("segment_ends", 1), ("tip_tangent", 1), ("jacobi_det", 1)]
        backbone = ca.Function("fk_backbone", [X, y], [ca.vertcat(*[ca.vec(bb[k])
                                                                   for k, _ in self._backbone_keys])])
        yM, guess = ca.MX.sym("y", 2 * self.n_tubes), ca.MX.sym("beta0", nb)
        if nb:
            newton = ca.rootfinder("fk_newton", "newton", shoot, {
                "abstol": self.tol, "abstolStep": 1e-300, "max_iter": self.max_iter,
                "error_on_fail": False, "linear_solver": "csparse"})
            b0 = newton(guess, yM)
        else:
            b0 = guess
        XM = sweep(b0, yM)
        self._fk = ca.Function("fk", [yM, guess], [ca.vertcat(
            ca.vec(XM), backbone(XM, yM), ca.norm_inf(shoot(b0, yM)))])
        g = self._residual_expr(X, y, p)
        self._jacobians = ca.Function("fk_jac", [X, y], [ca.jacobian(g, ca.vec(X)),
                                                         ca.jacobian(g, y)])

    def _check_controls(self, y) -> np.ndarray:
        y = np.asarray(y, dtype=float).ravel()
        if y.size != 2 * self.n_tubes:
            raise KinematicsError(f"y must have 2N = {2 * self.n_tubes} entries, got {y.size}")
        if not np.all(np.isfinite(y)):
            raise KinematicsError(f"non-finite controls y = {y}")
        if np.any(y[:self.n_tubes] < 0):
            raise KinematicsError(f"negative segment lengths L = {y[:self.n_tubes]}")
        return y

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
        stable. A stable solve costs one CasADi call (the margin is part of it). Raises
        KinematicsError on bad input or if no equilibrium is found."""
        y = self._check_controls(y)
        guess = self._beta0_guess(X0, beta0)
        first = self._solve_from(y, guess[:, None])[0]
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

    @functools.lru_cache(maxsize=4)
    def _fk_map(self, m: int) -> ca.Function:
        """``_fk`` evaluated for m starts in one call."""
        return self._fk.map(m)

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

    def _solve_from(self, y, starts) -> list:
        """Newton from each column of ``starts`` ((N-1) x m) in one CasADi call: the Backbone
        of each start, or None where Newton did not converge."""
        m = starts.shape[1]
        fk = self._fk if m == 1 else self._fk_map(m)
        out = np.array(fk(np.repeat(y[:, None], m, axis=1), starts)).reshape(-1, m, order="F")
        return [self._make_backbone(o[:-1], y)
                if np.all(np.isfinite(o)) and o[-1] <= 1e3 * self.tol else None for o in out.T]

    def _make_backbone(self, flat, y) -> Backbone:
        """Split the flat output of ``_fk`` into a Backbone."""
        nX = self.nx * self.n_nodes
        X = flat[:nX].reshape((self.nx, self.n_nodes), order="F")
        parts, i = {}, nX
        for key, rows in self._backbone_keys:
            cols = {"segment_ends": self.n_tubes + 1, "tip_tangent": 3}.get(key, self.n_samples)
            parts[key] = flat[i:i + rows * cols].reshape((cols, rows))
            i += rows * cols
        dets = parts["jacobi_det"].ravel()
        return Backbone(s=parts["s"].ravel(), r=parts["r"], q=parts["q"], alpha=parts["alpha"],
                        beta=parts["beta"], segment_ends=parts["segment_ends"].ravel(),
                        tip_position=X[0:3, -1].copy(), tip_quaternion=X[3:7, -1].copy(),
                        tip_tangent=parts["tip_tangent"].ravel(), X=X, y=y,
                        jacobi_det=dets, stability_margin=float(dets.min()))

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
                 tol: float = 1e-12, max_iter: int = 25) -> KinematicsModel:
    """The process's one :class:`KinematicsModel` of ``robot`` (a frozen, hashable Robot) with
    these options, built on first use (at most 16 are kept, least recently used dropped).

    Safe to share between nodes and threads: a built model is never modified (its CasADi
    Functions and numbers are fixed at construction), and CasADi evaluates one Function from
    several threads at once, each call with its own work memory (the pinned wheel is built with
    CASADI_WITH_THREAD and CASADI_WITH_THREADSAFE_SYMBOLICS; test_kinematics checks concurrent
    solves against serial ones). sim_node and planner_node take their models from here, so the
    nodes of one process (composed, or the in-process tests) build each model once.
    """
    return _cached_model(robot, intervals_per_segment, substeps, tol, max_iter)


@functools.lru_cache(maxsize=16)
def _cached_model(*arguments) -> KinematicsModel:
    """The cache behind :func:`shared_model`, keyed by all its arguments in order (so that a
    default and the same value given by keyword are one key)."""
    return KinematicsModel(*arguments)
