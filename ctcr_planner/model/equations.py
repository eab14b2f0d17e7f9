"""The equilibrium ODEs (2)-(7) of the paper as CasADi expressions (generic in SX/MX).

State per node (uniform over all segments)::

    x = [r (3), q (4), alpha_2..alpha_N, beta_2..beta_N],   nx = 7 + 2 (N - 1)

q = (q1, q2, q3, q4) with q4 scalar (paper order). In a segment with k tubes present the
alpha_i, beta_i of the absent tubes i > k are frozen (derivative 0), so beta_i(l_i) = 0 of (7)
becomes beta_i(l_1) = 0 at the tip.

Parameters p = [K11_1..K11_N, K33_1..K33_N, u_hat_1 (3), ..., u_hat_N (3)] (see Robot.params).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

# The paper's B_j (section 2). B_j q is the quaternion product q (x) e_j (notes, item 2).
B = (np.array([[0, 0, 0, 1], [0, 0, 1, 0], [0, -1, 0, 0], [-1, 0, 0, 0]], float),
     np.array([[0, 0, -1, 0], [0, 0, 0, 1], [1, 0, 0, 0], [0, -1, 0, 0]], float),
     np.array([[0, 1, 0, 0], [-1, 0, 0, 0], [0, 0, 0, 1], [0, 0, -1, 0]], float))


def state_size(n_tubes: int) -> int:
    return 7 + 2 * (n_tubes - 1)


def directors(q):
    """Director frame d1, d2, d3 from the quaternion, eqs. (2a)-(2c)."""
    q1, q2, q3, q4 = q[0], q[1], q[2], q[3]
    d1 = ca.vertcat(q1**2 - q2**2 - q3**2 + q4**2, 2 * (q1 * q2 + q3 * q4), 2 * (q1 * q3 - q2 * q4))
    d2 = ca.vertcat(2 * (q1 * q2 - q3 * q4), -q1**2 + q2**2 - q3**2 + q4**2, 2 * (q2 * q3 + q1 * q4))
    d3 = ca.vertcat(2 * (q1 * q3 + q2 * q4), 2 * (q2 * q3 - q1 * q4), -q1**2 - q2**2 + q3**2 + q4**2)
    return d1, d2, d3


def param_size(n_tubes: int) -> int:
    """Length 5 N of the parameter vector p (K11, K33, u_hat per tube)."""
    return 5 * n_tubes


def split_params(p, n_tubes: int):
    """(K11 list, K33 list, u_hat list of 3-vectors) from the parameter vector p."""
    n = n_tubes
    K11 = [p[i] for i in range(n)]
    K33 = [p[n + i] for i in range(n)]
    uhat = [[p[2 * n + 3 * i + c] for c in range(3)] for i in range(n)]
    return K11, K33, uhat


def bending_curvature(alpha, K11, uhat, k: int):
    """u_x, u_y of eq. (5) with the sign of notes item 3:
    u_xy = sum_{i<=k} K11_i R_z(alpha_i) u_hat_i,xy / sum_{i<=k} K11_i, alpha_1 = 0."""
    ksum = sum(K11[:k])
    ux = sum(K11[i] * (ca.cos(alpha[i]) * uhat[i][0] - ca.sin(alpha[i]) * uhat[i][1])
             for i in range(k)) / ksum
    uy = sum(K11[i] * (ca.sin(alpha[i]) * uhat[i][0] + ca.cos(alpha[i]) * uhat[i][1])
             for i in range(k)) / ksum
    return ux, uy


def rhs(x, p, n_tubes: int, k: int):
    """dx/ds in a segment with tubes 1..k present: eqs. (2), (5), (6) with the torsion
    equations of notes item 4:

    u_z = u_hat_1,z - sum_{j=2..k} beta_j / K33_1,
    alpha_i' = beta_i / K33_i + sum_{j=2..k} beta_j / K33_1 + u_hat_i,z - u_hat_1,z,
    beta_i'  = K11_i (w_x u_hat_i,y - w_y u_hat_i,x),  w = R_z(alpha_i)^T u_xy,
    r' = d3,  q' = 1/2 sum_j u_j B_j q;   alpha_i' = beta_i' = 0 for absent tubes i > k.
    """
    n = n_tubes
    K11, K33, uhat = split_params(p, n)
    q = x[3:7]
    alpha = [0] + [x[7 + j] for j in range(n - 1)]
    beta = [0] + [x[7 + (n - 1) + j] for j in range(n - 1)]
    ux, uy = bending_curvature(alpha, K11, uhat, k)
    bsum = sum(beta[1:k])
    uz = uhat[0][2] - bsum / K33[0]
    dalpha, dbeta = [], []
    for i in range(1, n):
        if i < k:
            c, s = ca.cos(alpha[i]), ca.sin(alpha[i])
            wx, wy = c * ux + s * uy, -s * ux + c * uy
            dalpha.append(beta[i] / K33[i] + bsum / K33[0] + uhat[i][2] - uhat[0][2])
            dbeta.append(K11[i] * (wx * uhat[i][1] - wy * uhat[i][0]))
        else:
            dalpha.append(0)
            dbeta.append(0)
    dq = 0.5 * (ux * ca.mtimes(B[0], q) + uy * ca.mtimes(B[1], q) + uz * ca.mtimes(B[2], q))
    return ca.vertcat(directors(q)[2], dq, *dalpha, *dbeta)


def base_conditions(y, n_tubes: int):
    """Known part of x(0), eq. (7) with notes item 1: r(0) = 0,
    q(0) = (0, 0, sin(theta_1/2), cos(theta_1/2)), alpha_i(0) = theta_i - theta_1.
    Returns the first 7 + (N-1) entries of x(0) (beta(0) is unknown)."""
    n = n_tubes
    th = [y[n + i] for i in range(n)]
    return ca.vertcat(0, 0, 0, 0, 0, ca.sin(th[0] / 2), ca.cos(th[0] / 2),
                      *[th[i] - th[0] for i in range(1, n)])
