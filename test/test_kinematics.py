"""Kinematics model: closed forms, invariances, API contract, errors, AD derivatives, FTL curve."""

import threading
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from ctcr_planner.model import (FollowTheLeaderCurve, KinematicsError, KinematicsModel,
                                load_robot, shared_model)
from reference_bvp import reference_solve

ROBOTS = Path(__file__).resolve().parents[1] / "config" / "robots"
Y_PAPER = np.array([0.04, 0.06, 0.05, 0.5, 3.64, 3.84])               # section 6, y(0), SI
Y_FTL = np.array([0.04, 0.06, 0.05, 0.5, 0.5 + np.pi, 0.5 + np.pi])   # section 6, y_FTL, SI


@pytest.fixture(scope="module")
def robot():
    return load_robot(ROBOTS / "table1.yaml")


@pytest.fixture(scope="module")
def model(robot):
    return shared_model(robot)


def rotation_matrix(q):
    """Standard scalar-last quaternion -> rotation matrix (for checks; q need not be unit)."""
    x, y, z, w = q
    return np.array([[w*w + x*x - y*y - z*z, 2*(x*y - z*w), 2*(x*z + y*w)],
                     [2*(x*y + z*w), w*w - x*x + y*y - z*z, 2*(y*z - x*w)],
                     [2*(x*z - y*w), 2*(y*z + x*w), w*w - x*x - y*y + z*z]])


def rz(a):
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


def planar_closed_form(robot, y, s):
    """Piecewise circular arcs with the curvature of eq. (5) for precurvatures (kappa_i, 0, 0) and
    relative angles 0 or pi: segment S_k bends about d1 with c_k = sum K11_i kappa_i cos(alpha_i)
    / sum K11_i, in the plane of e3 and n = -d2(0) = (sin theta_1, -cos theta_1, 0)."""
    n = robot.n_tubes
    L, th = y[:n], y[n:]
    K11 = np.array([t.K11 for t in robot.tubes])
    kap = np.array([t.precurvature[0] for t in robot.tubes])
    cos_a = np.cos(th - th[0])
    out, s0, z, w, phi = [], 0.0, 0.0, 0.0, 0.0
    arcs = []
    for k in range(n, 0, -1):
        c = (K11[:k] * kap[:k] * cos_a[:k]).sum() / K11[:k].sum()
        arcs.append((s0, L[k - 1] if k > 1 else np.inf, c, z, w, phi))
        z += (np.sin(phi + c * L[k - 1]) - np.sin(phi)) / c
        w += (np.cos(phi) - np.cos(phi + c * L[k - 1])) / c
        phi += c * L[k - 1]
        s0 += L[k - 1]
    nvec = np.array([np.sin(th[0]), -np.cos(th[0]), 0.0])
    for si in np.atleast_1d(s):
        a0, La, c, z0, w0, p0 = next(a for a in arcs if si <= a[0] + a[1] + 1e-15)
        d = si - a0
        zz = z0 + (np.sin(p0 + c * d) - np.sin(p0)) / c
        ww = w0 + (np.cos(p0) - np.cos(p0 + c * d)) / c
        out.append(zz * np.array([0, 0, 1.0]) + ww * nvec)
    return np.array(out)


# ---- robot description --------------------------------------------------------------------------

def test_table1_yaml_is_si(robot):
    assert robot.n_tubes == 3
    assert np.allclose([t.K11 for t in robot.tubes], [1.0e-2, 1.2e-2, 1.4e-2], rtol=1e-12)
    assert np.allclose([t.K33 * 1.3 for t in robot.tubes], [1.0e-2, 1.2e-2, 1.4e-2], rtol=1e-12)
    assert np.allclose([t.precurvature for t in robot.tubes], [[5, 0, 0], [8, 0, 0], [10, 0, 0]])
    assert np.allclose(robot.max_lengths, [0.33, 0.22, 0.11])


def test_length_bounds_mean_exposed_tube_lengths(robot):
    A, ub = robot.length_bounds()
    assert A.shape == (6, 3) and ub.shape == (6,)
    assert robot.lengths_feasible([0.11, 0.11, 0.11])         # l = (0.33, 0.22, 0.11)
    assert not robot.lengths_feasible([0.0, 0.0, 0.12])       # l_3 = 0.12 > 0.11
    assert not robot.lengths_feasible([0.0, 0.12, 0.11])      # l_2 = 0.23 > 0.22
    assert not robot.lengths_feasible([0.1, -0.01, 0.05])     # L_2 < 0
    assert not robot.lengths_feasible([0.23, 0.0, 0.11])      # l_1 = 0.34 > 0.33


# ---- closed forms and invariances ----------------------------------------------------------------

@pytest.mark.parametrize("y", [
    Y_FTL,
    np.array([0.04, 0.06, 0.05, -1.2, -1.2, -1.2]),
    np.array([0.07, 0.02, 0.08, 2.0, 2.0 + np.pi, 2.0]),
    np.array([0.03, 0.0, 0.06, 0.0, np.pi, 3 * np.pi]),
])
def test_planar_configurations_are_circular_arcs(robot, y):
    fine = KinematicsModel(robot, substeps=16)
    b = fine.solve(y)
    assert np.abs(b.r - planar_closed_form(robot, y, b.s)).max() < 1e-9
    assert np.abs(b.beta).max() < 1e-12
    assert np.abs(b.alpha - (y[4:] - y[3])).max() < 1e-12


def test_rotating_all_tubes_rotates_backbone_about_e3(model):
    delta = 0.7
    b = model.solve(Y_PAPER)
    y2 = Y_PAPER.copy()
    y2[3:] += delta
    b2 = model.solve(y2)
    assert np.abs(b2.r - b.r @ rz(delta).T).max() < 1e-12
    for q, q2 in zip(b.q, b2.q):
        assert np.abs(rotation_matrix(q2) - rz(delta) @ rotation_matrix(q)).max() < 1e-12
    assert np.abs(b.r[-1] - b2.r[-1]).max() > 1e-2          # the tip did move


def test_quaternion_stays_unit_to_discretisation_accuracy(robot):
    y = np.array([0.07, 0.07, 0.07, 0.3, 2.4, -1.9])
    dev = [np.abs(np.linalg.norm(KinematicsModel(robot, substeps=m).solve(y).q, axis=1) - 1).max()
           for m in (2, 8)]
    assert dev[1] < 1e-8
    assert dev[1] < dev[0] / 50                            # shrinks like h^4 (factor 256)


def test_directors_are_the_paper_convention(model):
    """d3 = tip_tangent is the derivative of r (eq. 2c, r' = d3), and the quaternion frame is the
    standard scalar-last rotation (notes item 2) starting at R_z(theta_1) (notes item 1)."""
    b = model.solve(Y_PAPER)
    drds = (b.r[-1] - b.r[-3]) / (b.s[-1] - b.s[-3])      # central difference at sample -2
    assert np.abs(drds - rotation_matrix(b.q[-2])[:, 2]).max() < 1e-3
    assert np.abs(rotation_matrix(b.tip_quaternion)[:, 2] - b.tip_tangent).max() < 1e-14
    assert np.abs(rotation_matrix(b.q[0]) - rz(Y_PAPER[3])).max() < 1e-15


# ---- zero-length segments and tube counts ----------------------------------------------------

def test_zero_length_outer_segment_equals_robot_without_that_tube(model):
    two = shared_model(load_robot(ROBOTS / "two_tubes.yaml"))
    y3 = np.array([0.05, 0.07, 0.0, 0.3, 2.1, -1.0])
    b3, b2 = model.solve(y3), two.solve(np.array([0.05, 0.07, 0.3, 2.1]))
    assert np.abs(b3.tip_position - b2.tip_position).max() < 1e-13
    assert np.abs(b3.tip_quaternion - b2.tip_quaternion).max() < 1e-13


def test_only_innermost_tube_extended_is_a_single_arc(robot, model):
    y = np.array([0.08, 0.0, 0.0, 0.4, 1.0, 2.0])
    b = model.solve(y)
    assert np.abs(b.r - planar_closed_form(robot, y, b.s)).max() < 1e-8
    assert np.allclose(b.segment_ends, [0.0, 0.0, 0.0, 0.08])


@pytest.mark.parametrize("name", ["one_tube", "two_tubes", "table1", "four_tubes"])
def test_all_tube_counts_build_and_solve(name):
    m = shared_model(load_robot(ROBOTS / f"{name}.yaml"))
    n = m.n_tubes
    y = np.concatenate([np.full(n, 0.03), np.linspace(0.1, 2.0, n)])
    b = m.solve(y)
    assert m.nx == 7 + 2 * (n - 1)
    assert b.alpha.shape == (m.n_samples, n - 1) and b.r.shape == (m.n_samples, 3)
    assert np.isclose(b.s[-1], 0.03 * n) and np.isclose(b.segment_ends[-1], 0.03 * n)
    assert np.linalg.norm(b.r[-1]) > 0.02 * n


# ---- API contract used by the OCP layer ------------------------------------------------------

def test_residual_vanishes_at_solution_and_not_elsewhere(model):
    b = model.solve(Y_PAPER)
    g = np.array(model.residual(b.X, Y_PAPER, model.params)).ravel()
    assert g.shape == (model.nx * model.n_nodes,)
    assert np.abs(g).max() < 1e-13
    X = b.X.copy()
    X[model.nx - 1, 0] += 1e-4                        # perturb beta_N(0)
    assert np.abs(np.array(model.residual(X, Y_PAPER, model.params))).max() > 1e-6


def test_residual_is_smooth_at_zero_lengths(model):
    y = np.array([0.05, 0.0, 0.0, 0.3, 2.1, -1.0])
    X = model.solve(y).X
    Xs, ys = ca.MX.sym("X", *X.shape), ca.MX.sym("y", 6)
    jac = ca.Function("dg_dy", [Xs, ys], [ca.jacobian(model.residual(Xs, ys, model.params), ys)])
    Jy = np.array(jac(X, y))
    assert np.all(np.isfinite(Jy)) and np.abs(Jy[:, 1:3]).max() > 1e-3


@pytest.mark.parametrize("sym", [ca.SX, ca.MX])
def test_backbone_expressions_match_solve(model, sym):
    b = model.solve(Y_PAPER)
    X, y = sym.sym("X", model.nx, model.n_nodes), sym.sym("y", 6)
    e = model.backbone_expressions(X, y)
    keys = ["s", "r", "q", "tip_position", "tip_quaternion", "tip_tangent", "segment_ends"]
    f = ca.Function("bb", [X, y], [e[k] for k in keys])
    out = dict(zip(keys, (np.array(v) for v in f(b.X, Y_PAPER))))
    assert np.allclose(out["s"].ravel(), b.s, atol=1e-15)
    assert np.allclose(out["r"].T, b.r, atol=1e-15)
    assert np.allclose(out["q"].T, b.q, atol=1e-15)
    assert np.allclose(out["tip_position"].ravel(), b.r[-1], atol=1e-15)
    assert np.allclose(out["tip_quaternion"].ravel(), b.q[-1], atol=1e-15)
    assert np.allclose(out["tip_tangent"].ravel(), b.tip_tangent, atol=1e-15)
    assert np.allclose(out["segment_ends"].ravel(), [0, 0.05, 0.11, 0.15], atol=1e-15)


def test_warm_start_gives_the_same_solution(model):
    b1 = model.solve(Y_PAPER)
    y2 = Y_PAPER + np.array([0.002, -0.003, 0.001, 0.05, -0.04, 0.1])
    cold, warm = model.solve(y2), model.solve(y2, X0=b1.X)
    assert np.abs(cold.X - warm.X).max() < 1e-12
    assert np.abs(cold.tip_position - b1.tip_position).max() > 1e-4


def test_initial_guess_is_untwisted_sweep(model):
    X0 = model.initial_guess(Y_PAPER)
    assert X0.shape == (model.nx, model.n_nodes)
    assert np.all(X0[7 + 2:, 0] == 0)
    g = np.array(model.residual(X0, Y_PAPER, model.params)).ravel()
    assert np.abs(g[:-2]).max() < 1e-14 and np.abs(g[-2:]).max() > 1e-5   # only beta(l_1) off


# ---- errors ----------------------------------------------------------------------------------

@pytest.mark.parametrize("y", [
    [0.04, np.nan, 0.05, 0.5, 3.64, 3.84],
    [0.04, 0.06, 0.05, 0.5, np.inf, 3.84],
    [0.04, 0.06, 0.05, 0.5, 3.64],
    [0.04, -0.01, 0.05, 0.5, 3.64, 3.84],
])
def test_bad_controls_raise(model, y):
    with pytest.raises(KinematicsError):
        model.solve(y)


def test_non_convergence_raises(robot, model):
    with pytest.raises(KinematicsError, match="did not converge"):
        KinematicsModel(robot, max_iter=1).solve(Y_PAPER)
    X0 = model.initial_guess(Y_PAPER)
    X0[0, 0] = np.nan
    with pytest.raises(KinematicsError):
        model.solve(Y_PAPER, X0=X0)


def test_many_equilibria_give_the_stable_one(robot, model):
    """Section 6's lengths read in metres (notes item 10): 1.5 m, Newton from beta(0) = 0 does
    not converge and there are 13 equilibria, one of them stable (issue 16). solve returns that
    one; the independent scipy shooting confirms it from there."""
    y = np.array([0.4, 0.6, 0.5, 0.5, 3.64, 3.84])
    found = model.equilibria(y)
    assert len(found) >= 10 and [b.stable for b in found].count(True) == 1
    b = model.solve(y)
    assert b.stable and np.abs(b.X - found[0].X).max() < 1e-12
    ref = reference_solve(robot, y, beta0_guess=model.beta0(b))
    assert np.abs(ref["beta0"] - model.beta0(b)).max() < 1e-3 * model.moment_scale


# ---- derivatives ------------------------------------------------------------------------------

@pytest.mark.parametrize("y", [Y_PAPER, np.array([0.05, 0.04, 0.0, 0.3, 2.1, -1.0])])
def test_tip_jacobian_matches_finite_differences(model, y):
    J = model.tip_jacobian(y)
    h = 1e-6
    fd = np.empty((3, 6))
    for j in range(6):
        e = np.zeros(6)
        e[j] = h
        lo = y - e if y[j] - h >= 0 else y           # one-sided at L_k = 0
        fd[:, j] = (model.solve(y + e).tip_position - model.solve(lo).tip_position) / (
            h + (y[j] - lo[j]))
    tol = np.where(y - h >= 0, 1e-7, 1e-5)          # one-sided FD is only O(h)
    assert np.all(np.abs(J - fd).max(axis=0) < tol), np.abs(J - fd).max(axis=0)
    assert np.abs(J).max() > 0.1


# ---- follow-the-leader curve (13)-(14) ---------------------------------------------------------

def test_ftl_curve_matches_solve_on_the_robot(robot, model):
    ftl = FollowTheLeaderCurve(robot, Y_FTL)
    b = model.solve(Y_FTL)
    assert np.abs(ftl.position(b.s) - b.r).max() < 1e-9
    # notes item 10: FTL tip at about (-17.5, 32.1, 144.7) mm
    assert np.allclose(ftl.position(0.15), [-0.0175, 0.0321, 0.1447], atol=1e-4)


def test_ftl_curve_continues_along_the_last_arc(robot, model):
    ftl = FollowTheLeaderCurve(robot, Y_FTL)
    for extra in (0.01, 0.05):
        y = Y_FTL.copy()
        y[0] += extra                                 # the innermost tube extended further
        assert np.abs(ftl.position(0.15 + extra) - model.solve(y).tip_position).max() < 1e-9


@pytest.mark.parametrize("sym", [ca.SX, ca.MX])
def test_ftl_curve_is_differentiable(robot, sym):
    ftl = FollowTheLeaderCurve(robot, Y_FTL)
    s = sym.sym("s")
    r = ftl.position(s)
    dr = ca.Function("dr", [s], [ca.jacobian(r, s)])
    for si in (0.01, 0.05, 0.08, 0.12, 0.2):
        t = np.array(dr(si)).ravel()
        fd = (ftl.position(si + 1e-7) - ftl.position(si - 1e-7)) / 2e-7
        assert abs(np.linalg.norm(t) - 1) < 1e-12 and np.abs(t - fd).max() < 1e-7
    row = sym.sym("s", 1, 4)
    assert ftl.position(row).shape == (3, 4)


def test_ftl_rejects_non_planar_configuration(robot):
    with pytest.raises(ValueError, match="follow-the-leader"):
        FollowTheLeaderCurve(robot, Y_PAPER)


@pytest.mark.parametrize("y_ftl", [Y_FTL, [0.1, 0.0, 0.02, 0.3, 0.3, 0.3 + np.pi],
                                   [0.05, 0.05, 0.05, 1.0, 1.0 + np.pi, 1.0]])
def test_ftl_curve_with_symbolic_reference_matches_solve(robot, model, y_ftl):
    """One Function of (s, y_FTL): a symbolic reference evaluates to the numeric curve's values."""
    y_sym = ca.MX.sym("y_ftl", 6)
    s = np.linspace(0.0, 0.25, 26)
    r = ca.Function("r", [y_sym], [FollowTheLeaderCurve(robot, y_sym).position(s)])
    assert np.abs(np.array(r(y_ftl)).T - FollowTheLeaderCurve(robot, y_ftl).position(s)).max() < 1e-15
    b = model.solve(y_ftl)
    on_backbone = ca.Function("rb", [y_sym], [FollowTheLeaderCurve(robot, y_sym).position(b.s)])
    assert np.abs(np.array(on_backbone(y_ftl)).T - b.r).max() < 5e-9   # RK4 error of solve


def test_ftl_curve_of_symbolic_tube_parameters_is_each_robots_curve(robot, model):
    """With the tubes' parameters symbolic (compiled NLP blocks shared by robots), the curve at a
    robot's parameters is that robot's: Table 1 and a stiffer, more curved variant; a numeric
    y_FTL with symbolic parameters is refused (it is checked against the robot's own)."""
    y_sym, p_sym = ca.SX.sym("y_ftl", 6), ca.SX.sym("p", robot.params().size)
    s = np.linspace(0.0, 0.25, 11)
    curve = ca.Function("r", [y_sym, p_sym],
                        [FollowTheLeaderCurve(robot, y_sym, params=p_sym).position(s)])
    other = type(robot)(tubes=tuple(type(t)(2 * t.K11, t.K33, tuple(1.5 * c for c in t.precurvature),
                                            t.max_length) for t in robot.tubes))
    for each in (robot, other):
        expected = FollowTheLeaderCurve(each, Y_FTL).position(s)
        assert np.abs(np.array(curve(Y_FTL, each.params())).T - expected).max() < 1e-15
    assert np.abs(FollowTheLeaderCurve(other, Y_FTL).position(s)
                  - FollowTheLeaderCurve(robot, Y_FTL).position(s)).max() > 1e-3
    with pytest.raises(ValueError, match="symbolic params need a symbolic y_ftl"):
        FollowTheLeaderCurve(robot, Y_FTL, params=p_sym)


def test_ftl_curve_derivative_in_the_reference_matches_finite_differences(robot):
    y_sym, s = ca.SX.sym("y_ftl", 6), np.array([0.02, 0.07, 0.13, 0.2])
    r = ca.vec(FollowTheLeaderCurve(robot, y_sym).position(s))
    f = ca.Function("r", [y_sym], [r, ca.jacobian(r, y_sym)])   # the arc formulas hold for any y
    for y in (Y_FTL, np.array([0.0, 0.0, 0.0, 0.2, 0.2, 0.2 + np.pi])):
        fd = np.column_stack([np.array(f(y + h)[0] - f(y - h)[0]).ravel() / 2e-7
                              for h in 1e-7 * np.eye(6)])
        assert np.abs(np.array(f(y)[1]) - fd).max() < 1e-6


def test_ftl_curve_is_smooth_at_zero_curvature():
    """A straight segment (u = 0) is exact, and the derivative in y is finite there (Taylor branch)."""
    straight = load_robot(ROBOTS / "table1.yaml")
    straight = type(straight)(tubes=tuple(type(t)(t.K11, t.K33, (0.0, 0.0, 0.0), t.max_length)
                                          for t in straight.tubes))
    y_sym = ca.SX.sym("y_ftl", 6)
    r = FollowTheLeaderCurve(straight, y_sym).position(np.array([0.05, 0.2]))
    f = ca.Function("f", [y_sym], [r, ca.jacobian(ca.vec(r), y_sym)])
    value, jac = (np.array(v) for v in f(Y_FTL))
    assert np.abs(value.T - [[0, 0, 0.05], [0, 0, 0.2]]).max() < 1e-15 and np.all(np.isfinite(jac))


def run_in_threads(work, count: int = 3) -> None:
    """Run ``work(i)`` in ``count`` threads at once; re-raise the first exception."""
    errors = []

    def guarded(i):
        try:
            work(i)
        except BaseException as exc:   # noqa: BLE001 -- reported by the test thread
            errors.append(exc)
    threads = [threading.Thread(target=guarded, args=(i,)) for i in range(count)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    if errors:
        raise errors[0]


def test_the_casadi_build_evaluates_functions_from_several_threads():
    """shared_model relies on it: the pinned wheel's per-call work memory and locked symbolics."""
    flags = ca.CasadiMeta.compiler_flags().split()
    assert "-DCASADI_WITH_THREAD" in flags and "-DCASADI_WITH_THREADSAFE_SYMBOLICS" in flags, flags


def test_a_shared_model_is_one_per_robot_and_options_and_solves_from_threads_as_alone(robot):
    model = shared_model(robot)
    assert shared_model(load_robot(ROBOTS / "table1.yaml")) is model   # equal robots, one model
    assert shared_model(robot, substeps=8) is model is shared_model(robot, 1, 8)   # defaults given
    assert shared_model(robot, substeps=4) is not model
    assert (model.substeps, shared_model(robot, substeps=4).substeps) == (8, 4)
    rng = np.random.default_rng(3)
    controls = [np.r_[rng.uniform(0.01, 0.08, 3), rng.uniform(0, 2 * np.pi, 3)] for _ in range(60)]
    alone = [model.solve(y).r for y in controls]
    mismatches = []

    def solve_shuffled(i):
        for j in np.random.default_rng(i).permutation(len(controls)):
            if not np.array_equal(model.solve(controls[j]).r, alone[j]):
                mismatches.append(j)
    run_in_threads(solve_shuffled)
    assert not mismatches, mismatches
