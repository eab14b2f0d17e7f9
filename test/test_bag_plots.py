"""What the plots take from a bag: the plan (bag/plots.load_plan) and its tangent target; the
backbone figure's close-up of the tip region; the stability margins along a plan."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from geometry_msgs.msg import Quaternion

from ctcr_planner.bag.plots import (PLAN_REQUEST, PLAN_RESULT, TIP_REGION_MIN_HALF_WIDTH,
                                    load_plan, plan_margins, plot_stability_margin,
                                    resampled_polyline, tangent_target, tip_region)
from ctcr_planner.msg import ControlPoint, PlanRequest, PlanResult
from ctcr_planner.nodes.plan_messages import z_axis
from ctcr_planner.ocp import OrientationMode, PlanStatus


class FakeBag:
    """The part of bag.reader.Bag that load_plan uses, over (topic, message) pairs."""

    def __init__(self, messages):
        self.messages = messages
        self.topics = {topic for topic, _ in messages}

    def decoded(self, topics):
        for topic, msg in self.messages:
            if topic in topics:
                yield SimpleNamespace(topic=topic), msg


def result(request_id: str, status: PlanStatus, points: int = 3) -> PlanResult:
    return PlanResult(request_id=request_id, status=int(status), n_tubes=1, points=[
        ControlPoint(t=k / 2, segment_lengths=[0.01 * k], rotations=[0.1 * k]) for k in range(points)])


def test_the_plan_is_the_last_result_with_a_plan():
    """A later TIME_LIMIT iterate (it carries points, but no trajectory or markers) is not shown."""
    plan = result("plan", PlanStatus.SUCCEEDED)
    messages = [(PLAN_REQUEST, PlanRequest(request_id="plan")), (PLAN_RESULT, plan),
                (PLAN_REQUEST, PlanRequest(request_id="limited")),
                (PLAN_RESULT, result("limited", PlanStatus.TIME_LIMIT)),
                (PLAN_RESULT, result("bad", PlanStatus.INVALID_REQUEST, points=0))]
    data = load_plan(FakeBag(messages))
    assert data.result is plan and data.request.request_id == "plan"
    best = result("best", PlanStatus.UNREACHABLE)
    assert load_plan(FakeBag(messages + [(PLAN_RESULT, best)])).result is best


def test_the_full_orientation_target_is_the_quaternions_z_axis():
    q = np.array([0.1, -0.3, 0.2, 0.9])
    q /= np.linalg.norm(q)
    orientation = Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])
    request = PlanRequest(orientation_mode=int(OrientationMode.FULL), target_orientation=orientation)
    data = SimpleNamespace(request=request, target_pose=None)
    np.testing.assert_allclose(tangent_target(data), z_axis("q", orientation), atol=1e-15)


def test_the_close_up_holds_the_tip_trace_with_a_margin_and_a_minimum_size():
    small = np.array([[-20.0, 28.0, 144.0], [-18.5, 28.5, 143.2], [-17.9, 28.9, 142.8]])  # as 6.3
    centre, half = tip_region(small)
    assert half == TIP_REGION_MIN_HALF_WIDTH
    np.testing.assert_allclose(centre, (small.min(axis=0) + small.max(axis=0)) / 2)
    large = np.array([[0.0, 0.0, 150.0], [-40.0, 0.0, 100.0]])                            # as 6.1
    centre, half = tip_region(large)
    assert half == 50.0                    # twice the half extent: a margin of half the extent
    assert np.all(np.abs(large - centre) <= half / 2)


def test_close_up_lines_are_resampled_along_their_arclength():
    line = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 3.0, 1.0]])   # 4 mm long
    dense = resampled_polyline(line)
    assert len(dense) == 21 and np.allclose(dense[[0, 5, -1]], line)   # 0.2 mm apart, corners kept
    np.testing.assert_allclose(np.linalg.norm(np.diff(dense, axis=0), axis=1), 0.2)


# ---- the stability margin along a plan (issue 16) ---------------------------------------------------

HIGH_CURVATURE = Path(__file__).resolve().parents[1] / "config" / "robots" / "high_curvature.yaml"


def two_tube_result(rotations) -> PlanResult:
    """A plan of the high-curvature pair at full overlap turning tube 2 through ``rotations``."""
    return PlanResult(request_id="turn", status=int(PlanStatus.SUCCEEDED), n_tubes=2, points=[
        ControlPoint(t=k / (len(rotations) - 1), segment_lengths=[0.05, 0.12],
                     rotations=[0.0, theta]) for k, theta in enumerate(rotations)])


def test_margins_along_a_plan_fall_to_the_fold_where_it_snaps():
    """Turning from pi - 1 to pi + 1 in two intervals: the continuation from y(0) follows the
    branch of the start until its fold at pi + 0.7097 (t = 0.855 of this plan), where it snaps; the
    nodes are at margin 1 (pi is far from that branch's fold), the steps before the snap fall to
    0; turning the other way round to the same configuration, nothing snaps."""
    margins = plan_margins(two_tube_result([np.pi - 1.0, np.pi, np.pi + 1.0]), HIGH_CURVATURE)
    np.testing.assert_array_equal(margins.t, [0.0, 0.5, 1.0])
    np.testing.assert_allclose(margins.nodes, 1.0)
    assert margins.snap_t == pytest.approx([0.5 + 0.7097 / 2], abs=2e-3)
    before = margins.steps[margins.step_t < margins.snap_t[0]]
    assert 0 < before[-1] < 0.02 and np.all(np.diff(before[-20:]) < 0)
    assert np.all(np.diff(margins.step_t) > 0) and margins.step_t[-1] == 1.0
    safe = plan_margins(two_tube_result([np.pi - 1.0, np.pi - 3.0, np.pi + 1.0 - 2 * np.pi]),
                        HIGH_CURVATURE)
    assert safe.snap_t.size == 0 and safe.steps.min() > 0.99


def test_the_executed_margins_are_those_of_the_plans_trajectory():
    """load_plan keeps the execution_status messages of the last planned_trajectory only."""
    from builtin_interfaces.msg import Time
    from trajectory_msgs.msg import JointTrajectory

    from ctcr_planner.bag.plots import EXECUTION_STATUS, PLANNED_TRAJECTORY
    from ctcr_planner.msg import ExecutionStatus

    def status(sec, progress):
        return ExecutionStatus(trajectory_stamp=Time(sec=sec), progress=progress,
                               stability_margin=0.5)

    old, new = JointTrajectory(), JointTrajectory()
    old.header.stamp.sec, new.header.stamp.sec = 1, 2
    messages = [(PLAN_RESULT, result("plan", PlanStatus.SUCCEEDED)), (PLANNED_TRAJECTORY, old),
                (EXECUTION_STATUS, status(1, 0.5)), (PLANNED_TRAJECTORY, new),
                (EXECUTION_STATUS, status(1, 1.0)), (EXECUTION_STATUS, status(2, 0.1)),
                (EXECUTION_STATUS, status(2, 0.9))]
    executed = load_plan(FakeBag(messages)).executed
    assert [(s.trajectory_stamp.sec, s.progress) for s in executed] == [(2, 0.1), (2, 0.9)]


def test_the_margin_figure_is_written(tmp_path):
    import matplotlib.image

    margins = plan_margins(two_tube_result([np.pi - 1.0, np.pi, np.pi + 1.0]), HIGH_CURVATURE)
    path = plot_stability_margin(margins, [], 0.05, tmp_path / "stability_margin.png")
    image = matplotlib.image.imread(path)
    assert image.shape[0] >= 600 and image.shape[1] >= 1000
    assert (image[..., :3] < 0.5).mean() > 0.005   # something is drawn
