"""State-aware control space: Eq. (15), (24)-(30), Sec. III-D and IV-C4.

* Eq. (15)/(24): ``U'_t = {u_i in [u_i* - delta, u_i* + delta]}``, a box around theoretical controls.
* DS, Eq. (25)-(26): ``E_R* = max(E* - E_g - E_T, 0)`` and ``L_dot*_sup = sqrt(2 E_R* / m)``, converted
  to ``phi_sup_dot*`` (Eq. 37). E_T is the *signed* tangential energy of Eq. (18) (the energy-state
  entry, deviation row G8): moving backward counts against the energy budget and asks for a harder kick.
  Deviation D1: Eq. (37) as printed is a compression rate; the kick *extends* the leg, so
  ``phi_sup_dot* = -L_dot* / (l_leg sin phi_sup)`` (:func:`eed.kinematics.phi_rate_from_extension_rate`).
* SS, Eq. (27)-(28): ``phi_swg_dot* = alpha (phi*_swg - phi_swg)``, ``psi_swg_dot* = alpha (psi*_swg -
  psi^w_swg)``, alpha = 40/s. Deviation G6: S_psi is a *world* orientation (Eq. 13, compared with
  ``psi^w_swg`` in Eq. 23), so Eq. (28)'s distance is taken in world space, ``psi^w = psi + theta_T``.
* Eq. (29)/(30): the DS box on ``phi_sup_dot``, the SS box on ``(phi_swg_dot, psi_swg_dot)``, delta =
  1.2 rad/s (simulation) or 0.6 rad/s (hardware).

Intersection with the actuator limits (deviation G7: the paper says only "subset of U"). The task
rates of one leg reach its actuators as ``theta1_dot = -phi_dot - psi_dot``, ``theta2_dot = phi_dot -
psi_dot``, so both stay within +-u_max iff ``|phi_dot| + |psi_dot| <= u_max`` (a diamond). A box that
lies inside it is what the planner can explore without the clamp distorting its controls:

* DS: the kick shares the support leg's actuators with the psi_sup hold rate ``h`` (computed by the
  controller from the same state), so ``|phi_sup_dot| <= u_max - |h|``.
* SS: the swing leg's two controls share its two actuators and nothing else moves them; the budget
  u_max is split between them in proportion to what their boxes need, ``|u_i*| + delta``, and only
  when the two needs together exceed it.

Each box is clipped into its bound end by end, so it is never empty: a box wholly outside collapses
to the feasible bound nearest to it. Knee-stop guard (both phases, all modes; deviations G7, G9): a
control may not drive phi below ``phi_stop + margin`` within one step, ``phi + dt u >= phi_floor``; in
DS the guarded angle (best: the actuator-side phi) is propagated under the lower bounds so that no
control sequence inside the boxes passes the floor over the horizon. The walking notes found that the
first kick from rest otherwise hyperextends the knee.

Modes for the ablations of Sec. V-A2: ``"state-aware"`` (ours, the boxes above), ``"full"`` (the
actuator range, "standard pMPC": +-u_max per task dimension less the hold rate in DS, as the paper's
"delta explores 20% of the actuator's capability" reads; corners beyond the diamond are then cut by
the actuator clamp) and ``"none"`` ("No pMPC": a degenerate box at u* made feasible; apply ``lo``).

Per horizon step: the boxes are returned as ``(H, U)`` arrays for the plan's controls u_1..u_H. Step
1's u* comes from the plan's start state. Later steps: in SS from a nominal propagation of the start
state under the feasible u* (``phi_k = phi_{k-1} + dt u*_k``; with alpha = 1/dt the nominal reaches
each reference one step later), the references being the SS loss's (:mod:`eed.gait.losses`); in DS
from the start state (or per-step predictions when the caller passes them), see
:func:`ds_control_space`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from eed import kinematics
from eed.gait.losses import check_horizon as _check_horizon
from eed.params import DEG, PlannerParams, RobotParams, param

_R = RobotParams()
_P = PlannerParams()

Mode = Literal["state-aware", "full", "none"]
MODES: tuple[str, ...] = ("state-aware", "full", "none")


@dataclass(frozen=True)
class ControlSpaceParams:
    """Guards added to the control space of Sec. IV-C4."""

    phi_margin: float = param(
        2.0 * DEG, "-", "rad",
        "chosen here: controls may not drive phi below phi_stop + 2 deg (= 5 deg) within one step; "
        "the walking notes' first kick from rest drove phi below 0 without a guard, and 2 deg leaves "
        "room for one step of servo overshoot before the 3 deg knee stop")


@dataclass(frozen=True)
class ControlBox:
    """Per-step control bounds and theoretical controls, each (H, U): U = 1 in DS, 2 in SS."""

    lo: np.ndarray
    hi: np.ndarray
    u_star: np.ndarray
    """Eq. (26)/(27)-(28) theoretical controls (before any bound)."""


# --- Theoretical controls --------------------------------------------------------------------------


def required_radial_energy(E_g, E_T, E_star: float):
    """Eq. (25): ``E_R* = max(E* - E_g - E_T, 0)`` with the signed E_T of Eq. (18)."""
    # Deviation: G8 -- the paper does not say whether E_T is signed here; we use the state's signed entry.
    return np.maximum(E_star - np.asarray(E_g, dtype=float) - np.asarray(E_T, dtype=float), 0.0)


def kick_extension_rate(E_R_star, m: float = _R.m):
    """Eq. (26): ``L_dot*_sup = sqrt(2 E_R* / m)``, an extension rate (m/s, >= 0)."""
    E_R_star = np.asarray(E_R_star, dtype=float)
    if np.any(E_R_star < 0):
        raise ValueError(f"E_R* must be >= 0 (Eq. 25 clips it), got {E_R_star!r}")
    return np.sqrt(2.0 * E_R_star / m)


def theoretical_kick(E_g, E_T, phi_sup, E_star: float, robot: RobotParams = _R):
    """Eq. (25)-(26) converted to the support leg's inner-angle rate:
    ``phi_sup_dot* = -sqrt(2 max(E* - E_g - E_T, 0) / m) / (l_leg sin phi_sup)`` (<= 0: extends)."""
    # Deviation: D1 -- Eq. (37) printed is -dL/dt; the kick extends the leg, so phi decreases.
    L_dot = kick_extension_rate(required_radial_energy(E_g, E_T, E_star), robot.m)
    return kinematics.phi_rate_from_extension_rate(phi_sup, L_dot, robot.l_leg)


def theoretical_swing(phi_ref, psi_ref, phi_swg, psi_swg_w, alpha: float = _P.alpha):
    """Eq. (27)-(28): ``phi_swg_dot* = alpha (phi* - phi_swg)``,
    ``psi_swg_dot* = alpha (psi* - psi^w_swg)`` (world-space distance, deviation G6).
    Returns ``(phi_swg_dot*, psi_swg_dot*)``."""
    # Deviation: G6 -- Eq. (28) writes psi_swg; S_psi is a world orientation, so we use psi^w_swg.
    return (alpha * (np.asarray(phi_ref, dtype=float) - phi_swg),
            alpha * (np.asarray(psi_ref, dtype=float) - psi_swg_w))


# --- Actuator-feasible task-space bounds -----------------------------------------------------------


def ss_swing_bounds(u_star, delta: float, robot: RobotParams = _R) -> np.ndarray:
    """Task-space half-widths ``(A_phi, A_psi)`` (..., 2) with ``A_phi + A_psi <= u_max``, so every
    control in ``[-A_phi, A_phi] x [-A_psi, A_psi]`` keeps both swing actuators within +-u_max.
    Needs ``n_i = |u_i*| + delta``; ``A = n`` if ``n_phi + n_psi <= u_max``, else
    ``A = u_max n / (n_phi + n_psi)``."""
    # Deviation: G7 -- the paper only says U' is a subset of U; this split keeps mapped commands feasible.
    need = np.abs(np.asarray(u_star, dtype=float)) + delta
    total = need.sum(axis=-1, keepdims=True)
    return np.where(total <= robot.u_max, need, robot.u_max * need / total)


def _clip_box(lo, hi, lower, upper):
    """Clip both ends of a box into ``[lower, upper]`` (lower <= upper): never empty."""
    return np.clip(lo, lower, upper), np.clip(hi, lower, upper)


def _phi_floor_rate(phi, robot: RobotParams, params: ControlSpaceParams):
    """Lowest phi rate that keeps ``phi + dt u >= phi_stop + margin`` for one step."""
    # Deviation: G7 -- knee-stop guard on every box (not in the paper; see ControlSpaceParams).
    return (robot.phi_stop + params.phi_margin - np.asarray(phi, dtype=float)) / robot.dt


def _check_mode(mode: str, delta: float) -> None:
    if mode not in MODES:
        raise ValueError(f"unknown control-space mode {mode!r}; choose one of {MODES}")
    if not (np.isfinite(delta) and delta >= 0):
        raise ValueError(f"delta must be finite and >= 0, got {delta!r}")


# --- The control spaces of Eq. (29)-(30) -----------------------------------------------------------


def ds_control_space(E_g, E_T, phi_sup, psi_sup_dot_hold, E_star: float, H: int,
                     mode: Mode = "state-aware", delta: float = _P.delta_sim,
                     robot: RobotParams = _R,
                     params: ControlSpaceParams = ControlSpaceParams(),
                     phi_guard: float | None = None) -> ControlBox:
    """Eq. (29) per horizon step: ``phi_sup_dot in [u* - delta, u* + delta]`` within
    ``|phi_sup_dot| <= u_max - |psi_sup_dot_hold|`` and above the knee-stop guard.

    ``E_g``, ``E_T`` (signed), ``phi_sup`` and the controller's DS hold rate of psi_sup
    (:func:`eed.gait.controller.ds_holds`) are scalars (the plan's start state, used for every step)
    or (H,) per-step predictions. The start state is *not* propagated under u* here, unlike in SS:
    in DS the kick works against the loaded springs, so commanded actuator motion does not move phi
    one for one, and DS lasts only 1-3 steps. Only the first control is applied, and its box is
    recomputed from the measured state at every control step.

    Knee guard: ``phi_guard`` (default ``phi_sup``) is propagated under each step's *lower* bound,
    ``phi_g,k+1 = phi_g,k + dt lo_k``, and ``lo_k >= (phi_stop + margin - phi_g,k) / dt``, so every
    control sequence inside the boxes keeps it above the floor over the whole horizon. Pass the
    actuator-side inner angle (Eq. 34 of ``theta_act``, no spring deflection): under load the springs
    hide how far the actuators have extended the leg, and give it back when the foot unloads."""
    _check_mode(mode, delta)
    _check_horizon(H)
    E_g, E_T, phi, hold = (np.broadcast_to(np.asarray(v, dtype=float), (H,))
                           for v in (E_g, E_T, phi_sup, psi_sup_dot_hold))
    u = theoretical_kick(E_g, E_T, phi, E_star, robot)
    A = np.maximum(robot.u_max - np.abs(hold), 0.0)
    lo, hi = np.empty(H), np.empty(H)
    guard = float(phi[0] if phi_guard is None else phi_guard)
    for k in range(H):
        floor = min(max(float(_phi_floor_rate(guard, robot, params)), -A[k]), A[k])
        if mode == "state-aware":
            lo[k], hi[k] = _clip_box(u[k] - delta, u[k] + delta, floor, A[k])
        elif mode == "full":
            lo[k], hi[k] = floor, A[k]
        else:  # "none": u* made feasible
            lo[k] = hi[k] = np.clip(u[k], floor, A[k])
        guard += robot.dt * lo[k]
    return ControlBox(lo=lo[:, None], hi=hi[:, None], u_star=u[:, None])


def ss_control_space(phi_swg: float, psi_swg_w: float, phi_ref_seq, psi_ref_seq, H: int | None = None,
                     mode: Mode = "state-aware", delta: float = _P.delta_sim, alpha: float = _P.alpha,
                     robot: RobotParams = _R,
                     params: ControlSpaceParams = ControlSpaceParams()) -> ControlBox:
    """Eq. (30) per horizon step: boxes on ``(phi_swg_dot, psi_swg_dot)`` around Eq. (27)-(28).

    ``phi_swg``, ``psi_swg_w`` are the plan's start state; ``phi_ref_seq``, ``psi_ref_seq`` (H,) the
    references the plan's states x_1..x_H should reach (the SS loss's targets,
    :func:`eed.gait.losses.ss_targets`). The start state is propagated under the feasible u*."""
    _check_mode(mode, delta)
    phi_ref = np.asarray(phi_ref_seq, dtype=float).reshape(-1)
    psi_ref = np.asarray(psi_ref_seq, dtype=float).reshape(-1)
    if phi_ref.shape != psi_ref.shape:
        raise ValueError(f"reference sequences differ in length: {phi_ref.shape} vs {psi_ref.shape}")
    H = phi_ref.size if H is None else H
    _check_horizon(H)
    if phi_ref.size != H:
        raise ValueError(f"need {H} references per variable, got {phi_ref.size}")
    u_star, lo, hi = np.empty((H, 2)), np.empty((H, 2)), np.empty((H, 2))
    phi, psi_w = float(phi_swg), float(psi_swg_w)
    u_max, dt = robot.u_max, robot.dt
    for k in range(H):  # plain floats: H x 2 numbers, numpy's per-call cost would dominate
        u = (alpha * (phi_ref[k] - phi), alpha * (psi_ref[k] - psi_w))  # Eq. (27)-(28), as theoretical_swing
        if mode == "full":
            A = (u_max, u_max)
        else:  # ss_swing_bounds for one step
            need = (abs(u[0]) + delta, abs(u[1]) + delta)
            total = need[0] + need[1]
            A = need if total <= u_max else (u_max * need[0] / total, u_max * need[1] / total)
        floor = (robot.phi_stop + params.phi_margin - phi) / dt
        lower = (min(max(floor, -A[0]), A[0]), -A[1])
        feasible = tuple(min(max(u[i], lower[i]), A[i]) for i in range(2))
        for i in range(2):
            if mode == "state-aware":
                lo[k, i] = min(max(u[i] - delta, lower[i]), A[i])
                hi[k, i] = min(max(u[i] + delta, lower[i]), A[i])
            elif mode == "full":
                lo[k, i], hi[k, i] = lower[i], A[i]
            else:
                lo[k, i] = hi[k, i] = feasible[i]
        u_star[k] = u
        phi, psi_w = phi + dt * feasible[0], psi_w + dt * feasible[1]
    return ControlBox(lo=lo, hi=hi, u_star=u_star)
