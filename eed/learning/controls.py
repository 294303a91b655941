"""Where step t's control comes from (Sec. III-D, V-A2): the control sources of the paper.

A *control source* picks the task-space control u_t of a :class:`eed.learning.step.ControlStep`
(Eq. 20 in DS, Eq. 22 in SS) and says whether the ahead plan runs after it. The paper has two:

* :class:`AheadControls` (ours and "standard pMPC", Sec. III-D): the ahead plan made at step t-1
  for this step, clipped into this step's box; the theoretical control u* when there is none (the
  first step of a phase, or a prediction outside the state's range, interpretation L3); before a
  phase has a model (the first trial), a uniform draw from the box (interpretation L4);
* :class:`TheoreticalControls` ("No pMPC", Sec. V-A2): u* (Eq. 26 / 27-28), never planned.

Options beyond the paper are control sources too (``eed/options``); they wrap these two.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from eed.gait.control_space import ControlBox
from eed.learning.step import ControlStep

SOURCES = ("plan", "u*", "explore")
"""Where a control came from; the step record's ``source`` is its index."""


@dataclass(frozen=True)
class Choice:
    """The control of a step, where it came from, and the bounds it was clipped into."""

    u: np.ndarray
    source: str
    lo: np.ndarray
    hi: np.ndarray


@dataclass
class Context:
    """What a control source may read besides the step: the models so far, whether this is a
    learning trial (``explore``; evaluation trials never explore), the trial's random stream, the
    box half-width delta, the plan made one step ago for this step (None if there is none), and
    ``box(step, width)``: the step's state-aware box with half-width ``width`` delta."""

    models: dict
    explore: bool
    rng: np.random.Generator
    delta: float
    plan: object | None = None
    box: Callable[[ControlStep, float], ControlBox] | None = None


class ControlSource(Protocol):
    """Picks u_t (:meth:`choose`) and says whether to plan ahead after step t (:meth:`plans`).
    A source may learn models of its own beside the DS and SS models: :meth:`fit_own` fits them
    after every trial from the run's saved trials, ``model_kinds`` names their classes (for loading
    a run's saved models)."""

    model_kinds: dict

    def choose(self, s: ControlStep, ctx: Context) -> Choice: ...

    def plans(self, s: ControlStep) -> bool: ...

    def fit_own(self, run, config, cache: dict) -> dict: ...


def theoretical(s: ControlStep) -> Choice:
    """u* of the step, in its box."""
    return Choice(s.u_star, "u*", s.lo, s.hi)


class PaperSource:
    """What the paper's sources share: no models of their own."""

    model_kinds: dict = {}

    def fit_own(self, run, config, cache: dict) -> dict:
        return {}


class AheadControls(PaperSource):
    """Sec. III-D: the ahead plan for this step; u* without one; a uniform draw before a model (L4)."""

    def choose(self, s: ControlStep, ctx: Context) -> Choice:
        plan = ctx.plan
        if plan is not None and plan.phase == s.phase and plan.support == s.support:
            return Choice(np.clip(plan.u, s.lo, s.hi), "plan", s.lo, s.hi)
        if ctx.models.get(s.phase) is None and ctx.explore:
            # Interpretation L4: learning from scratch, the first trial explores the box
            return Choice(ctx.rng.uniform(s.lo, s.hi), "explore", s.lo, s.hi)
        return theoretical(s)

    def plans(self, s: ControlStep) -> bool:
        return True


class TheoreticalControls(PaperSource):
    """Sec. V-A2, "No pMPC": u* at every step, nothing planned (its box is the point u*)."""

    def choose(self, s: ControlStep, ctx: Context) -> Choice:
        return Choice(s.u_star, "u*", s.u_star, s.u_star)

    def plans(self, s: ControlStep) -> bool:
        return False


def paper_controls(control_space: str) -> ControlSource:
    """The paper's source for a control space: u* for "none", the ahead plan otherwise."""
    return TheoreticalControls() if control_space == "none" else AheadControls()
