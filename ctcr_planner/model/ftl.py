"""Follow-the-leader reference curve r(y_FTL, s) of eqs. (13)-(14), in closed form.

At a follow-the-leader configuration every relative angle alpha_i = theta_i - theta_1 is 0 or pi
(for planar precurvatures), so alpha stays constant, beta = 0 and every segment has the constant
Darboux vector u of eq. (5) (notes item 5): a circular arc (a helix if u_z != 0). The innermost
tube is extended indefinitely along its last arc, so the curve is defined for every s >= 0 and
the arclength projection (14) is the identity s' = s.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from . import equations as eq
from .robot import Robot


def _hat(u):
    return np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])


def _rotation(u, s):
    """exp(s [u]x) by Rodrigues' formula."""
    kappa = np.linalg.norm(u)
    if kappa * abs(s) < 1e-12:
        return np.eye(3) + s * _hat(u)
    K = _hat(u / kappa)
    return np.eye(3) + np.sin(kappa * s) * K + (1 - np.cos(kappa * s)) * K @ K


def _arc_displacement(u, s):
    """Body-frame displacement int_0^s exp(sigma [u]x) e3 dsigma (casadi or numeric s)."""
    e3 = np.array([0.0, 0.0, 1.0])
    ue3, uue3 = np.cross(u, e3), np.cross(u, np.cross(u, e3))
    kappa = float(np.linalg.norm(u))
    if kappa < 1e-9:
        c1, c2 = s**2 / 2, s**3 / 6
    else:
        c1 = (1 - ca.cos(kappa * s)) / kappa**2
        c2 = (s - ca.sin(kappa * s) / kappa) / kappa**2
    return ca.vertcat(*[s * e3[i] + c1 * ue3[i] + c2 * uue3[i] for i in range(3)])


class FollowTheLeaderCurve:
    """r(y_FTL, s) for s >= 0: piecewise constant-curvature arcs, the last one extended.

    ``position(s)`` accepts a float, a numpy array (returns (n, 3)) or a CasADi SX/MX scalar or
    row vector (returns 3 x n, differentiable: the pieces are joined by ``if_else``).
    ``casadi_function`` is the Function('ftl_position', [s], [r]) of a scalar s.
    """

    def __init__(self, robot: Robot, y_ftl, tol: float = 1e-9):
        n = robot.n_tubes
        self.robot = robot
        self.y = y = np.asarray(y_ftl, dtype=float).ravel()
        if y.size != 2 * n or not np.all(np.isfinite(y)) or np.any(y[:n] < 0):
            raise ValueError(f"y_ftl must be 2N = {2 * n} finite numbers with L >= 0, got {y}")
        self.segment_ends = np.concatenate([[0.0], np.cumsum(y[:n][::-1])])
        self.curvatures = [self._segment_curvature(k, tol) for k in range(n, 0, -1)]
        s = ca.SX.sym("s")
        self.casadi_function = ca.Function("ftl_position", [s], [self._position_expr(s)])

    def _segment_curvature(self, k: int, tol: float) -> np.ndarray:
        """Constant Darboux vector of segment S_k, eq. (5); checks that the configuration is FTL
        (alpha' = beta' = 0 with beta = 0, eq. 6 / notes item 4)."""
        n = self.robot.n_tubes
        p = self.robot.params()
        x = ca.vertcat(0, 0, 0, 0, 0, 0, 1, eq.base_conditions(self.y, n)[7:], np.zeros(n - 1))
        dx = np.array(eq.rhs(x, p, n, k)).ravel()
        if np.abs(dx[7:]).max() > tol * max(1.0, np.abs(p).max()):
            raise ValueError(f"y_ftl = {self.y.tolist()} is not a follow-the-leader configuration "
                             f"(torsion derivatives {dx[7:].tolist()} in segment S_{k})")
        # q = identity, so q' = 1/2 (u1 B1 + u2 B2 + u3 B3) q gives u_j = 2 (B_j q) . q'.
        q = np.array([0, 0, 0, 1.0])
        return np.array([2 * (Bj @ q) @ dx[3:7] for Bj in eq.B])

    def _position_expr(self, s):
        th1 = self.y[self.robot.n_tubes]
        R = np.array([[np.cos(th1), -np.sin(th1), 0], [np.sin(th1), np.cos(th1), 0], [0, 0, 1]])
        r0 = np.zeros(3)
        pieces = []
        for u, b0, b1 in zip(self.curvatures, self.segment_ends[:-1], self.segment_ends[1:]):
            pieces.append(r0 + ca.mtimes(R, _arc_displacement(u, s - b0)))
            r0 = r0 + R @ np.array(ca.DM(_arc_displacement(u, b1 - b0))).ravel()
            R = R @ _rotation(u, b1 - b0)
        expr = pieces[-1]
        for piece, b1 in zip(pieces[-2::-1], self.segment_ends[-2:0:-1]):
            expr = ca.if_else(s < b1, piece, expr)
        return expr

    def position(self, s):
        if isinstance(s, (ca.SX, ca.MX)):
            return self.casadi_function.map(s.numel())(ca.vec(s).T)
        s_arr = np.asarray(s, dtype=float)
        r = np.array(self.casadi_function.map(s_arr.size)(s_arr.ravel()[None, :])).T
        return r[0] if s_arr.ndim == 0 else r
