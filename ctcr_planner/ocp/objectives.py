"""Objective terms (10)-(15) of section 4 as functions of CasADi expressions (SX or MX).

All functions take SI quantities and the objective's length unit ``unit`` [m] (a number or a
symbol): every length is divided by ``unit`` before it enters a term, so M1 and J1 are in unit^2,
J2 in unit^2 (the inner integral of (13) is an integral of a distance over arclength; (15) is an
area), and J3 mixes (unit per pseudo-time)^2 for the L rates with (rad per pseudo-time)^2 for the
theta rates (paper-notes, note 10).

Conventions (documented here, used everywhere):

* Quaternion target (10): ||q - q_tar||^2 depends on the sign of q although q and -q are the same
  frame. We use 1 - (q . q_tar)^2, which is smooth, sign invariant and equal to
  min(||q - q_tar||^2, ||q + q_tar||^2) = 2 (1 - |q . q_tar|) to second order at the optimum
  (both ~ phi^2 / 4 for a rotation angle phi), so lambda keeps the paper's meaning.
* Norms that vanish on the optimum's neighbourhood (the FTL distance of (13)-(14), the area
  density of (15)) are smoothed as sqrt(x^2 + eps^2) - eps (note 12): exact at 0, error <= eps.
* Time integrals use the trapezoid of section 5 for node quantities (J1, J2 of (13)); quantities
  that live on the intervals (the rates v_{k+1/2} of (18), the area swept between two nodes) are
  summed interval by interval, which is the exact integral of the piecewise linear interpolant.
"""

from __future__ import annotations

import casadi as ca


def smooth_norm(vector, eps):
    """sqrt(|vector|^2 + eps^2) - eps: a C-infinity surrogate of the Euclidean norm (note 12)."""
    return ca.sqrt(ca.sumsqr(vector) + eps**2) - eps


def position_penalty(tip_position, target_position, unit):
    """||r(y(1), l_1) - r_tar||^2 in unit^2, first term of (10) and (11)."""
    return ca.sumsqr((tip_position - target_position) / unit)


def quaternion_penalty(tip_quaternion, target_quaternion):
    """1 - (q . q_tar)^2, the sign-invariant form of ||q(y(1), l_1) - q_tar||^2 in (10)."""
    return 1 - ca.dot(tip_quaternion, target_quaternion) ** 2


def tangent_penalty(tip_tangent, target_tangent):
    """-d3(y(1), l_1) . n_tar, the orientation term of (11) (a zero target disables it)."""
    return -ca.dot(tip_tangent, target_tangent)


def final_penalty(tip_position, tip_quaternion, tip_tangent, target_position, target_quaternion,
                  target_tangent, quaternion_weight, tangent_weight, unit):
    """M1 of (10)/(11): position term + lambda_q (1 - (q.q_tar)^2) - lambda_t d3 . n_tar.

    The planner sets lambda_q = lambda for a full orientation target (10), lambda_t = lambda for a
    tangent target (11), and the other one to 0.
    """
    return (position_penalty(tip_position, target_position, unit)
            + quaternion_weight * quaternion_penalty(tip_quaternion, target_quaternion)
            + tangent_weight * tangent_penalty(tip_tangent, target_tangent))


def path_tracking_integrand(tip_position, tip_tangent, path_position, path_tangent, orientation_weight,
                            unit):
    """Integrand of J1 (12): ||r(y(t), l_1) - r_path(t)||^2 - lambda d3(y(t), l_1) . n_path(t)."""
    return (ca.sumsqr((tip_position - path_position) / unit)
            - orientation_weight * ca.dot(tip_tangent, path_tangent))


def trapezoid_along(values, arclengths):
    """Trapezoid rule over samples: sum_j (values_j + values_{j+1}) / 2 (s_{j+1} - s_j), row vectors."""
    return ca.sum2((values[:, :-1] + values[:, 1:]) * ca.diff(arclengths, 1, 1)) / 2


def ftl_deviation_inner(arclengths, positions, reference_positions, unit, eps):
    """Inner integral of (13): int_0^{l_1(t)} d(r_FTL(s), r(y(t), s)) ds by the trapezoid rule over
    the backbone samples, in unit^2.

    ``arclengths`` (1 x n) are the samples' arclengths s_j (functions of the moving L(t), so the
    upper limit l_1(t) moves with the controls); ``positions`` (3 x n) the backbone r(y(t), s_j);
    ``reference_positions`` (3 x n) the FTL curve at the same arclengths, which is the arclength
    projection (14) because both curves are parametrised by arclength from the common base point.
    The distance is smoothed: sqrt(d^2 + eps^2) - eps, eps in ``unit``.
    """
    n = positions.shape[1]
    distances = ca.horzcat(*[smooth_norm((positions[:, j] - reference_positions[:, j]) / unit, eps)
                             for j in range(n)])
    return trapezoid_along(distances, arclengths / unit)


def swept_area_between(positions_before, positions_after, unit, eps):
    """Area (15) swept by the backbone between two time nodes, in unit^2.

    The surface (j, t) -> r is approximated by quadrilaterals between consecutive backbone samples
    j, j+1 at the two nodes (samples sit at fixed fractions of every segment, so the surface is
    parametrised by (segment fraction, t)). A quadrilateral's area is 1/2 |a x b| with its
    diagonals a, b, the integral of the area density |d_s r x d_t r| (note 12) over a planar
    patch; in the limit of fine grids it does not depend on the parametrisation, since
    reparametrising s only adds a tangent component to d_t r, which drops out of the cross product. Smoothed as sqrt(x^2 + eps^2) - eps, eps in unit^2.
    """
    before = positions_before / unit
    after = positions_after / unit
    n = before.shape[1]
    return sum(smooth_norm(ca.cross(after[:, j + 1] - before[:, j], after[:, j] - before[:, j + 1]) / 2,
                           eps)
               for j in range(n - 1))


def rate_regularisation(rates, n_tubes: int, intervals: int, unit):
    """J3 = int_0^1 ||v(t)||^2 dt with v piecewise constant, v_{k+1/2} of (18), rates (2N x m).

    The L rates are measured in unit per pseudo-time, the theta rates in rad per pseudo-time.
    Each interval has length 1/m, so J3 = (1/m) sum_k ||v_{k+1/2}||^2 (exact for the piecewise
    linear y(t) of (18)).
    """
    length_rates = rates[:n_tubes, :] / unit
    angle_rates = rates[n_tubes:, :]
    return (ca.sumsqr(length_rates) + ca.sumsqr(angle_rates)) / intervals


def orientation_cosines(tip_quaternion, tip_tangent, target_tangent, target_quaternion):
    """(cos of the tip tangent's angle to n_tar, cos^2 of half the tip rotation's angle to q_tar):
    d3 . n_tar / |q|^2 and (q . q_tar)^2 / |q|^2 for a unit q_tar. The division by |q|^2 makes
    them exact for the discretised q, whose norm drifts from 1 by ~1e-5 along the RK4 steps (at a
    tolerance of 1 degree that drift alone would move the angle by 0.2 degrees)."""
    norm2 = ca.sumsqr(tip_quaternion)
    return ca.dot(tip_tangent, target_tangent) / norm2, ca.dot(tip_quaternion, target_quaternion) ** 2 / norm2


def tangent_cone_margin(tip_tangent, axis):
    """Path constraint (16) instance: d3 . axis, required >= cos(half angle) (a smooth cone on the
    tip tangent; d3 is a unit vector, so this is the angle bound without an arccos)."""
    return ca.dot(tip_tangent, axis)
