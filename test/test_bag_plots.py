"""What the plots take from a bag: the plan (bag/plots.load_plan) and its tangent target; the
backbone figure's close-up of the tip region."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from geometry_msgs.msg import Quaternion

from ctcr_planner.bag.plots import (PLAN_REQUEST, PLAN_RESULT, TIP_REGION_MIN_HALF_WIDTH,
                                    load_plan, resampled_polyline, tangent_target, tip_region)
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
