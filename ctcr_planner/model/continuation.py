"""Following an equilibrium as the controls move quasi-statically, and detecting snaps (issue 16).

A robot moved slowly stays on the stable branch of equilibria it is on, whatever other equilibria
exist at the same controls, until that branch ends at a fold: there its stability margin reaches
0 (model/stability.py), no equilibrium is left nearby, and the robot *snaps* to another stable
equilibrium, its tip jumping (19 cm on config/robots/high_curvature.yaml at an overlap of 0.12 m).
Forward kinematics alone cannot see this: at controls with several stable equilibria it does not
know which one the robot is on.

:func:`follow` walks the straight line of controls from a start equilibrium to ``y_end`` in equal
steps (a given number, or of at most MAX_ROTATION_STEP / MAX_LENGTH_STEP), each a Newton solve
warm-started from the previous step's beta(0) (``KinematicsModel.newton``). A step stays on the branch if Newton converges to a
stable equilibrium whose beta(0) moved by at most MAX_BRANCH_JUMP (in units of the model's
``moment_scale``); otherwise the step is halved (at most MAX_HALVINGS times) and grows again after
each accepted step. On a branch beta(0) changes smoothly, so short steps change it little; near a
fold it changes like the square root of the distance to the fold (sqrt(h) for a step h there),
while a jump to another branch does not shrink with the step. A step of the smallest size that
still leaves the branch (Newton fails, lands on an unstable equilibrium, i.e. the margin crossed 0,
or jumps) is a :class:`Snap`: the robot lands on the stable equilibrium that
``KinematicsModel.solve`` finds nearest its last state, and the walk goes on from there.

:func:`follow_many` follows many segments (a plan's intervals) at once: step j of every segment in
one mapped Newton call (``KinematicsModel.newton_many``; the j-th step of a segment does not depend
on the others). A segment whose steps are all accepted on the first try is then exactly what
:func:`follow` gives; one where a step is not (it would halve, or snap) goes on from that step, halved,
one solve at a time as in :func:`follow`, so every result is :func:`follow`'s.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from .kinematics import Backbone, KinematicsModel

MAX_ROTATION_STEP = 0.02   # [rad] per step
MAX_LENGTH_STEP = 1e-3     # [m] per step
MAX_BRANCH_JUMP = 0.05     # beta(0) change per step on one branch, in units of moment_scale
MAX_HALVINGS = 10          # smallest step: 2^-10 of a regular one (2e-5 rad)
MAX_STEPS = 200            # regular steps per call at most (beyond, a motion faster than followable)


@dataclass
class Snap:
    """The followed stable branch ended between two steps: the state jumped from ``before`` to
    ``after`` at the controls ``controls``, ``fraction`` of the way along the followed segment."""

    fraction: float
    controls: np.ndarray
    before: Backbone
    after: Backbone

    @property
    def tip_jump(self) -> float:
        """|tip after - tip before| [m]."""
        return float(np.linalg.norm(self.after.tip_position - self.before.tip_position))


@dataclass
class Followed:
    """Outcome of :func:`follow`: the equilibrium at the end, the snaps on the way, and the
    fraction along the segment (0 start, 1 end) and stability margin of every accepted step."""

    backbone: Backbone
    snaps: list[Snap] = field(default_factory=list)
    fractions: list[float] = field(default_factory=list)
    margins: list[float] = field(default_factory=list)

    @property
    def lowest_margin(self) -> float:
        """The smallest margin of the steps (the start excluded); inf without steps."""
        return min(self.margins, default=math.inf)


def regular_steps(n_tubes: int, dy) -> int:
    """Number of equal steps for the control change dy = [dL, dtheta]: at most MAX_LENGTH_STEP and
    MAX_ROTATION_STEP each, at least 1, at most MAX_STEPS."""
    dy = np.abs(np.asarray(dy, float))
    needed = max(dy[:n_tubes].max(initial=0.0) / MAX_LENGTH_STEP,
                 dy[n_tubes:].max(initial=0.0) / MAX_ROTATION_STEP)
    return int(min(max(math.ceil(needed), 1), MAX_STEPS))


def stays_on_branch(model: KinematicsModel, before: Backbone, after: Backbone | None) -> bool:
    """``after`` (a Newton solution warm-started from ``before``, or None) continues the stable
    branch of ``before``: converged, stable, and beta(0) moved by at most MAX_BRANCH_JUMP."""
    if after is None or not after.stable:
        return False
    moved = np.abs(model.beta0(after) - model.beta0(before)).max(initial=0.0)
    return bool(moved <= MAX_BRANCH_JUMP * model.moment_scale)


class _Walk:
    """The state of one :func:`follow`: the segment from ``start.y`` to ``y_end``, the regular and
    the current step (fractions of the segment), how far it got (``done``) and what it found."""

    def __init__(self, model: KinematicsModel, start: Backbone, y_end, steps: int | None):
        self.y_start, self.y_end = np.asarray(start.y, float), np.asarray(y_end, float)
        self.regular = 1.0 / (steps or regular_steps(model.n_tubes, self.y_end - self.y_start))
        self.smallest = self.regular * 2.0 ** -MAX_HALVINGS
        self.result = Followed(start)
        self.done, self.step = 0.0, self.regular

    @property
    def finished(self) -> bool:
        return self.done >= 1.0

    def next_controls(self) -> tuple[float, np.ndarray]:
        """(fraction, controls) of the next step at the current step size."""
        fraction = min(self.done + self.step, 1.0)
        if 1.0 - fraction < 1e-12:
            fraction = 1.0
        return fraction, self.y_start + fraction * (self.y_end - self.y_start)

    def take(self, model: KinematicsModel, fraction: float, y, candidate: Backbone | None,
             on_branch: bool) -> None:
        """Go on from a Newton ``candidate`` at the next step (``on_branch``: it stays on the
        branch, :func:`stays_on_branch`): accept it and grow the step back, or halve the step and
        try again, or at the smallest step record a snap and land where ``model.solve`` does."""
        current = self.result.backbone
        if on_branch:
            self.step = min(2.0 * self.step, self.regular)
        elif self.step > self.smallest:
            self.step /= 2.0
            return
        else:
            candidate = model.solve(y, X0=current.X)
            self.result.snaps.append(Snap(fraction, y, current, candidate))
        self.result.backbone, self.done = candidate, fraction
        self.result.fractions.append(fraction)
        self.result.margins.append(candidate.stability_margin)


def follow(model: KinematicsModel, start: Backbone, y_end, steps: int | None = None) -> Followed:
    """Follow the equilibrium ``start`` along the straight line of controls from ``start.y`` to
    ``y_end`` (module docstring) in ``steps`` regular steps (None: :func:`regular_steps`), halved
    where needed. Raises KinematicsError only if no equilibrium is found where the branch ends."""
    return _finished(model, _Walk(model, start, y_end, steps))


def _finished(model: KinematicsModel, walk: _Walk) -> Followed:
    """``walk`` taken to its end one Newton solve at a time (:func:`follow`)."""
    while not walk.finished:
        fraction, y = walk.next_controls()
        current = walk.result.backbone
        candidate = model.newton(y, model.beta0(current))
        walk.take(model, fraction, y, candidate, stays_on_branch(model, current, candidate))
    return walk.result


def follow_many(model: KinematicsModel, starts, ends, steps: int | None = None
                ) -> Iterator[Followed]:
    """:func:`follow` of each segment from ``starts[i]`` (a Backbone) to the controls ``ends[i]``
    (module docstring), as an iterator over the segments in order. The steps every segment
    accepts on the first try run at once, a step of all segments per mapped Newton call; a
    segment where one is not goes on from there (the step halved) one solve at a time when it is
    reached, as :func:`follow` would, so a KinematicsError (no equilibrium where its branch ends) arises at that segment, after the
    segments before it. Ends that are not finite or have negative lengths raise at once
    (``KinematicsModel.checked_controls``: the message names the segment)."""
    starts, ends = list(starts), model.checked_controls(ends)
    walks = [_Walk(model, start, end, steps) for start, end in zip(starts, ends, strict=True)]
    alone, active = set(), list(range(len(walks)))
    while active:
        trials = [walks[i].next_controls() for i in active]
        candidates = model.newton_many([y for _, y in trials],
                                       [model.beta0(walks[i].result.backbone) for i in active])
        for i, (fraction, y), candidate in zip(active, trials, candidates):
            on_branch = stays_on_branch(model, walks[i].result.backbone, candidate)
            walks[i].take(model, fraction, y, candidate, on_branch)   # off: the step halved
            if not on_branch:
                alone.add(i)
        active = [i for i in active if i not in alone and not walks[i].finished]
    return (_finished(model, walk) for walk in walks)
