"""Outcome of a planning request: :class:`PlanStatus`, :class:`PlanResult`, :class:`SolveProgress`.

Plain dataclasses (numbers, strings, numpy arrays, model Backbones) that map field by field to the
``PlanResult`` and ``PlanProgress`` messages. Lengths are in metres, angles in radians, times in
seconds; the objective terms are in the request's ``length_unit`` (see problem.py).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np


class PlanStatus(enum.IntEnum):
    """Values as in PlanResult.msg; CANCELLED is a stop requested for another reason."""

    SUCCEEDED = 0         # converged and verified; the tip reaches the target within tolerance
    UNREACHABLE = 1       # converged and verified, but the tip ends outside the tolerance: best reachable
    TIME_LIMIT = 2        # wall-clock limit hit; controls are the last iterate (not verified)
    INVALID_REQUEST = 3   # rejected before solving
    SOLVER_ERROR = 4      # IPOPT failed, or its answer failed the forward-kinematics verification
    PREEMPTED = 5         # stopped by the callback because a newer request replaces this one
    CANCELLED = 6         # stopped by the callback on a cancel request
    UNSTABLE = 7          # converged, but the motion leaves the stable branch or its margin (issue 16)
    COLLISION = 8         # no collision-free plan found: the start, or every plan, is too close to an
                          # obstacle (issue 21); min_clearance is the closest clearance reached

    @property
    def has_plan(self) -> bool:
        """True if the result carries a verified plan."""
        return self in (PlanStatus.SUCCEEDED, PlanStatus.UNREACHABLE)


@dataclass
class SolveProgress:
    """One IPOPT iteration as seen by the per-iteration callback (PlanProgress.msg)."""

    iteration: int
    objective: float
    constraint_violation: float   # max-norm violation of the constraints (unscaled)
    elapsed: float                # wall-clock seconds since the solve started


@dataclass
class SolverState:
    """Primal and dual IPOPT point of a finished solve, for warm starts of the same built NLP."""

    key: tuple
    w: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray


@dataclass
class PlanResult:
    """Result of :meth:`ctcr_planner.ocp.Planner.solve`.

    times (m+1,) the nodes t_k; controls (m+1, 2N) y(t_k) = [L, theta]; rates (m, 2N) the
    v_{k+1/2} of (18); backbones: forward-kinematics Backbone at every t_k (None when there is no
    plan); objective and the terms M1, J1, J2, J3 in the request's length unit (J2 is NaN for the
    FTL deviation without a reference, J1 is 0 without a path); tip_position_error [m] and
    tip_tangent_error [rad] at t = 1 (the latter 0 when no tangent is targeted); final_tip_position
    [m] the tip at t = 1 (for UNREACHABLE in reach mode the nearest reachable tip);
    reference_controls the y_FTL of (13) the objective used (given, or derived by the planner);
    stability_margin the minimum of det G (issue 16) over the NLP's nodes and the continuation
    steps between them (NaN when not checked: no converged plan); min_clearance [m] the smallest
    clearance between the robot's surface and an obstacle over the checked motion (issue 21: the
    nodes and CHECK_POINTS_PER_INTERVAL points per interval; for COLLISION the closest reached; inf
    without obstacles, NaN when not checked); collisions the checked configurations whose
    clearance was below the threshold (``collision.MotionClearance``, for the planner's refinement).
    """

    status: PlanStatus
    message: str
    request_id: str = ""
    objective: float = float("nan")
    M1: float = float("nan")
    J1: float = float("nan")
    J2: float = float("nan")
    J3: float = float("nan")
    tip_position_error: float = float("nan")
    tip_tangent_error: float = float("nan")
    iterations: int = 0
    solve_time: float = 0.0
    times: np.ndarray = field(default_factory=lambda: np.zeros(0))
    controls: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    rates: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    backbones: list | None = None
    length_unit: float = 1.0
    final_tip_position: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    reference_controls: np.ndarray | None = None
    stability_margin: float = float("nan")
    min_clearance: float = float("nan")
    collisions: list = field(default_factory=list, repr=False)   # collision.MotionClearance below
    solver_state: SolverState | None = field(default=None, repr=False)

    def rates_at_nodes(self) -> np.ndarray:
        """v(t_k) (m+1, 2N) for ControlPoint.msg: the mean of the two adjacent interval rates
        (one-sided at t_0 and t_m)."""
        if self.rates.shape[0] == 0:
            return self.rates
        padded = np.vstack([self.rates[:1], self.rates, self.rates[-1:]])
        return (padded[:-1] + padded[1:]) / 2

    def summary(self) -> dict:
        """JSON-friendly dict of the scalar fields and the per-node controls."""
        return {
            "request_id": self.request_id, "status": self.status.name, "message": self.message,
            "objective": self.objective, "M1": self.M1, "J1": self.J1, "J2": self.J2, "J3": self.J3,
            "tip_position_error": self.tip_position_error,
            "tip_tangent_error_deg": float(np.degrees(self.tip_tangent_error)),
            "stability_margin": self.stability_margin, "min_clearance": self.min_clearance,
            "iterations": self.iterations, "solve_time_s": self.solve_time,
            "length_unit": self.length_unit, "t": self.times.tolist(),
            "y": self.controls.tolist(), "v": self.rates.tolist(),
        }
