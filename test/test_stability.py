"""Elastic stability (issue 16): the Jacobi criterion det G(s) > 0 of model/stability.py against
the two-tube closed form and an independent finite-element Hessian of the energy (fe_energy.py),
and forward kinematics that returns a stable equilibrium wherever one exists."""

from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid

from ctcr_planner.model import KinematicsModel, Robot, Tube, load_robot, shared_model
from ctcr_planner.model import stability
from fe_energy import FiniteElementEnergy
from reference_bvp import reference_solve

ROBOTS = Path(__file__).resolve().parents[1] / "config" / "robots"


def tube(K11, kappa, max_length, uhat=None):
    return Tube(K11=K11, K33=K11 / 1.3, precurvature=uhat or (kappa, 0.0, 0.0), max_length=max_length)


# Three tubes that snap: the high_curvature pair plus a third, stiffer tube.
HC3 = Robot((tube(0.01, 15.0, 0.2), tube(0.012, 20.0, 0.15), tube(0.014, 12.0, 0.08)), "hc3")


@pytest.fixture(scope="module")
def two_tubes():
    return shared_model(load_robot(ROBOTS / "two_tubes.yaml"))


@pytest.fixture(scope="module")
def high_curvature():
    return shared_model(load_robot(ROBOTS / "high_curvature.yaml"))


def opposed_coupling(robot) -> float:
    """c = kappa_1 kappa_2 K11_1 K11_2 / (K11_1 + K11_2) (1/K33_1 + 1/K33_2) [1/m^2] (issue 16)."""
    t1, t2 = robot.tubes
    return (t1.precurvature[0] * t2.precurvature[0] * t1.K11 * t2.K11 / (t1.K11 + t2.K11)
            * (1 / t1.K33 + 1 / t2.K33))


def straight_opposed(model, y):
    """The equilibrium with alpha = pi, beta = 0 along the backbone (one of ``equilibria``)."""
    b = next(b for b in model.equilibria(y) if np.abs(b.alpha - np.pi).max() < 1e-9)
    assert np.abs(b.beta).max() < 1e-12
    return b


def sign_changes(values) -> int:
    return int(np.sum(np.diff(np.sign(values)) != 0))


# ---- the Jacobi equation ----------------------------------------------------------------------

def test_jacobian_of_the_torsion_rows_is_compliance_and_hessian_of_the_potential():
    """A = [[0, B], [C, 0]] with B = diag(1/K33_i) + 1 1^T / K33_1 and C the Hessian of
    V = -|sum K11_i R_z(alpha_i) u_hat_i,xy|^2 / (2 sum K11), over the tubes present (numpy,
    precurvatures out of plane and with twist)."""
    rng = np.random.default_rng(3)
    robot = Robot(tuple(tube(K, 0, 0.2, tuple(rng.uniform(-9, 9, 3)))
                        for K in (0.01, 0.012, 0.014, 0.02)))
    n, nb = robot.n_tubes, robot.n_tubes - 1
    K11 = np.array([t.K11 for t in robot.tubes])
    K33 = np.array([t.K33 for t in robot.tubes])
    uxy = np.array([t.precurvature[:2] for t in robot.tubes])
    for k in range(1, n + 1):
        z = rng.uniform(-3, 3, 2 * nb)
        A = np.array(stability.torsion_jacobian(n, k)(z, robot.params()))
        m = k - 1                                         # tubes 2..k present
        B = np.diag(1 / K33[1:k]) + 1 / K33[0]
        alpha = np.concatenate([[0.0], z[:nb]])[:k]
        a = np.stack([np.cos(alpha) * uxy[:k, 0] - np.sin(alpha) * uxy[:k, 1],
                      np.sin(alpha) * uxy[:k, 0] + np.cos(alpha) * uxy[:k, 1]], axis=1)
        S, Ks = K11[:k] @ a, K11[:k].sum()
        C = -np.outer(K11[:k], K11[:k]) * (a @ a.T) / Ks + np.diag(K11[:k] * (a @ S)) / Ks
        expected = np.zeros((2 * nb, 2 * nb))
        expected[:m, nb:nb + m] = B
        expected[nb:nb + m, :m] = C[1:, 1:]
        assert np.abs(A - expected).max() < 1e-12 * max(1.0, np.abs(expected).max()), k
        # the RK4 step map that the margin uses has this tangent: M = I + h A + O(h^2)
        h = 1e-7
        M = np.array(stability.rk4_step_jacobian(n, k)(z, h, robot.params()))
        assert np.abs((M - np.eye(2 * nb)) / h - expected).max() < 1e-5 * max(
            1.0, np.abs(expected).max()), k


def test_margin_is_one_for_uncoupled_tubes():
    one = KinematicsModel(load_robot(ROBOTS / "one_tube.yaml")).solve([0.1, 0.4])
    straight = KinematicsModel(Robot((tube(0.01, 0.0, 0.3), tube(0.012, 0.0, 0.2))))
    b = straight.solve([0.1, 0.15, 0.0, 2.0])
    assert one.stability_margin == 1.0 and np.all(one.jacobi_det == 1.0)
    assert np.abs(b.jacobi_det - 1).max() < 1e-12 and b.stable


@pytest.mark.parametrize("L1, L2", [(0.0, 0.1), (0.05, 0.2), (0.02, 0.2175), (0.0, 0.2182),
                                    (0.1, 0.22)])
def test_margin_matches_the_two_tube_closed_form(two_tubes, L1, L2):
    """Straight-opposed branch (relative angle pi, overlap l_2 = L2): det G(s) =
    cos(sqrt(c) (l_2 - s)) for s <= l_2 and 1 beyond; Table 1's tubes 1-2: c = 52 1/m^2,
    L* = pi / (2 sqrt(c)) = 0.2178 m, so the last two overlaps are unstable."""
    c = opposed_coupling(two_tubes.robot)
    assert c == pytest.approx(52.0, rel=1e-12)
    assert np.pi / (2 * np.sqrt(c)) == pytest.approx(0.2178, abs=5e-5)
    b = straight_opposed(two_tubes, [L1, L2, 0.3, 0.3 + np.pi])
    closed = np.where(b.s <= L2, np.cos(np.sqrt(c) * (L2 - b.s)), 1.0)
    assert np.abs(b.jacobi_det - closed).max() < 1e-4
    assert b.stability_margin == pytest.approx(np.cos(np.sqrt(c) * L2), abs=1e-4)
    assert b.stable == (L2 < np.pi / (2 * np.sqrt(c)))


def test_margin_converges_to_the_closed_form_at_order_four(high_curvature):
    """c = 390 1/m^2, sqrt(c) h = 0.3 on the default grid: the discrete Jacobi fields of the RK4
    steps converge to the continuous det G with the model's order h^4."""
    c = opposed_coupling(high_curvature.robot)
    assert c == pytest.approx(390.0, rel=1e-12)
    errors = []
    for model in (high_curvature, KinematicsModel(high_curvature.robot, substeps=16)):
        b = straight_opposed(model, [0.05, 0.12, 0.0, np.pi])
        closed = np.where(b.s <= 0.12, np.cos(np.sqrt(c) * (0.12 - b.s)), 1.0)
        errors.append(np.abs(b.jacobi_det - closed).max())
        assert not b.stable
    assert errors[0] < 2e-4 and 12 < errors[0] / errors[1] < 20, errors


def test_margin_is_the_minimum_over_every_segment():
    """High-curvature pair plus a straight tube 3 at the base (S_3, 0.03 m). In S_2 det G is the
    two-tube closed form cos(sqrt(c) (l_2 - s)), which reaches -1 inside S_2 (sqrt(c) * 0.17 >
    pi) and rises again towards the base: the margin is that interior minimum, not det G(0)."""
    robot = Robot((tube(0.01, 15.0, 0.2), tube(0.012, 20.0, 0.2), tube(0.014, 0.0, 0.1)))
    model = KinematicsModel(robot, substeps=32)
    c = 390.0
    y = [0.0, 0.17, 0.03, 0.0, np.pi, 0.7]
    b = next(b for b in model.equilibria(y) if np.abs(b.alpha[:, 0] - np.pi).max() < 1e-9)
    in_s2 = (b.s >= 0.03) & (b.s <= 0.2)
    closed = np.cos(np.sqrt(c) * (0.2 - b.s[in_s2]))
    assert np.abs(b.jacobi_det[in_s2] - closed).max() < 1e-4
    assert b.stability_margin == pytest.approx(closed.min(), abs=1e-4)
    assert b.stability_margin < -0.99 and b.jacobi_det[0] > b.stability_margin + 0.1


@pytest.mark.parametrize("robot, y", [
    (load_robot(ROBOTS / "high_curvature.yaml"), [0.05, 0.12, 0.0, 3.0]),
    (load_robot(ROBOTS / "high_curvature.yaml"), [0.05, 0.12, 0.0, 2.5]),
    (HC3, [0.03, 0.05, 0.06, 0.0, 3.0, 0.3]),
], ids=["2 tubes, opposed", "2 tubes, band edge", "3 tubes"])
def test_margin_sign_and_index_agree_with_a_finite_element_hessian(robot, y):
    """Every equilibrium found: the FE energy of the absolute angles (fe_energy.py), Newton from
    the model's solution to its own equilibrium, then the Hessian. Stable (margin > 0) iff the
    Hessian is positive definite; the number of zeros of det G = the number of negative
    eigenvalues (unstable directions)."""
    model = shared_model(robot)
    fe = FiniteElementEnergy(robot, y)
    found = model.equilibria(y)
    assert any(b.stable for b in found) and not all(b.stable for b in found)
    n, K33_1 = robot.n_tubes, robot.tubes[0].K33
    for b in found:
        # tube 1's twist psi_1' = u_z = u_hat_1,z - sum beta / K33_1 (notes item 4)
        psi1 = y[n] + cumulative_trapezoid(robot.tubes[0].precurvature[2]
                                           - b.beta.sum(axis=1) / K33_1, b.s, initial=0)
        guess = fe.unknowns_from_relative(b.s, b.alpha, psi1)
        u = fe.equilibrium(guess)
        assert np.abs(u - guess).max() < 0.02          # the same equilibrium
        eigenvalues = np.linalg.eigvalsh(fe.gradient_and_hessian(u)[1])
        assert abs(b.stability_margin) > 0.1
        assert (eigenvalues[0] > 0) == b.stable, (b.stability_margin, eigenvalues[:3])
        assert np.sum(eigenvalues < 0) == sign_changes(b.jacobi_det)


# ---- forward kinematics returns a stable equilibrium ------------------------------------------

def test_fk_returns_a_stable_equilibrium_across_the_snapping_band(high_curvature):
    """Two tubes with precurvatures 15 and 20 1/m overlapping 0.12 m: three equilibria (one
    unstable) over about 22 % of the relative rotations. Newton from beta(0) = 0 lands on the
    unstable one inside the band; solve must return a stable one at every rotation."""
    rotations = np.linspace(0, 2 * np.pi, 36, endpoint=False)
    several = 0
    for theta in rotations:
        y = np.array([0.05, 0.12, 0.4, 0.4 + theta])
        found = high_curvature.equilibria(y)
        several += len(found) > 1
        assert len(found) in (1, 3) and sum(b.stable for b in found) == len(found) - len(found) // 3
        b = high_curvature.solve(y)
        assert b.stable, theta
        assert any(np.abs(b.X - o.X).max() < 1e-9 for o in found if o.stable)
    assert 0.18 <= several / rotations.size <= 0.27


@pytest.mark.parametrize("theta", [2.6, np.pi])
def test_equilibria_are_those_of_an_independent_multi_start(high_curvature, theta):
    """scipy shooting (reference_bvp) from a grid of beta(0) finds the same equilibria."""
    y = np.array([0.05, 0.12, 0.0, theta])
    robot = high_curvature.robot
    found = np.sort([high_curvature.beta0(b)[0] for b in high_curvature.equilibria(y)])
    bound = stability.beta0_bound(robot, [0.17, 0.12])[0]
    ref = []
    for start in np.linspace(-bound, bound, 7):
        try:
            ref.append(reference_solve(robot, y, rtol=1e-9, atol=1e-12,
                                       beta0_guess=np.array([start]))["beta0"][0])
        except RuntimeError:
            pass
    ref = np.unique(np.round(ref, 7))
    assert len(found) == 3 and len(ref) == 3
    assert np.abs(found - ref).max() < 1e-3 * high_curvature.moment_scale   # discretisation


def test_fk_returns_the_stable_equilibrium_nearest_the_guess(high_curvature):
    y = np.array([0.05, 0.12, 0.0, np.pi])
    found = high_curvature.equilibria(y)
    stable = [b for b in found if b.stable]
    assert len(stable) == 2 and found[-1].stability_margin < 0   # most stable first
    for b in stable:
        again = high_curvature.solve(y, beta0=high_curvature.beta0(b) * 0.9)
        assert np.abs(again.X - b.X).max() < 1e-9
        assert np.abs(high_curvature.solve(y, X0=b.X).X - b.X).max() < 1e-9
    nearest = min(stable, key=lambda b: abs(high_curvature.beta0(b)[0] - 1e-4))
    assert np.abs(high_curvature.solve(y, beta0=[1e-4]).X - nearest.X).max() < 1e-9


@pytest.mark.parametrize("relative", [3.14, np.pi])
def test_fk_is_stable_in_the_table1_band(relative):
    """Table 1, tube 2 exposed 0.22 m > L* = 0.2178 m, tube 3 retracted: three equilibria for
    theta_2 - theta_1 within about 0.015 rad of pi; Newton from beta(0) = 0 finds the unstable
    one (margin -0.012 at 3.14)."""
    model = shared_model(load_robot(ROBOTS / "table1.yaml"))
    y = np.array([0.05, 0.22, 0.0, 0.0, relative, 0.0])
    found = model.equilibria(y)
    assert len(found) == 3 and sum(b.stable for b in found) == 2
    assert model.solve(y).stable


def test_a_stable_solve_does_not_search(monkeypatch):
    """The margin comes with the one Newton call; equilibria() runs only after a landing on an
    unstable equilibrium (or a failure)."""
    model = shared_model(load_robot(ROBOTS / "table1.yaml"))
    monkeypatch.setattr(KinematicsModel, "equilibria", lambda *_: pytest.fail("searched"))
    b = model.solve([0.04, 0.06, 0.05, 0.5, 3.64, 3.84])
    assert 0 < b.stability_margin <= 1 and b.jacobi_det[-1] == 1.0
