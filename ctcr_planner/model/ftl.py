"""Follow-the-leader reference curve r(y_FTL, s) of eqs. (13)-(14), in closed form.

At a follow-the-leader configuration every relative angle alpha_i = theta_i - theta_1 is 0 or pi
(for planar precurvatures), so alpha stays constant, beta = 0 and every segment has the constant
Darboux vector u of eq. (5) (notes items 3-5): u_xy = sum K11_i R_z(alpha_i) u_hat_i,xy / sum K11_i,
u_z = u_hat_1,z. Each segment is then the arc R(s) = R(b) exp((s - b) [u]x) (a helix if u_z != 0),
the same formula for any alpha, so the curve is a CasADi expression of symbolic controls as well.
The innermost tube is extended indefinitely along its last arc, so the curve is defined for every
s >= 0 and the arclength projection (14) is the identity s' = s.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from . import equations as eq
from .robot import Robot

# Below (kappa s)^2 = TAYLOR_LIMIT the arc coefficients use their Taylor series (through z^4, error
# ~ z^5 / 11! < 1e-17); above it the closed forms lose at most 6 eps / z ~ 1e-13 to cancellation.
TAYLOR_LIMIT = 1e-2
# The series of sin(x)/x, (1 - cos x)/x^2 and (x - sin x)/x^3 in z = x^2.
_SERIES = tuple(tuple((-1) ** j / float(np.prod(np.arange(1, 2 * j + k + 1))) for j in range(5))
                for k in (1, 2, 3))


def _polynomial(coefficients, z):
    """sum_j coefficients[j] z^j by Horner's rule."""
    value = coefficients[-1]
    for c in coefficients[-2::-1]:
        value = c + z * value
    return value


def arc_coefficients(z):
    """(sin x / x, (1 - cos x) / x^2, (x - sin x) / x^3) with x^2 = z >= 0, smooth at z = 0.

    The closed form is evaluated at max(z, TAYLOR_LIMIT) so that neither branch of the ``if_else``
    (nor its derivative) divides by zero.
    """
    taylor = z < TAYLOR_LIMIT
    x = ca.sqrt(ca.if_else(taylor, TAYLOR_LIMIT, z))
    closed = (ca.sin(x) / x, 2 * ca.sin(x / 2) ** 2 / x**2, (x - ca.sin(x)) / x**3)
    return tuple(ca.if_else(taylor, _polynomial(series, z), exact)
                 for series, exact in zip(_SERIES, closed))


def _hat(u):
    return ca.vertcat(ca.horzcat(0, -u[2], u[1]), ca.horzcat(u[2], 0, -u[0]),
                      ca.horzcat(-u[1], u[0], 0))


def _arc_basis(u):
    """[u]x and the 3 x 3 matrix (e3, [u]x e3, [u]x^2 e3) in which an arc's displacement lives."""
    K = _hat(u)
    Ke3 = K[:, 2]
    return K, ca.horzcat(ca.DM([0, 0, 1]), Ke3, ca.mtimes(K, Ke3))


def _displacement(basis, kappa2, s):
    """int_0^s exp(sigma [u]x) e3 dsigma = s e3 + s^2 (1 - cos x)/x^2 [u]x e3
    + s^3 (x - sin x)/x^3 [u]x^2 e3, x^2 = |u|^2 s^2 = kappa2 s^2, in the basis of :func:`_arc_basis`
    (or its rotated image)."""
    _, b, c = arc_coefficients(kappa2 * s**2)
    return ca.mtimes(basis, ca.vertcat(s, s**2 * b, s**3 * c))


def arc(u, s):
    """Rotation exp(s [u]x) (Rodrigues) and body-frame displacement int_0^s exp(sigma [u]x) e3
    dsigma of an arc of constant Darboux vector u; any sign of s, smooth in u at u = 0."""
    K, basis = _arc_basis(u)
    kappa2 = ca.sumsqr(u)
    a, b, _ = arc_coefficients(kappa2 * s**2)
    rotation = ca.DM.eye(3) + s * a * K + s**2 * b * ca.mtimes(K, K)
    return rotation, _displacement(basis, kappa2, s)


def segment_rates(robot: Robot, y, k: int, params=None):
    """(u, torsion rates (alpha', beta') of (6)) in segment S_k of configuration y with beta = 0.

    The rates are those of eq. (6) / notes item 4 at q = identity, so u_j = 2 (B_j q) . q' of (3).
    y is FTL if all torsion rates vanish (then alpha is constant and u is the constant curvature).
    ``params``: the tubes' parameter vector p (``equations.param_size``; symbolic for a curve of
    any robot with N tubes), else the robot's.
    """
    n = robot.n_tubes
    x = ca.vertcat(0, 0, 0, 0, 0, 0, 1, eq.base_conditions(y, n)[7:], ca.DM.zeros(n - 1))
    dx = eq.rhs(x, robot.params() if params is None else params, n, k)
    q = np.array([0, 0, 0, 1.0])
    return ca.vertcat(*[2 * ca.dot(Bj @ q, dx[3:7]) for Bj in eq.B]), dx[7:]


@functools.lru_cache(maxsize=64)
def _torsion_rates(robot: Robot, k: int) -> ca.Function:
    """y -> the torsion rates of :func:`segment_rates` in S_k, built once per robot (a request's
    check then costs microseconds, not the milliseconds of building ``equations.rhs``)."""
    y = ca.SX.sym("y", 2 * robot.n_tubes)
    return ca.Function(f"ftl_torsion_rates_S{k}", [y], [segment_rates(robot, y, k)[1]])


def check_follow_the_leader(robot: Robot, y, tol: float = 1e-9) -> np.ndarray:
    """Numeric y as a float array; ValueError unless it is 2N finite numbers with L >= 0 and a
    follow-the-leader configuration (alpha' = beta' = 0 with beta = 0 in every segment, eq. 6)."""
    n = robot.n_tubes
    y = np.asarray(y, dtype=float).ravel()
    if y.size != 2 * n or not np.all(np.isfinite(y)) or np.any(y[:n] < 0):
        raise ValueError(f"y_ftl must be 2N = {2 * n} finite numbers with L >= 0, got {y}")
    scale = tol * max(1.0, np.abs(robot.params()).max())
    for k in range(n, 0, -1):
        rates = np.array(_torsion_rates(robot, k)(y)).ravel()
        if np.abs(rates).max(initial=0.0) > scale:
            raise ValueError(f"y_ftl = {y.tolist()} is not a follow-the-leader configuration "
                             f"(torsion derivatives {rates.tolist()} in segment S_{k})")
    return y


def nearest_follow_the_leader(robot: Robot, y) -> np.ndarray:
    """The follow-the-leader configuration of the lengths of y: each relative rotation
    theta_i - theta_1 rounded to the nearest multiple of pi (planar precurvatures, notes item 5),
    theta_1 and the lengths kept. The planner's default y_FTL of (13) when a request gives none:
    the FTL insertion that ends where the planned motion ends (its terminal configuration)."""
    n = robot.n_tubes
    y = np.asarray(y, dtype=float).ravel().copy()
    relative = y[n + 1:] - y[n]
    y[n + 1:] = y[n] + np.pi * np.round(relative / np.pi)
    return y


def ftl_position_function(robot: Robot, symbolic_params: bool = False) -> ca.Function:
    """Function('ftl_position', [s, y_ftl], [r]): the curve of (13)-(14) at a scalar s >= 0; with
    ``symbolic_params`` [s, y_ftl, p] -> r for any robot of N tubes, p its parameter vector.

    Segments from the base S_N, ..., S_1 with the arcs of :func:`arc`, starting at r(0) = 0 with
    R(0) = R_z(theta_1) (q(0) of eq. 7, notes item 1); the last arc continues beyond l_1. The data
    of the segment containing s (the last one starting at or before s: start, origin, |u|^2 and the
    rotated displacement basis) are selected by steps [s >= start] (the starts do not decrease),
    then one arc is evaluated: r is differentiable in s and y_ftl, and C1 across the boundaries.
    """
    n = robot.n_tubes
    s, y = ca.SX.sym("s"), ca.SX.sym("y_ftl", 2 * n)
    p = ca.SX.sym("p", eq.param_size(n)) if symbolic_params else robot.params()
    c, t = ca.cos(y[n]), ca.sin(y[n])
    R = ca.vertcat(ca.horzcat(c, -t, 0), ca.horzcat(t, c, 0), ca.horzcat(0, 0, 1))
    start, origin, segments = 0, ca.DM.zeros(3), []
    for k in range(n, 0, -1):
        u = segment_rates(robot, y, k, p)[0]
        segments.append(ca.vertcat(start, origin, ca.sumsqr(u), ca.vec(ca.mtimes(R, _arc_basis(u)[1]))))
        rotation, displacement = arc(u, y[k - 1])
        origin, R, start = origin + ca.mtimes(R, displacement), ca.mtimes(R, rotation), start + y[k - 1]
    segment = segments[0]
    for earlier, later in zip(segments, segments[1:]):
        segment = segment + (s >= later[0]) * (later - earlier)
    start, origin, kappa2, basis = segment[0], segment[1:4], segment[4], ca.reshape(segment[5:], 3, 3)
    r = origin + _displacement(basis, kappa2, s - start)
    if symbolic_params:
        return ca.Function("ftl_position", [s, y, p], [r], ["s", "y_ftl", "p"], ["r"])
    return ca.Function("ftl_position", [s, y], [r], ["s", "y_ftl"], ["r"])


class FollowTheLeaderCurve:
    """r(y_FTL, s) for s >= 0: piecewise constant-curvature arcs, the last one extended.

    ``y_ftl`` is numeric (checked by :func:`check_follow_the_leader`, ValueError if not FTL) or a
    CasADi SX/MX 2N-vector (not checked: whoever supplies its value must check it).
    ``position(s)`` accepts a float, a numpy array (returns (n, 3), or (3,) for a scalar) or a
    CasADi SX/MX scalar or row vector (returns 3 x n, differentiable in s and y_ftl); a symbolic
    y_ftl gives a symbolic result for any s. ``casadi_function`` is :func:`ftl_position_function`.
    ``params``: a symbolic parameter vector p of the tubes (with a symbolic y_ftl): the curve of
    any robot with the robot's N, e.g. in compiled code shared by robots (``ocp/node_blocks.py``).
    """

    def __init__(self, robot: Robot, y_ftl, tol: float = 1e-9, params=None):
        self.robot = robot
        self.symbolic = isinstance(y_ftl, (ca.SX, ca.MX))
        if params is not None and not self.symbolic:
            raise ValueError("symbolic params need a symbolic y_ftl (a numeric one is checked "
                             "against the robot's own parameters)")
        self.y = y_ftl if self.symbolic else check_follow_the_leader(robot, y_ftl, tol)
        self.casadi_function = ftl_position_function(robot, params is not None)
        self._params = [] if params is None else [params]

    def position(self, s):
        if self.symbolic or isinstance(s, (ca.SX, ca.MX)):
            s = ca.vec(s).T if isinstance(s, (ca.SX, ca.MX)) else ca.DM(np.ravel(s)).T
            return self.casadi_function.map(s.numel())(s, self.y, *self._params)
        s_arr = np.asarray(s, dtype=float)
        r = np.array(self.casadi_function.map(s_arr.size)(s_arr.ravel()[None, :], self.y)).T
        return r[0] if s_arr.ndim == 0 else r
