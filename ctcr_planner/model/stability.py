"""Elastic stability of an equilibrium: the Jacobi (conjugate point) criterion of issue 16.

Unloaded, the torsion part z = (alpha_2..alpha_N, beta_2..beta_N) of the BVP (6)-(7) (notes
item 4) is a Hamiltonian system of its own, independent of r and q::

    alpha' = B beta + (u_hat_i,z - u_hat_1,z),   beta' = grad V(alpha),
    B = diag(1/K33_i) + 1 1^T / K33_1,
    V = -(1 / (2 sum K11)) |sum_i K11_i R_z(alpha_i) u_hat_i,xy|^2,

with sums over the tubes present in the segment (alpha_1 = 0; planar precurvatures give
V = -(1/(2 sum K11)) sum_ij K11_i K11_j kappa_i kappa_j cos(alpha_i - alpha_j)). Its linearisation,
the Jacobi equation, is d(dalpha)/ds = B dbeta, d(dbeta)/ds = C(s) dalpha with C = Hessian of V.
Here B and C are not coded by hand: they are the blocks of the CasADi Jacobian of the torsion rows
of ``equations.rhs`` (:func:`torsion_jacobian`), so they hold for any precurvature.

Let G(s) = d alpha(s) / d alpha(l_1) along the perturbations with dbeta(l_1) = 0 (the natural
conditions (7) perturbed), i.e. the Jacobi fields integrated backwards from the tip with
G(l_1) = I, dbeta(l_1) = 0. The equilibrium is stable iff det G(s) > 0 on [0, l_1]; the number of
zeros of det G on [0, l_1) is the number of unstable directions (Gilbert, Hendrick, Webster,
IEEE T-RO 32(1) 2016; Ha, Park, Dupont, IEEE TBME 63(6) 2016). The *stability margin* is
min_s det G(s): dimensionless, 1 for uncoupled tubes, 0 at a fold (snap), < 0 unstable.

Segments: as in the model, the alpha_i, beta_i of a tube absent beyond its end are frozen, so
their rows of the Jacobi equation vanish there. G then stays block triangular with an identity
block for the absent tubes, det G equals the determinant of the reduced G of the tubes present,
and G and dbeta are continuous across segment boundaries (the natural condition beta_i(l_i) = 0
of an inner tube end is carried to the tip by the frozen beta_i). Between the tip and the end of
tube 2 only tube 1 is present and det G = 1.

Discretisation: the Jacobi equation of the *discretised* model, on its RK4 grid. The torsion
rows of one RK4 step form a map z_{j+1} = Phi_j(z_j) of their own; with M_j = dPhi_j/dz (exact,
by AD) the discrete Jacobi fields satisfy W_j = M_j^{-1} W_{j+1}, W = [G; dbeta], W_tip = [I; 0].
This converges to the continuous G with the model's order h^4.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from . import equations as eq


def torsion_size(n_tubes: int) -> int:
    """Number of torsion states 2 (N - 1): alpha_2..alpha_N, beta_2..beta_N."""
    return 2 * (n_tubes - 1)


def torsion_rhs(z, p, n_tubes: int, k: int):
    """d z / ds in segment S_k: the torsion rows of ``equations.rhs`` (notes item 4), which do
    not depend on r or q (they are evaluated here at r = 0, q = identity)."""
    x = ca.vertcat(0, 0, 0, 0, 0, 0, 1, z)
    return eq.rhs(x, p, n_tubes, k)[7:]


def torsion_jacobian(n_tubes: int, k: int) -> ca.Function:
    """(z, p) -> A = d torsion_rhs / d z in segment S_k, by AD. A = [[0, B], [C, 0]] with B the
    compliance matrix and C the Hessian of V of the module docstring (rows of absent tubes 0)."""
    z = ca.SX.sym("z", torsion_size(n_tubes))
    p = ca.SX.sym("p", eq.param_size(n_tubes))
    return ca.Function(f"torsion_jacobian_S{k}", [z, p],
                       [ca.jacobian(torsion_rhs(z, p, n_tubes, k), z)])


@functools.cache
def torsion_rk4_step(n_tubes: int, k: int) -> ca.Function:
    """(z, h, p) -> Phi(z): one RK4 step of length h of the torsion rows in segment S_k, the same
    stages as the model's RK4 (the torsion rows of its step, which do not depend on r or q)."""
    z, h = ca.SX.sym("z", torsion_size(n_tubes)), ca.SX.sym("h")
    p = ca.SX.sym("p", eq.param_size(n_tubes))
    rhs = ca.Function("torsion_rhs", [z, p], [torsion_rhs(z, p, n_tubes, k)])
    k1 = rhs(z, p)
    k2 = rhs(z + h / 2 * k1, p)
    k3 = rhs(z + h / 2 * k2, p)
    k4 = rhs(z + h * k3, p)
    return ca.Function(f"torsion_rk4_step_S{k}", [z, h, p],
                       [z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])


def rk4_step_jacobian(n_tubes: int, k: int) -> ca.Function:
    """(z, h, p) -> M = d Phi / d z of one RK4 step of length h of the torsion rows in segment
    S_k (:func:`torsion_rk4_step`): the tangent map of the model's discrete torsion sweep."""
    step = torsion_rk4_step(n_tubes, k)
    z, h, p = step.sx_in()
    return ca.Function(f"rk4_step_jacobian_S{k}", [z, h, p], [ca.jacobian(step(z, h, p), z)])


def jacobi_back_step(step_jacobian: ca.Function, z, h, p, W):
    """One step of the backward sweep: W_j = M_j^{-1} W_{j+1} with M_j = step_jacobian(z_j, h, p)
    (:func:`rk4_step_jacobian`), and det G_j = det W_j[:N-1, :]."""
    W = ca.solve(step_jacobian(z, h, p), W)
    return W, ca.det(W[:W.shape[1], :])


@functools.cache
def jacobi_back_step_function(n_tubes: int, k: int) -> ca.Function:
    """:func:`jacobi_back_step` of S_k as one SX Function (z, h, p, W) -> (W_j, det G_j), for
    sweeps that call it (MX) instead of inlining it."""
    nz, nb = torsion_size(n_tubes), n_tubes - 1
    z, h, W = ca.SX.sym("z", nz), ca.SX.sym("h"), ca.SX.sym("W", nz, nb)
    p = ca.SX.sym("p", eq.param_size(n_tubes))
    return ca.Function(f"jacobi_back_step_S{k}", [z, h, p, W],
                       list(jacobi_back_step(rk4_step_jacobian(n_tubes, k), z, h, p, W)))


def jacobi_determinants(Z, steps, back_step, n_tubes: int):
    """det G at every sample, as a CasADi row vector (1 x n_samples).

    Z: torsion states at the samples s_0 = 0 < s_1 < ... < s_n = l_1 (nz x (n+1)), the model's
    RK4 sub-steps from the base to the tip; steps: (k, h) of the step from s_j to s_{j+1};
    back_step(k, z_j, h, W_{j+1}) -> (W_j, det G_j): :func:`jacobi_back_step` of S_k (inlined, or
    a call of :func:`jacobi_back_step_function`). Backwards from W = [I; 0] at the tip (det 1).
    """
    nb = n_tubes - 1
    if nb == 0:
        return ca.DM.ones(1, len(steps) + 1)
    W = ca.vertcat(ca.DM.eye(nb), ca.DM.zeros(nb, nb))
    dets = [ca.det(W[:nb, :])]
    for j in range(len(steps) - 1, -1, -1):
        k, h = steps[j]
        W, det = back_step(k, Z[:, j], h, W)
        dets.append(det)
    return ca.horzcat(*dets[::-1])


def beta0_bound(robot, exposed_lengths) -> np.ndarray:
    """|beta_i(0)| <= l_i K11_i |u_hat_i,xy| max_j |u_hat_j,xy| for i = 2..N [N m]: beta_i' is
    bounded by that product (|grad V|_i, module docstring) where tube i is present and
    beta_i(l_i) = 0, so every equilibrium has beta(0) in this box (the multi-start range)."""
    uxy = np.array([np.hypot(*t.precurvature[:2]) for t in robot.tubes])
    K11 = np.array([t.K11 for t in robot.tubes])
    return np.asarray(exposed_lengths)[1:] * K11[1:] * uxy[1:] * uxy.max()
