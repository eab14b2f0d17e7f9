"""Warm starts from the plan of an earlier request that started elsewhere (streaming replanning,
issue 17). No ROS.

A warm start (``Planner.solve(problem, warm_start=result)``) reuses the earlier solve's primal and
dual point in the same built NLP. When the new request starts at another y(0) (the robot has moved
along the earlier plan meanwhile, as in planner_node's streaming mode), that primal point starts
where the robot was; :func:`moved_warm_start` moves it: the motion y(t) = y(0) + t (y_prev(t_m) -
y(0)) towards the earlier plan's end, with the equilibria at the nodes
(``Planner.interpolated_start``), and the earlier multipliers. For a target that moved a little
the earlier end is near the new target, so no inverse kinematics is needed for the start.

Measured on a target moving 0.31 mm per request (Table 1 robot, reach mode; a 1 cm circle at
20 Hz, the robot advancing 50 ms along each plan), CPU p50 / p95: m = 2 36 / 42 ms, against
42.5 / 51 ms for a cold solve from the inverse kinematics; m = 4 51 / 56 ms against 55 / 64 ms,
where the earlier point unmoved took 61 / 76 ms (README, Performance).
"""

from __future__ import annotations

import numpy as np

from .result import PlanResult, SolverState
from .solver import BuiltNlp


def moved_warm_start(planner, built: BuiltNlp, problem, initial,
                     previous: PlanResult) -> SolverState:
    """The solver state of ``previous`` unchanged if ``previous`` starts at the problem's y(0),
    else its primal point replaced by the motion from y(0) to the end of ``previous`` (module
    docstring)."""
    state = previous.solver_state
    if np.array_equal(previous.controls[0], problem.initial_controls):
        return state
    w = planner.interpolated_start(built, problem, initial, previous.controls[-1])
    return SolverState(state.key, w, state.lam_x, state.lam_g)
