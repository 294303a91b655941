"""Gait phases, leg roles and per-phase requirements: Sec. III-A2/3 and IV-C1.

* Phase switching on the feet's ground reaction forces (Sec. IV-C1):
  DS -> SS when ``|F_sup| <= 5 N`` (the rear, kicking support foot unloads);
  SS -> DS when ``|F_swg| >= 20 N`` (the swing foot lands).
* Roles (Sec. III-A2, interpretation in ``geometry-and-energy.md``): in DS the *rear* leg is the
  support leg. At DS -> SS the roles swap: the front leg (which carries the body now) becomes the
  support leg and the lifted rear leg becomes the swing leg. At SS -> DS the labels stay: the landed
  front leg is still the swing leg and the (now rear) stance leg the support leg, ready to kick.
* Requirements (Sec. III-A3): ``R^DS = {psi_swg^w = -0.5 theta_stride, psi_sup^w = +0.5 theta_stride,
  L_swg = L_stan}``, ``R^SS = {L_sup = L_stan}``.

:func:`transition` is the pure rule; :class:`PhaseTracker` is the one stateful piece that applies it
step by step. Start-up: the first phase is DS, with the rear leg (larger ``psi^w``: foot further
behind the hip) as support; start the tracker only after the robot has settled on both feet
(walking notes: posed above the ground, both feet read 0 N and DS -> SS would fire at once).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from eed import energy
from eed.observation import LEFT, RIGHT
from eed.params import GaitParams, RobotParams

_R = RobotParams()
_G = GaitParams()

Phase = Literal["DS", "SS"]
DS: Phase = "DS"
SS: Phase = "SS"


@dataclass(frozen=True)
class GaitPhase:
    """Which phase the gait is in and which leg is the support leg (the other is the swing leg)."""

    phase: Phase
    support: int

    def __post_init__(self) -> None:
        if self.phase not in (DS, SS):
            raise ValueError(f"phase must be 'DS' or 'SS', got {self.phase!r}")
        if self.support not in (LEFT, RIGHT):
            raise ValueError(f"support leg must be 0 (left) or 1 (right), got {self.support!r}")

    @property
    def swing(self) -> int:
        """Index of the swing leg."""
        return 1 - self.support


def transition(state: GaitPhase, F_foot, gait: GaitParams = _G) -> tuple[GaitPhase, bool]:
    """One step of the switching rule of Sec. IV-C1 given the foot force magnitudes ``F_foot``
    (left, right) in N. Returns ``(next state, switched)``.

    DS -> SS if ``|F_sup| <= F_liftoff`` (5 N), the roles swap (``support <- swing``);
    SS -> DS if ``|F_swg| >= F_touchdown`` (20 N), labels unchanged; otherwise no change."""
    F = np.abs(np.asarray(F_foot, dtype=float))
    if F.shape != (2,) or not np.all(np.isfinite(F)):
        raise ValueError(f"F_foot must be two finite forces (left, right), got {F_foot!r}")
    if state.phase == DS and F[state.support] <= gait.F_liftoff:
        return GaitPhase(SS, state.swing), True
    if state.phase == SS and F[state.swing] >= gait.F_touchdown:
        return GaitPhase(DS, state.support), True
    return state, False


def initial_phase(psi_w_left: float, psi_w_right: float, F_foot, gait: GaitParams = _G) -> GaitPhase:
    """Start-up: DS with the rear leg (the larger world orientation psi^w, foot further behind the
    hip) as support. Raises if the support foot is unloaded (robot not settled yet): starting then
    would switch to SS at once."""
    if not (np.isfinite(psi_w_left) and np.isfinite(psi_w_right)):
        raise ValueError("leg orientations must be finite")
    support = LEFT if psi_w_left >= psi_w_right else RIGHT
    F = np.abs(np.asarray(F_foot, dtype=float))
    if F.shape != (2,):
        raise ValueError(f"F_foot must be two forces (left, right), got {F_foot!r}")
    if F[support] <= gait.F_liftoff:
        raise ValueError(
            f"support foot carries {F[support]:.1f} N <= {gait.F_liftoff} N: let the robot settle on "
            "both feet before starting the gait (DS -> SS would fire at once)")
    return GaitPhase(DS, support)


class PhaseTracker:
    """The gait's phase and roles over a trial: feed it each step's foot forces.

    ``tracker = PhaseTracker.start(psi_w_left, psi_w_right, F_foot)``; then once per control step
    ``tracker.update(F_foot)``, which returns True when the phase switched at this step."""

    def __init__(self, state: GaitPhase, gait: GaitParams = _G):
        self.state = state
        self.gait = gait
        self.steps_in_phase = 0
        self.n_switches = 0

    @classmethod
    def start(cls, psi_w_left: float, psi_w_right: float, F_foot, gait: GaitParams = _G) -> "PhaseTracker":
        """A tracker in DS with the rear leg as support (:func:`initial_phase`)."""
        return cls(initial_phase(psi_w_left, psi_w_right, F_foot, gait), gait)

    @property
    def phase(self) -> Phase:
        return self.state.phase

    @property
    def support(self) -> int:
        return self.state.support

    @property
    def swing(self) -> int:
        return self.state.swing

    def update(self, F_foot) -> bool:
        """Apply :func:`transition` once; returns whether the phase switched."""
        self.state, switched = transition(self.state, F_foot, self.gait)
        if switched:
            self.steps_in_phase = 0
            self.n_switches += 1
        else:
            self.steps_in_phase += 1
        return switched


# --- Requirements R^DS and R^SS (Sec. III-A3) ------------------------------------------------------


@dataclass(frozen=True)
class DSRequirements:
    """``R^DS``: the stance configuration of the double-support phase."""

    psi_swg_w: float
    """``psi_swg^w = -0.5 theta_stride`` (front leg), rad."""
    psi_sup_w: float
    """``psi_sup^w = +0.5 theta_stride`` (rear leg), rad."""
    L_swg: float
    """``L_swg = L_stan``, m."""
    phi_swg: float
    """``phi_min``, the inner angle with ``L = L_stan`` (Eq. 36), rad."""


@dataclass(frozen=True)
class SSRequirements:
    """``R^SS``: the support leg acts as an inverted pendulum of stance length."""

    L_sup: float
    """``L_sup = L_stan``, m."""
    phi_sup: float
    """``phi_min``, rad."""


def ds_requirements(robot: RobotParams = _R, gait: GaitParams = _G) -> DSRequirements:
    """``R^DS = {psi_swg^w = -0.5 theta_stride, psi_sup^w = 0.5 theta_stride, L_swg = L_stan}``."""
    return DSRequirements(psi_swg_w=-0.5 * gait.theta_stride, psi_sup_w=0.5 * gait.theta_stride,
                          L_swg=energy.stance_length(robot, gait), phi_swg=gait.phi_min)


def ss_requirements(robot: RobotParams = _R, gait: GaitParams = _G) -> SSRequirements:
    """``R^SS = {L_sup = L_stan}``."""
    return SSRequirements(L_sup=energy.stance_length(robot, gait), phi_sup=gait.phi_min)
