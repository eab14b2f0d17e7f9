"""Kinematics vs the independent scipy shooting reference (test/reference_bvp.py), and the observed
order of convergence of the RK4 multiple-shooting discretisation."""

from pathlib import Path

import numpy as np
import pytest

from ctcr_planner.model import KinematicsModel, load_robot, shared_model
from reference_bvp import reference_solve

ROBOTS = Path(__file__).resolve().parents[1] / "config" / "robots"


def random_configs(robot, count, seed, l_range=(0.02, 0.07)):
    """Non-planar configurations within the length bounds, total length ~0.06-0.2 m, where
    these short tubes have a unique stable equilibrium (notes item 8)."""
    rng = np.random.default_rng(seed)
    n = robot.n_tubes
    ys = []
    while len(ys) < count:
        L = rng.uniform(*l_range, n)
        if robot.lengths_feasible(L):
            ys.append(np.concatenate([L, rng.uniform(-np.pi, np.pi, n)]))
    return ys


def assert_matches_reference(model, y, tol=1e-6):
    ref = reference_solve(model.robot, y)
    b = model.solve(y)
    tip_err = np.abs(b.tip_position - ref["tip_position"]).max()
    assert tip_err < tol, f"tip error {tip_err:.3g} m at y = {y.tolist()}"
    # the whole backbone, against the reference's dense output in each segment
    for sol in ref["solutions"]:
        inside = (b.s >= sol.t[0]) & (b.s <= sol.t[-1])
        r_ref = sol.sol(b.s[inside])[:3].T
        assert np.abs(b.r[inside] - r_ref).max() < tol
    # the tangent d3 = R e3 (third column of the reference's rotation matrix)
    assert np.abs(b.tip_tangent - ref["tip_R"][:, 2]).max() < tol
    return tip_err


@pytest.fixture(scope="module")
def table1_model():
    return shared_model(load_robot(ROBOTS / "table1.yaml"))


def test_table1_random_configurations_match_reference(table1_model):
    robot = table1_model.robot
    errors = [assert_matches_reference(table1_model, y) for y in random_configs(robot, 20, seed=3)]
    print(f"\nTable 1 robot, 20 random configurations: max tip error vs scipy {max(errors):.2e} m")


def test_paper_initial_configuration_matches_reference(table1_model):
    # section 6, y(0) in SI (notes items 9 and 10): L = (0.04, 0.06, 0.05) m
    assert_matches_reference(table1_model, np.array([0.04, 0.06, 0.05, 0.5, 3.64, 3.84]))


@pytest.mark.parametrize("name, count", [("one_tube", 3), ("two_tubes", 5), ("four_tubes", 5)])
def test_other_tube_counts_match_reference(name, count):
    model = shared_model(load_robot(ROBOTS / f"{name}.yaml"))
    errors = [assert_matches_reference(model, y)
              for y in random_configs(model.robot, count, seed=11, l_range=(0.015, 0.05))]
    print(f"\n{name}: max tip error vs scipy {max(errors):.2e} m")


@pytest.mark.parametrize("zero", [[0], [1], [2], [0, 2]])
def test_zero_length_segments_match_reference(table1_model, zero):
    y = np.array([0.05, 0.04, 0.045, 0.3, 2.0, -1.7])
    y[zero] = 0.0
    assert_matches_reference(table1_model, y)


def test_mesh_refinement_order_is_four():
    robot = load_robot(ROBOTS / "table1.yaml")
    y = np.array([0.06, 0.07, 0.06, 0.4, 2.5, -2.0])
    tip_ref = reference_solve(robot, y)["tip_position"]
    substeps = [1, 2, 4, 8]
    errors = [np.linalg.norm(KinematicsModel(robot, intervals_per_segment=1, substeps=m)
                             .solve(y).tip_position - tip_ref) for m in substeps]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    print("\nRK4 steps/segment, tip error [m], observed order:")
    for m, e, o in zip(substeps, errors, [np.nan, *orders]):
        print(f"  {m:2d}  {e:.3e}  {o:.2f}")
    assert errors[-1] < 1e-7
    assert np.all((orders > 3.6) & (orders < 4.6)), orders
