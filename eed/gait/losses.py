"""Immediate losses of the pMPC objective: Eq. (21) (DS) and Eq. (23) (SS), Sec. IV-C3.

* Eq. (21): ``l_DS(x_k) = -exp(-|E* - 1^T E_k|)`` with ``E = [E_g, E_R, sign(P_T_dot) E_T, E_S]``
  (Eq. 18: the *signed* tangential energy, so kicking forward is rewarded).
* Eq. (23): ``l_SS(x_k) = -0.5 exp(-|phi_k* - phi_swg,k|) - 0.5 exp(-|psi_k* - psi^w_swg,k|)`` with
  ``psi^w_swg = psi_swg + theta_T`` (Eq. 33) and ``phi_k* = arccos(S_L(psi^w_sup,k) / l_leg)``,
  ``psi_k* = S_psi(psi^w_sup,k)`` (Eq. 12-13, :mod:`eed.gait.reference`).

Both are written in the one form the planner takes the Gaussian expectation of
(``eed.planner.losses``): ``l_k(x) = -sum_i w_i exp(-|a_k,i - c_i^T x|)``, a
:class:`eed.planner.losses.SaturatingLoss` (alias :data:`LossSpec`) with ``weights (n,)``, ``C (n, D)``
and per-step targets ``a (H, n)``; :func:`evaluate` is its deterministic value at point states. Rows of C select state entries *by
name* from the state layout (:meth:`eed.states.NamedState.names`), so the same code serves every
formulation that carries the needed entries:

* Eq. (23) needs ``phi_swg``, ``psi_swg``, ``theta_T``: present in the energy, TDE2 and standard
  states, and linear in all of them.
* Eq. (21) needs the energy sum. The energy (Eq. 16) and TDE2 (Eq. 32) states hold ``E_g, E_R, E_T,
  E_S`` and the row is a sum of ones. The standard state (Eq. 31) holds no energies; its energy is
  ``m g P_z + 0.5 m P_R_dot^2 + sign(P_T_dot) 0.5 m P_T_dot^2 + 0.5 sum_i k_i theta_spr,i^2``, not
  linear. Deviation G4: for it the DS loss uses the first-order Taylor expansion of that sum about a
  linearisation point (the plan's start state: the DS horizon is 3 steps of 25 ms), i.e.
  ``c = grad 1^T E(x0)`` and ``a_k = E* - 1^T E(x0) + c^T x0``.

Per-step SS references (deviation row G5): ``phi_k*, psi_k*`` depend on the predicted support-leg
orientation. To keep the loss in the closed-form family (targets that do not depend on the controls
being optimised), they are computed from ``psi^w_sup`` *extrapolated at its current measured rate*
``psi_sup_dot + theta_T_dot`` (:func:`extrapolate_support_orientation`); the support leg is an
inverted pendulum that the swing controls barely move within an H = 3 (75 ms) horizon. A caller with
a better forecast (e.g. the predicted mean of ``psi_sup + theta_T`` from the previous plan) can pass
it to :func:`ss_loss_spec` instead.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
import numpy as np

from eed.gait.reference import SwingReferenceParams, swing_reference
from eed.params import GaitParams, RobotParams
from eed.planner.losses import SaturatingLoss

_R = RobotParams()
_G = GaitParams()

ENERGY_ENTRIES = ("E_g", "E_R", "E_T", "E_S")
"""The Eq. (18) entries whose sum Eq. (21) compares with E* (E_T signed)."""

SPRING_ENTRIES = ("theta_spr_1L", "theta_spr_2L", "theta_spr_1R", "theta_spr_2R")
"""Spring deflections of the standard state (Eq. 31), joint order."""


def layout_names(layout) -> tuple[str, ...]:
    """Entry names of a state layout: a :class:`eed.states.NamedState` subclass or a sequence of names."""
    names = layout.names() if hasattr(layout, "names") else tuple(layout)
    if not names or not all(isinstance(n, str) for n in names):
        raise ValueError(f"a state layout is a NamedState class or a sequence of names, got {layout!r}")
    return tuple(names)


def selector_row(layout, coefficients: dict[str, float]) -> np.ndarray:
    """A row ``c`` (D,) with ``c[index(name)] = coefficient``; ``KeyError`` naming the missing entry."""
    names = layout_names(layout)
    row = np.zeros(len(names))
    for name, value in coefficients.items():
        if name not in names:
            raise KeyError(f"state layout has no entry {name!r} (entries: {names})")
        row[names.index(name)] += value
    return row


LossSpec = SaturatingLoss
"""The planner's loss type (:class:`eed.planner.losses.SaturatingLoss`): ``weights (n,)``,
``C (n, D)``, ``a (H, n)``, ``l_k(x) = -sum_i weights_i exp(-|a[k, i] - C[i] @ x|)``; its
``expected(k, mu, S)`` is the closed-form expectation under ``x ~ N(mu, S)``."""


def evaluate(loss: SaturatingLoss, x) -> np.ndarray:
    """Deterministic loss of point states: ``x`` (D,) (the same state at every step) or (H, D)
    (one state per step). Returns (H,): ``-sum_i w_i exp(-|a[k, i] - C[i] @ x_k|)``."""
    x = np.broadcast_to(np.asarray(x, dtype=float), (loss.H, loss.D))
    return -np.sum(loss.weights * np.exp(-np.abs(loss.a - x @ loss.C.T)), axis=-1)


# --- Eq. (21): DS ----------------------------------------------------------------------------------


def ds_loss(E, E_star: float) -> np.ndarray:
    """Eq. (21) for point states: ``-exp(-|E* - 1^T E|)``, ``E`` (..., 4) = Eq. (18)'s vector."""
    E = np.asarray(E, dtype=float)
    if E.shape[-1:] != (4,):
        raise ValueError(f"E must end in the 4 entries [E_g, E_R, E_T (signed), E_S], got {E.shape}")
    return -np.exp(-np.abs(E_star - E.sum(axis=-1)))


def standard_state_energy(x, robot: RobotParams = _R) -> tuple[float, np.ndarray]:
    """The Eq. (18) energy sum written from the standard state's entries (Eq. 31) and its gradient
    w.r.t. x: ``m g P_z + 0.5 m P_R_dot^2 + sign(P_T_dot) 0.5 m P_T_dot^2 + 0.5 sum k theta_spr^2``.
    ``x`` is a standard-state vector (16,). Returns ``(energy, gradient (16,))``."""
    from eed.states import StandardState

    s = StandardState.from_vector(x)
    springs = np.array([getattr(s, n) for n in SPRING_ENTRIES])
    k = np.asarray(robot.spring_constants)
    m, g = robot.m, robot.g
    value = (m * g * s.P_z + 0.5 * m * s.P_R_dot**2 + np.sign(s.P_T_dot) * 0.5 * m * s.P_T_dot**2
             + 0.5 * float(np.sum(k * springs**2)))
    grad = selector_row(StandardState, {"P_z": m * g, "P_R_dot": m * s.P_R_dot,
                                        "P_T_dot": m * abs(s.P_T_dot),
                                        **{n: ki * th for n, ki, th in zip(SPRING_ENTRIES, k, springs)}})
    return float(value), grad


def ds_loss_spec(layout, H: int, E_star: float, x_lin=None, robot: RobotParams = _R) -> LossSpec:
    """Eq. (21) as a :class:`LossSpec`, ``n = 1``, weight 1.

    Layouts with ``E_g, E_R, E_T, E_S`` (energy, TDE2 states): ``c = 1`` on those entries,
    ``a_k = E*``. The standard state (deviation G4): ``c = grad 1^T E(x_lin)``,
    ``a_k = E* - 1^T E(x_lin) + c^T x_lin``; ``x_lin`` (the plan's start state) is then required."""
    check_horizon(H)
    names = layout_names(layout)
    if all(n in names for n in ENERGY_ENTRIES):
        row, target = selector_row(names, dict.fromkeys(ENERGY_ENTRIES, 1.0)), float(E_star)
    elif all(n in names for n in ("P_z", "P_R_dot", "P_T_dot", *SPRING_ENTRIES)):
        if x_lin is None:
            raise ValueError("the standard state has no energy entries: pass x_lin, the point about "
                             "which Eq. (21)'s energy sum is linearised (deviation G4)")
        # Deviation: G4 -- Eq. (21) for the standard state uses a first-order expansion of the energy sum.
        from eed.states import StandardState

        if names != StandardState.names():
            raise ValueError("linearised Eq. (21) is implemented for eed.states.StandardState only")
        x_lin = np.asarray(x_lin, dtype=float)
        value, row = standard_state_energy(x_lin, robot)
        target = float(E_star) - value + float(row @ x_lin)
    else:
        raise KeyError(f"state layout {names} has neither the energies {ENERGY_ENTRIES} nor the "
                       "standard-state entries needed for Eq. (21)")
    return LossSpec(weights=np.ones(1), C=row[None, :], a=np.full((H, 1), target))


# --- Eq. (23): SS ----------------------------------------------------------------------------------


def ss_loss(phi_ref, psi_ref, phi_swg, psi_swg, theta_T) -> np.ndarray:
    """Eq. (23) for point states: ``-0.5 exp(-|phi* - phi_swg|) - 0.5 exp(-|psi* - psi^w_swg|)``
    with ``psi^w_swg = psi_swg + theta_T`` (Eq. 33)."""
    phi_err = np.asarray(phi_ref, dtype=float) - np.asarray(phi_swg, dtype=float)
    psi_err = np.asarray(psi_ref, dtype=float) - (np.asarray(psi_swg, dtype=float) + theta_T)
    return -0.5 * np.exp(-np.abs(phi_err)) - 0.5 * np.exp(-np.abs(psi_err))


def extrapolate_support_orientation(psi_sup_w: float, psi_sup_w_dot: float, H: int,
                                    dt: float = _R.dt, first_step: int = 2) -> np.ndarray:
    """``psi^w_sup,k = psi^w_sup + (first_step + k - 1) dt psi^w_sup_dot`` for k = 1..H (deviation G5).

    ``first_step = 2`` fits the ahead scheme of Sec. III-D: measured at t, the plan starts from the
    predicted x_{t+1} and its first evaluated state is x_{t+2}."""
    check_horizon(H)
    # Deviation: G5 -- the paper does not say how the per-step references of Eq. (23) are obtained.
    if not (np.isfinite(psi_sup_w) and np.isfinite(psi_sup_w_dot)):
        raise ValueError("support orientation and its rate must be finite")
    return psi_sup_w + (first_step + np.arange(H)) * dt * psi_sup_w_dot


def ss_targets(psi_sup_w_seq, robot: RobotParams = _R, gait: GaitParams = _G,
               shape: SwingReferenceParams = SwingReferenceParams()) -> np.ndarray:
    """Per-step SS references ``[phi_k*, psi_k*]`` (H, 2) from forecast support orientations (H,):
    ``phi_k* = arccos(S_L / l_leg)``, ``psi_k* = S_psi`` (Eq. 12-13)."""
    ref = swing_reference(np.asarray(psi_sup_w_seq, dtype=float).reshape(-1), robot, gait, shape)
    return np.stack([ref.phi, ref.psi_w], axis=-1)


def ss_loss_spec(layout, psi_sup_w_seq, robot: RobotParams = _R, gait: GaitParams = _G,
                 shape: SwingReferenceParams = SwingReferenceParams(), targets=None) -> LossSpec:
    """Eq. (23) as a :class:`LossSpec`: weights (0.5, 0.5), rows ``phi_swg`` and
    ``psi_swg + theta_T``, targets ``a = ss_targets(psi_sup_w_seq)`` (H, 2) (or ``targets`` when the
    caller has computed them already)."""
    a = ss_targets(psi_sup_w_seq, robot, gait, shape) if targets is None else np.asarray(targets, float)
    return LossSpec(weights=np.array([0.5, 0.5]), C=_ss_rows(layout_names(layout)), a=a)


@functools.lru_cache(maxsize=16)
def _ss_rows(names: tuple[str, ...]) -> np.ndarray:
    """The two selector rows of Eq. (23) for a layout (cached; read-only)."""
    rows = np.stack([selector_row(names, {"phi_swg": 1.0}),
                     selector_row(names, {"psi_swg": 1.0, "theta_T": 1.0})])
    rows.setflags(write=False)
    return rows


def check_horizon(H) -> None:
    """Raise unless H is a positive integer (a planning horizon in steps)."""
    if not (isinstance(H, (int, np.integer)) and H >= 1):
        raise ValueError(f"horizon H must be a positive integer, got {H!r}")


__all__: Sequence[str] = (
    "ENERGY_ENTRIES", "LossSpec", "ds_loss", "ds_loss_spec", "evaluate", "extrapolate_support_orientation",
    "layout_names", "selector_row", "ss_loss", "ss_loss_spec", "ss_targets", "standard_state_energy",
)
