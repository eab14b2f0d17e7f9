"""Exact NLP derivatives (assembled block gradients, Jacobians, Hessians) against finite differences."""

import casadi as ca
import numpy as np
import pytest

from ctcr_planner.model import load_robot, shared_model
from ctcr_planner.model.primitives import Box, Capsule
from ctcr_planner.ocp import VolumeMeasure
from ctcr_planner.ocp.clearance import ClearanceSpec
from ctcr_planner.ocp.nlp import STABILITY_CURVATURE_FLOOR, TranscribedOcp, shared_transcription

ROBOT = load_robot("config/robots/table1.yaml")
MODEL = shared_model(ROBOT, intervals_per_segment=1, substeps=4)
Y_FTL = np.array([0.04, 0.06, 0.05, 0.5, 0.5 + np.pi, 0.5 + np.pi])
# Obstacles among the random backbones (lengths 0.06-0.15 m), so that the clearance rows' smooth
# minimum mixes both and the box's faces, edges and corners are all near some point.
OBSTACLES = [Box([0.01, 0.01, 0.07], [0.03, 0.02, 0.04], [0.2, 0.1, 0.3, 0.927]),
             Capsule([-0.03, 0.0, 0.05], [0.0, -0.03, 0.11], 0.01)]


def random_point(ocp: TranscribedOcp, rng):
    """A random (w, p) near feasible robots: lengths in bounds, states near their equilibria."""
    m, n = ocp.intervals, ROBOT.n_tubes
    Y = np.vstack([rng.uniform(0.02, 0.05, (n, m + 1)), rng.uniform(-np.pi, np.pi, (n, m + 1))])
    X = [MODEL.solve(y).X + 1e-3 * rng.standard_normal((MODEL.nx, MODEL.n_nodes)) for y in Y.T]
    w = ocp.variables.pack(Y, rng.standard_normal((2 * n, m)), X)
    tangents = rng.standard_normal((m + 1, 3))
    p = ocp.parameters.pack(
        {"weights": [400, 7, 50, 5], "path_orientation_weight": 0.3, "quaternion_weight": 0.2,
         "tangent_weight": 0.4, "unit": 0.1, "target_position": [-0.04, 0.0, 0.1],
         "target_quaternion": [0.1, 0.2, 0.3, 0.927], "target_tangent": [0.0, 0.6, 0.8],
         "cone_axis": [0.0, 0.0, 1.0], "reference_controls": Y_FTL, "distance_smoothing": 1e-4,
         **({"obstacles": ocp.clearance.pack(OBSTACLES, [])} if ocp.clearance else {})},
        rng.uniform(-0.05, 0.1, (m + 1, 3)), tangents / np.linalg.norm(tangents, axis=1, keepdims=True))
    return w, p


def central_differences(fun, w, h):
    columns = []
    for i in range(w.size):
        e = np.zeros_like(w)
        e[i] = h
        columns.append((np.asarray(fun(w + e)).ravel() - np.asarray(fun(w - e)).ravel()) / (2 * h))
    return np.column_stack(columns)


@pytest.fixture(scope="module", params=[(VolumeMeasure.FTL_DEVIATION, False),
                                        (VolumeMeasure.SWEPT_AREA, False),
                                        (VolumeMeasure.FTL_DEVIATION, True),
                                        (VolumeMeasure.FTL_DEVIATION, False, True),
                                        (VolumeMeasure.FTL_DEVIATION, False, False, ClearanceSpec(2))],
                ids=["ftl_deviation", "swept_area", "ftl_deviation-reach_rows",
                     "ftl_deviation-stability_rows", "ftl_deviation-clearance_rows"])
def ocp(request):
    return shared_transcription(MODEL, 2, *request.param)


def test_gradient_matches_finite_differences(ocp):
    w, p = random_point(ocp, np.random.default_rng(1))
    f = ca.Function("f", [ocp.nlp["x"], ocp.nlp["p"]], [ocp.nlp["f"]])
    exact = np.asarray(ocp.derivatives["grad_f"](w, p)[1]).ravel()
    fd = central_differences(lambda x: f(x, p), w, 1e-6).ravel()
    assert np.abs(exact).max() > 1.0   # not trivially zero
    assert np.abs(exact - fd).max() <= 1e-5 * max(1.0, np.abs(exact).max())


def test_the_derivative_functions_return_the_nlp_values(ocp):
    """grad_f and jac_g return f and g from their own blocks (issue 17): the NLP's f and g."""
    w, p = random_point(ocp, np.random.default_rng(5))
    values = ca.Function("values", [ocp.nlp["x"], ocp.nlp["p"]], [ocp.nlp["f"], ocp.nlp["g"]])
    f, g = (np.asarray(v).ravel() for v in values(w, p))
    f_with_gradient = np.asarray(ocp.derivatives["grad_f"](w, p)[0]).ravel()
    g_with_jacobian = np.asarray(ocp.derivatives["jac_g"](w, p)[0]).ravel()
    assert f.size == 1 and g.size == ocp.n_g and np.abs(g).max() > 1e-3
    np.testing.assert_allclose(f_with_gradient, f, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(g_with_jacobian, g, rtol=1e-13, atol=1e-13)


def test_constraint_jacobian_matches_finite_differences(ocp):
    w, p = random_point(ocp, np.random.default_rng(2))
    g = ca.Function("g", [ocp.nlp["x"], ocp.nlp["p"]], [ocp.nlp["g"]])
    exact = np.asarray(ca.DM(ocp.derivatives["jac_g"](w, p)[1]))
    fd = central_differences(lambda x: g(x, p), w, 1e-6)
    assert np.abs(exact - fd).max() <= 1e-6 * max(1.0, np.abs(exact).max())


def test_lagrangian_hessian_matches_finite_differences_of_the_gradient(ocp):
    rng = np.random.default_rng(3)
    w, p = random_point(ocp, rng)
    lam_f, lam_g = 0.7, rng.standard_normal(ocp.n_g)
    x = ca.MX.sym("x", w.size)
    _, grad = ocp.derivatives["grad_f"](x, p)
    _, jac = ocp.derivatives["jac_g"](x, p)
    lagrangian_gradient = ca.Function("lagrangian_gradient", [x], [lam_f * grad + jac.T @ lam_g])

    upper = np.asarray(ca.DM(ocp.derivatives["hess_lag"](w, p, lam_f, lam_g)))
    exact = upper + np.triu(upper, 1).T
    fd = central_differences(lagrangian_gradient, w, 1e-6)
    assert np.abs(exact - fd).max() <= 1e-5 * max(1.0, np.abs(exact).max())


def test_stability_rows_are_the_jacobi_determinants_and_have_derivatives():
    """The margin rows (issue 16) of node k are det G(s_j) of its state at the samples of S_3, S_2,
    and their Jacobian is not trivially zero (the finite-difference tests above then cover them)."""
    ocp = shared_transcription(MODEL, 2, VolumeMeasure.FTL_DEVIATION, False, True)
    assert ocp.stability_rows and ocp.rows["stability"].stop - ocp.rows["stability"].start == 8
    w, p = random_point(ocp, np.random.default_rng(4))
    g = np.asarray(ocp.derivatives["jac_g"](w, p)[0]).ravel()
    J = ocp.derivatives["jac_g"](w, p)[1]
    Y, _, X = ocp.variables.unpack(w)
    for k in range(ocp.intervals + 1):
        rows = slice(k * ocp.n_node_rows + ocp.rows["stability"].start,
                     k * ocp.n_node_rows + ocp.rows["stability"].stop)
        dets = np.asarray(MODEL.jacobi_determinant_expressions(ca.DM(X[k]), ca.DM(Y[:, k]))).ravel()
        np.testing.assert_allclose(g[rows], dets[:8], atol=1e-12)
        assert np.all(dets[8:] == 1.0)   # beyond tube 2: det G = 1, no rows needed
        assert np.abs(np.asarray(J[rows, :].full())).max() > 1e-3


@pytest.mark.parametrize("terminal, clearance", [(False, None), (True, ClearanceSpec(2))],
                         ids=["stability_rows", "reach-stability-clearance_rows"])
def test_a_node_with_negligible_stability_multipliers_gets_the_hessian_without_their_curvature(
        terminal, clearance):
    """The Hessian of the Lagrangian lam_f f + lam_g . g leaves out the stability rows'
    curvature at a node whose stability multipliers are all at most STABILITY_CURVATURE_FLOOR
    |lam_f| (the Hessian of those multipliers set to 0), and keeps it at a node with one above,
    node by node; with the reach and the clearance rows (before and after the stability rows)."""
    ocp = shared_transcription(MODEL, 2, VolumeMeasure.FTL_DEVIATION, terminal, True, clearance)
    rng = np.random.default_rng(5)
    w, p = random_point(ocp, rng)
    lam_f, lam_g = 0.7, rng.standard_normal(ocp.n_g)
    # the stability rows of node k, counted independently of ocp.rows: after the BVP residual,
    # the lengths, the cone row and the three reach rows (if any)
    start = MODEL.nx * MODEL.n_nodes + ROBOT.n_tubes + 1 + (3 if terminal else 0)
    rows = [k * ocp.n_node_rows + start + np.arange(ocp.n_stability_rows)
            for k in range(ocp.intervals + 1)]

    def hessian(multipliers):
        return np.asarray(ca.DM(ocp.derivatives["hess_lag"](w, p, lam_f, multipliers)))

    floor = STABILITY_CURVATURE_FLOOR * lam_f
    for k, scale in ((0, 1.0), (2, 1.1)):   # node 0 at the floor, node 2 above; node 1 large
        lam_g[rows[k]] = scale * floor * np.sign(rng.standard_normal(rows[k].size))
    zeroed = {k: lam_g.copy() for k in (0, 2)}
    for k, multipliers in zeroed.items():
        multipliers[rows[k]] = 0.0
    H = hessian(lam_g)
    tolerance = 1e-12 * np.abs(H).max()
    assert np.abs(H - hessian(zeroed[0])).max() <= tolerance
    assert np.abs(H - hessian(zeroed[2])).max() > 1e3 * tolerance
