"""Request validation, the time grid and the objective terms (10)-(16), without solves."""

import casadi as ca
import numpy as np
import pytest

from ctcr_planner.model import load_robot
from ctcr_planner.ocp import InvalidProblem, OrientationMode, PlanProblem, Weights
from ctcr_planner.ocp import objectives as obj
from ctcr_planner.ocp.grid import resample_in_time, trapezoid_weights
from ctcr_planner.ocp.problem import validate_problem

ROBOT = load_robot("config/robots/table1.yaml")
Y0 = np.array([0.04, 0.06, 0.05, 0.5, 3.64, 3.84])


def problem(**changes) -> PlanProblem:
    fields = dict(initial_controls=Y0, target_position=np.array([-0.04, 0.0, 0.1]),
                  weights=Weights(lambda0=400, lambda3=5), length_unit=0.1)
    fields.update(changes)
    return PlanProblem(**fields)


def test_valid_problem_passes_and_is_normalised():
    checked = validate_problem(problem(target_position=[-0.04, 0, 0.1]), ROBOT, 10)
    assert isinstance(checked.target_position, np.ndarray)


@pytest.mark.parametrize("changes, words", [
    (dict(initial_controls=np.r_[np.nan, Y0[1:]]), "NaN"),
    (dict(target_position=[0.0, np.inf, 0.1]), "NaN or inf"),
    (dict(weights=Weights(lambda0=-1.0)), "weights.lambda0"),
    (dict(weights=Weights(lambda3=np.nan)), "weights.lambda3"),
    (dict(initial_controls=np.r_[-0.01, Y0[1:]]), "length bounds"),
    (dict(initial_controls=np.r_[0.2, 0.1, 0.05, Y0[3:]]), "length bounds"),  # l_1 = 0.35 > 0.33
    (dict(initial_controls=Y0[:5]), "expected 6"),
    (dict(target_position=[0.0, 0.1]), "expected 3"),
    (dict(weights=Weights(lambda1=1.0), path_positions=np.zeros((0, 3))), "empty"),
    (dict(weights=Weights(lambda1=1.0)), "needs path_positions"),
    (dict(orientation_mode=OrientationMode.TANGENT, target_tangent=[0, 0, 2.0]), "unit"),
    (dict(orientation_mode=OrientationMode.FULL), "target_quaternion"),
    (dict(path_positions=[[0, 0, 0.1]], path_tangents=[[1.0, 1.0, 0]]), "unit"),
    (dict(cone_half_angle=0.3, cone_axis=[0, 0.5, 0.5]), "unit"),
    (dict(length_unit=0.0), "length_unit"),
    (dict(terminal_mode=3), "terminal_mode"),
    (dict(orientation_tolerance=0.0), "orientation_tolerance"),
    (dict(orientation_tolerance=np.pi), "orientation_tolerance"),
    (dict(weights=Weights(lambda2=1.0), reference_controls=Y0), "not a follow-the-leader"),
])
def test_invalid_requests_are_rejected_with_a_clear_message(changes, words):
    with pytest.raises(InvalidProblem, match=words):
        validate_problem(problem(**changes), ROBOT, 10)


@pytest.mark.parametrize("m", [0, -3, 2.5, True])
def test_number_of_intervals_must_be_a_positive_integer(m):
    with pytest.raises(InvalidProblem, match="m"):
        validate_problem(problem(), ROBOT, m)


def test_trapezoid_weights_and_resampling():
    w = trapezoid_weights(4)
    assert w == pytest.approx([0.125, 0.25, 0.25, 0.25, 0.125])
    assert resample_in_time(np.array([[0, 0, 0], [2.0, 4.0, 6.0]]), 2)[1] == pytest.approx([1, 2, 3])


def test_quaternion_penalty_is_sign_invariant_and_matches_the_paper_near_the_target():
    q_tar = np.array([0.0, 0.0, np.sin(0.3), np.cos(0.3)])
    small = np.array([0.0, 0.0, np.sin(0.3 + 1e-3), np.cos(0.3 + 1e-3)])   # rotation by 2e-3 rad
    value = float(obj.quaternion_penalty(small, q_tar))
    assert value == pytest.approx(float(obj.quaternion_penalty(-small, q_tar)))
    assert value == pytest.approx(np.sum((small - q_tar) ** 2), rel=1e-5)   # ||q - q_tar||^2 of (10)
    assert float(obj.quaternion_penalty(q_tar, q_tar)) == pytest.approx(0.0, abs=1e-15)


def test_swept_area_of_a_translated_straight_backbone_is_length_times_distance():
    s = np.linspace(0.0, 0.1, 11)
    before = np.vstack([np.zeros_like(s), np.zeros_like(s), s])
    after = before + np.array([[0.02], [0.0], [0.0]])
    area = float(obj.swept_area_between(ca.DM(before), ca.DM(after), 0.1, 1e-12))
    assert area == pytest.approx(0.1 * 0.02 / 0.1**2, rel=1e-9)   # in (0.1 m)^2
    sliding = before + np.array([[0.0], [0.0], [0.01]])            # motion along itself: no area
    assert float(obj.swept_area_between(ca.DM(before), ca.DM(sliding), 0.1, 1e-12)) == pytest.approx(0, abs=1e-9)


def test_ftl_deviation_of_a_parallel_offset_is_offset_times_length():
    s = np.linspace(0.0, 0.1, 11)[None, :]
    curve = np.vstack([np.zeros_like(s), np.zeros_like(s), s])
    value = float(obj.ftl_deviation_inner(ca.DM(s), ca.DM(curve + [[0.001], [0], [0]]), ca.DM(curve),
                                          0.1, 1e-9))
    assert value == pytest.approx(0.01 * 1.0, rel=1e-6)   # d = 0.01 unit over l = 1 unit
    assert float(obj.ftl_deviation_inner(ca.DM(s), ca.DM(curve), ca.DM(curve), 0.1, 1e-4)) == 0.0


def test_rate_regularisation_scales_lengths_by_the_unit():
    rates = np.array([[0.1], [0.0], [0.0], [1.0], [0.0], [0.0]])   # 0.1 m and 1 rad per unit time
    assert float(obj.rate_regularisation(rates, 3, 1, 0.1)) == pytest.approx(1.0 + 1.0)


def test_load_example_builds_the_kinematics_model_once_per_robot(monkeypatch):
    """Its model is the shared one of the planner's options: a sharing Planner reuses it."""
    from ctcr_planner.model import kinematics
    from ctcr_planner.ocp import Planner, examples

    first = examples.load_example("config/examples/6_3_reorient.yaml")

    def no_new_model(*args, **kwargs):
        raise AssertionError("load_example built another KinematicsModel for the same robot")

    monkeypatch.setattr(kinematics, "KinematicsModel", no_new_model)
    again = examples.load_example("config/examples/6_1_ftl_deviation.yaml", ["lambda2=50"])
    assert again.problem.weights.lambda2 == 50
    Planner(first.robot, intervals=2, share_builds=True)   # takes that model: builds none
