"""The planner's verification batched over the nodes and intervals (issue 17): ``follow_many`` is
``follow`` per interval, also where an interval halves its steps or snaps; ``solve_each`` is
``solve`` per row, its search for a stable equilibrium included; the verifier's node margins and
positions are those of forward kinematics at every node."""

from pathlib import Path

import numpy as np
import pytest

from ctcr_planner.model import load_robot, shared_model
from ctcr_planner.model.continuation import follow, follow_many
from ctcr_planner.model.robot import sample_configurations
from ctcr_planner.ocp import PlannerOptions
from ctcr_planner.ocp.verification import PlanVerifier

ROBOTS = Path(__file__).resolve().parents[1] / "config" / "robots"


def model_of(name: str):
    """The process's shared model of config/robots/<name>.yaml (built once)."""
    return shared_model(load_robot(ROBOTS / f"{name}.yaml"))


def assert_identical(batched, alone):
    """Two Followed with the same steps, margins, end state and snaps, bit for bit."""
    assert batched.fractions == alone.fractions and batched.margins == alone.margins
    assert np.array_equal(batched.backbone.X, alone.backbone.X)
    assert np.array_equal(batched.backbone.r, alone.backbone.r)
    assert [s.fraction for s in batched.snaps] == [s.fraction for s in alone.snaps]
    for a, b in zip(batched.snaps, alone.snaps, strict=True):
        assert np.array_equal(a.before.X, b.before.X) and np.array_equal(a.after.X, b.after.X)


@pytest.mark.parametrize("steps", [5, None])
def test_follow_many_is_follow_of_every_interval_of_random_table1_motions(steps, monkeypatch):
    """Seeded random starts over the joint space, each moved by up to 8 mm and 0.15 rad: as many
    regular steps per interval (5, or regular_steps: 1-8 different ones), all on the branch, so
    all on the batched path (no single Newton solve: no interval finished alone)."""
    table1 = model_of("table1")
    rng = np.random.default_rng(17)
    Y = sample_configurations(table1.robot, 8, rng)
    n = table1.n_tubes
    ends = Y + np.hstack([rng.uniform(-8e-3, 8e-3, (8, n)), rng.uniform(-0.15, 0.15, (8, n))])
    ends[:, :n] = np.maximum(ends[:, :n], 0.0)
    starts = table1.solve_many(Y)
    single = []
    with monkeypatch.context() as patch:
        patch.setattr(table1, "newton", lambda *args: single.append(args))
        batched = list(follow_many(table1, starts, ends, steps))
    assert single == [] and len(batched) == len(starts)
    for start, end, followed in zip(starts, ends, batched):
        assert_identical(followed, follow(table1, start, end, steps))


def branch_of(model, theta_from: float, theta_to: float):
    """The high-curvature pair at full overlap (l_2 = 0.12 m), followed at fixed lengths in small
    warm-started steps from relative rotation theta_from to theta_to (the branch of the start)."""
    backbone = model.solve([0.05, 0.12, 0.0, theta_from])
    for theta in np.linspace(theta_from, theta_to, 60):
        backbone = model.solve([0.05, 0.12, 0.0, theta], X0=backbone.X)
    return backbone


def test_follow_many_is_follow_where_intervals_halve_and_snap():
    """One call with intervals that stay on the branch, that halve near the fold (pi + 0.7097 on
    the branch of pi - 1) and arrive on it, that snap across the fold while turning, and that
    snap at the critical overlap 0.0795 m while extending (test_sim_stability)."""
    model, pi = model_of("high_curvature"), np.pi
    near_fold = branch_of(model, pi - 1.0, pi + 0.6)
    starts = [model.solve([0.05, 0.12, 0.0, pi - 1.0]), near_fold, near_fold,
              branch_of(model, pi - 1.0, pi + 0.52), model.solve([0.05, 0.07, 0.0, pi])]
    ends = [[0.05, 0.12, 0.0, pi - 0.9], [0.05, 0.12, 0.0, pi + 0.705],
            [0.05, 0.12, 0.0, pi + 1.0], [0.05, 0.12, 0.0, pi + 0.71], [0.05, 0.09, 0.0, pi]]
    batched = list(follow_many(model, starts, ends, steps=5))
    alone = [follow(model, start, end, steps=5) for start, end in zip(starts, ends)]
    for a, b in zip(batched, alone, strict=True):
        assert_identical(a, b)
    # what the cases are: regular, halved without a snap, snaps
    assert not alone[0].snaps and len(alone[0].fractions) == 5
    assert not alone[1].snaps and len(alone[1].fractions) > 5
    assert [len(f.snaps) for f in alone[2:]] == [1, 1, 1]


def test_solve_each_is_solve_of_every_row_with_its_stable_fallback():
    """At straight opposition (pi) and full overlap the planar equilibrium is unstable: Newton
    warm-started from it stays there, and solve's search returns the stable one nearest it."""
    model = model_of("high_curvature")
    y = np.array([0.05, 0.12, 0.0, np.pi])
    found = model.equilibria(y)
    unstable = next(b for b in found if not b.stable)
    assert not model.newton(y, model.beta0(unstable)).stable
    Y = [y, y, [0.05, 0.1, 0.0, 1.0], [0.03, 0.06, 0.0, -2.0]]
    X0s = [unstable.X, found[0].X, None, model.solve(Y[3]).X]
    for got, row, X0 in zip(model.solve_each(Y, X0s), Y, X0s, strict=True):
        alone = model.solve(row, X0=X0)
        assert got.stable and np.array_equal(got.X, alone.X) and np.array_equal(got.r, alone.r)
        assert got.stability_margin == alone.stability_margin


def test_the_node_margins_and_positions_are_those_of_forward_kinematics():
    """From states that are FK equilibria, the verifier's margins and positions at every node
    (one mapped call each) are the FK Function's own det G and r, node by node."""
    table1 = model_of("table1")
    Y = sample_configurations(table1.robot, 7, np.random.default_rng(3))
    backbones = table1.solve_many(Y)
    states = [b.X for b in backbones]
    verifier = PlanVerifier(table1, PlannerOptions())
    margins = verifier.node_margins(Y, states)
    positions = verifier.node_positions(Y, states)
    for k, b in enumerate(backbones):
        assert abs(margins[k] - b.stability_margin) <= 1e-9
        assert np.abs(positions[k] - b.r).max() <= 1e-12
        assert np.array_equal(positions[k], np.asarray(verifier.backbone_positions(b.X, Y[k])).T)
