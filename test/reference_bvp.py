"""Independent scipy reference for the CTCR equilibrium BVP (6)-(7), for tests and bench only.

Deliberately written differently from ctcr_planner.model: rotation matrix R (9 states, R' = R [u]x,
r' = R e3) instead of quaternions, arclength s instead of normalised arclength, a state that holds
only the tubes present in each segment, beta_i(l_i) = 0 imposed at each tube's own end, adaptive
DOP853 (solve_ivp) per segment, and shooting on beta(0) with scipy.optimize.root.
Conventions from the project notes: R(0) = R_z(theta_1), alpha_i(0) = theta_i - theta_1,
u_xy = sum K11_i R_z(alpha_i) u_hat_i,xy / sum K11_i, torsion as in notes item 4.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import root


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s], [s, c]])


def _segment_rhs(robot, k):
    """d/ds of z = [r (3), R (9, row-major), alpha_2..alpha_k, beta_2..beta_k] with k tubes."""
    K11 = np.array([t.K11 for t in robot.tubes[:k]])
    K33 = np.array([t.K33 for t in robot.tubes[:k]])
    uh = np.array([t.precurvature for t in robot.tubes[:k]])

    def f(_s, z):
        R = z[3:12].reshape(3, 3)
        alpha = np.concatenate([[0.0], z[12:12 + k - 1]])
        beta_out = z[12 + k - 1:]
        u_xy = sum(K11[i] * _rz(alpha[i]) @ uh[i, :2] for i in range(k)) / K11.sum()
        u_z = uh[0, 2] - beta_out.sum() / K33[0]
        dalpha = beta_out / K33[1:] + beta_out.sum() / K33[0] + uh[1:, 2] - uh[0, 2]
        dbeta = np.empty(k - 1)
        for i in range(1, k):
            # beta_i' = dE/dalpha_i = -K11_i (u_xy - R_z u_hat_i) . (dR_z/dalpha u_hat_i)
            dRz = _rz(alpha[i]) @ np.array([[0.0, -1.0], [1.0, 0.0]])
            dbeta[i - 1] = -K11[i] * (u_xy - _rz(alpha[i]) @ uh[i, :2]) @ (dRz @ uh[i, :2])
        u = np.array([u_xy[0], u_xy[1], u_z])
        u_hat = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
        return np.concatenate([R[:, 2], (R @ u_hat).ravel(), dalpha, dbeta])

    return f


def _sweep(robot, y, beta0, rtol, atol, dense=False):
    """Integrate from the base with beta(0) = beta0. Returns (tip r, tip R, beta_i(l_i) list,
    list of dense solutions per segment)."""
    n = robot.n_tubes
    L, th = y[:n], y[n:]
    c, s = np.cos(th[0]), np.sin(th[0])
    R0 = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    z = np.concatenate([np.zeros(3), R0.ravel(), th[1:] - th[0], beta0])
    s0, ends, sols = 0.0, [], []
    for k in range(n, 0, -1):
        if L[k - 1] > 0:
            sol = solve_ivp(_segment_rhs(robot, k), (s0, s0 + L[k - 1]), z, method="DOP853",
                            rtol=rtol, atol=atol, dense_output=dense)
            if not sol.success:
                raise RuntimeError(sol.message)
            z = sol.y[:, -1]
            sols.append(sol)
        s0 += L[k - 1]
        if k > 1:
            ends.append(z[12 + k - 2 + k - 1])   # beta_k at s = l_k, leaves the state
            z = np.concatenate([z[:12 + k - 2], z[12 + k - 1:12 + 2 * (k - 1) - 1]])
    return z[:3], z[3:12].reshape(3, 3), np.array(ends[::-1]), sols


def reference_solve(robot, y, rtol=1e-11, atol=1e-13, beta0_guess=None):
    """Shooting on beta(0) from beta0_guess (default 0): returns dict tip_position, tip_R, beta0,
    solutions (dense, per segment)."""
    y = np.asarray(y, dtype=float)
    n = robot.n_tubes
    if n == 1:
        beta0 = np.zeros(0)
    else:
        scale = robot.tubes[0].K33 * np.abs(robot.tubes[0].precurvature).max()
        guess = np.zeros(n - 1) if beta0_guess is None else beta0_guess
        res = root(lambda b: _sweep(robot, y, b, rtol, atol)[2] / scale, guess, method="hybr", options={"xtol": 1e-12})
        if np.abs(res.fun).max() > max(1e-9, 10 * rtol):
            raise RuntimeError(f"reference shooting failed: {res.message}")
        beta0 = res.x
    r, R, _, sols = _sweep(robot, y, beta0, rtol, atol, dense=True)
    return {"tip_position": r, "tip_R": R, "beta0": beta0, "solutions": sols}
