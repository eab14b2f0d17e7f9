"""sim_node as a physical check of elastic stability (issue 16): it follows the equilibrium by
continuation, reports the stability margin in execution_status, and reports a snap when the stable
branch it follows ends at a fold. On the high-curvature pair at full overlap (l_2 = 0.12 m),
turning tube 2 from a relative rotation of pi - 1 to pi + 1 crosses the fold at about pi + 0.705;
turning it the other way round to the same configuration does not. The fold and the tip jump are
checked against the finite-element energy (fe_energy.py) and the scipy reference (reference_bvp.py),
not against the model's own continuation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.parameter import Parameter
from scipy.integrate import cumulative_trapezoid

from ctcr_planner.model import load_robot, shared_model
from ctcr_planner.model.continuation import follow
from ctcr_planner.model.joints import controls_to_joints, joint_names
from ctcr_planner.msg import ExecutionStatus
from ctcr_planner.nodes.topics import QOS
from fe_energy import FiniteElementEnergy
from reference_bvp import reference_solve
from test_sim_faults import Sim, trajectory

ROBOT_FILE = Path(__file__).resolve().parents[1] / "config" / "robots" / "high_curvature.yaml"
ROBOT = load_robot(ROBOT_FILE)
START = np.array([0.05, 0.12, 0.0, np.pi - 1.0])
THROUGH_THE_FOLD = np.array([0.05, 0.12, 0.0, np.pi + 1.0])          # the short way, through pi
THE_OTHER_WAY_ROUND = np.array([0.05, 0.12, 0.0, np.pi + 1.0 - 2 * np.pi])   # the same robot
DURATION = 1.0


class HighCurvatureSim(Sim):
    """The in-process sim of test_sim_faults on the high-curvature robot, started at START, and
    the tip poses it publishes."""

    def __init__(self, ros, start=START):
        super().__init__(ros, [Parameter("robot_file", value=str(ROBOT_FILE)),
                               Parameter("initial_controls", value=[float(v) for v in start])])
        self.tips: list[PoseStamped] = []
        self.user.create_subscription(PoseStamped, "tip_pose", self.tips.append, QOS["tip_pose"])

    def turn_to(self, controls) -> ExecutionStatus:
        """Execute the straight line of joints from the current state to ``controls`` over
        DURATION (constant rates), and return the final status."""
        here = self.node.joints.copy()
        there = controls_to_joints(np.asarray(controls, float), ROBOT.n_tubes)
        rate = (there - here) / DURATION
        return self.send(trajectory([0.0, DURATION], [here, there], [rate, 0 * rate],
                                    names=joint_names(ROBOT.n_tubes)))

    def tip(self) -> np.ndarray:
        """The next tip_pose position."""
        count = len(self.tips)
        assert self.ros.spin_until(lambda: len(self.tips) > count)
        p = self.tips[-1].pose.position
        return np.array([p.x, p.y, p.z])


def fe_state(fe, backbone):
    """FE unknowns (absolute angles) of a model equilibrium, as in test_stability."""
    psi1 = backbone.y[2] - cumulative_trapezoid(backbone.beta.sum(axis=1) / ROBOT.tubes[0].K33,
                                                backbone.s, initial=0)
    return fe.unknowns_from_relative(backbone.s, backbone.alpha, psi1)


def along(y, x_from: float, x_to: float, steps: int = 90):
    """The model's equilibrium at relative rotation pi + x_to, followed in small warm-started
    steps from the one at y (relative rotation pi + x_from) at fixed lengths."""
    model = shared_model(ROBOT)
    backbone = model.solve(y)
    for x in np.linspace(x_from, x_to, steps):
        backbone = model.solve([0.05, 0.12, 0.0, np.pi + x], X0=backbone.X)
    return backbone


def test_the_branch_of_the_start_ends_at_a_fold_between_pi_plus_070_and_072():
    """Independent of the model's continuation: the finite-element energy has minima next to the
    branch of the start at pi + 0.68 and pi + 0.70 (Hessian positive definite, its smallest
    eigenvalue falling towards 0), and at pi + 0.72 FE Newton from there finds no equilibrium
    nearby."""
    branch = along(START, -1.0, 0.68)   # the model's branch of the start
    u, smallest = None, []
    for x in (0.68, 0.70):
        fe = FiniteElementEnergy(ROBOT, [0.05, 0.12, 0.0, np.pi + x], elements_per_metre=400.0)
        u = fe.equilibrium(fe_state(fe, branch) if u is None else u)
        smallest.append(np.linalg.eigvalsh(fe.gradient_and_hessian(u)[1])[0])
    assert 0 < smallest[1] < 0.7 * smallest[0]
    past = FiniteElementEnergy(ROBOT, [0.05, 0.12, 0.0, np.pi + 0.72], elements_per_metre=400.0)
    try:
        jump = np.abs(past.equilibrium(u) - u).max()
    except RuntimeError:   # FE Newton finds nothing from there
        jump = np.inf
    assert jump > 1.0
    # one equilibrium at each end of the turn (the model's multi-start, which test_stability checks
    # against scipy's): no other branch to stay on there
    model = shared_model(ROBOT)
    assert len(model.equilibria(START)) == len(model.equilibria(THROUGH_THE_FOLD)) == 1


def test_a_single_step_across_the_fold_is_still_a_snap_at_the_fold():
    """From pi + 0.6 to pi + 1.0 in one step Newton lands directly on the other stable branch (its
    beta(0) jumps): follow halves the step down to the fold, which the FE energy puts between
    pi + 0.70 and pi + 0.72 (test above), and reports the snap there."""
    model = shared_model(ROBOT)
    start = along(START, -1.0, 0.6)
    end = np.array([0.05, 0.12, 0.0, np.pi + 1.0])
    jumped = model.newton(end, model.beta0(start))
    assert jumped is not None and jumped.stable   # a stable equilibrium: no failure to see
    followed = follow(model, start, end, steps=1)
    assert len(followed.snaps) == 1
    assert 0.70 < followed.snaps[0].controls[3] - np.pi < 0.72
    assert followed.snaps[0].before.stability_margin < 0.05   # within 0.4 mrad of the fold


def test_the_margin_crossing_zero_leaves_the_branch_where_the_closed_form_says():
    """Straight-opposed (relative rotation pi) and extending tube 2: the planar equilibrium goes
    on existing but loses its stability at the critical overlap L* = pi / (2 sqrt(c)) = 0.0795 m
    (det G(0) = cos(sqrt(c) l_2), issue 16). Followed from 0.07 to 0.09 m, the robot leaves it
    there for one of the two twisted stable branches: a snap at L*, and a stable end state."""
    t1, t2 = ROBOT.tubes
    c = (15.0 * 20.0 * t1.K11 * t2.K11 / (t1.K11 + t2.K11) * (1 / t1.K33 + 1 / t2.K33))
    critical = np.pi / (2 * np.sqrt(c))
    model = shared_model(ROBOT)
    start = model.solve([0.05, 0.07, 0.0, np.pi])
    assert np.abs(start.alpha - np.pi).max() < 1e-9      # the planar one, the only one there
    followed = follow(model, start, [0.05, 0.09, 0.0, np.pi])
    assert len(followed.snaps) == 1
    assert followed.snaps[0].controls[1] == pytest.approx(critical, abs=2e-4)
    assert followed.backbone.stable and min(followed.margins) >= 0
    assert np.abs(followed.backbone.alpha - np.pi).max() > 0.1   # twisted now


def reference_tip(y, model_guess) -> np.ndarray:
    """The scipy reference tip of the equilibrium near the model's ``model_guess``."""
    model = shared_model(ROBOT)
    return reference_solve(ROBOT, y, beta0_guess=model.beta0(model_guess))["tip_position"]


def test_turning_through_the_fold_reports_one_snap_with_its_tip_jump(ros):
    sim = HighCurvatureSim(ros)
    assert sim.statuses[-1].stability_margin == pytest.approx(1.0)
    final = sim.turn_to(THROUGH_THE_FOLD)
    assert final.state == ExecutionStatus.STATE_SUCCEEDED, final.message   # the joints arrived
    assert final.snap_count == 1 and "snapped 1 time" in final.message, final.message
    # the jump: from the branch's end (the fold, ~pi + 0.71) to the other branch, there
    model = shared_model(ROBOT)
    fold = 0.709   # pi + 0.7097: the model's fold
    on_branch = along(START, -1.0, fold)             # the branch the robot was on, at its end
    landing = along(THROUGH_THE_FOLD, 1.0, fold)     # the branch of the end, back to there
    assert np.abs(on_branch.X - landing.X).max() > 0.5   # two branches
    y = on_branch.y
    expected = np.linalg.norm(reference_tip(y, landing) - reference_tip(y, on_branch))
    assert final.snap_tip_jump == pytest.approx(expected, abs=5e-3) and expected > 0.15
    # the margin fell towards the fold, on stable equilibria only (every continuation step)
    assert 0 < final.lowest_stability_margin < 0.05, final.lowest_stability_margin
    assert final.stability_margin == pytest.approx(1.0)          # far from the fold again
    # the robot is on the one equilibrium there is at the end
    end = shared_model(ROBOT).solve(THROUGH_THE_FOLD)   # the only equilibrium there
    np.testing.assert_allclose(sim.tip(), reference_tip(THROUGH_THE_FOLD, end), atol=1e-4)


def test_turning_the_other_way_round_reaches_the_same_state_without_a_snap(ros):
    sim = HighCurvatureSim(ros)
    final = sim.turn_to(THE_OTHER_WAY_ROUND)
    assert final.state == ExecutionStatus.STATE_SUCCEEDED, final.message
    assert final.snap_count == 0 and final.snap_tip_jump == 0.0 and "snap" not in final.message
    margins = [s.stability_margin for s in sim.statuses]
    assert min(margins) > 0.99 and final.lowest_stability_margin > 0.99
    end = shared_model(ROBOT).solve(THROUGH_THE_FOLD)   # the only equilibrium there
    np.testing.assert_allclose(sim.tip(), reference_tip(THROUGH_THE_FOLD, end), atol=1e-4)
