"""One control step's planning problem: the loss of Eq. (21)/(23) and the control space of
Eq. (24)-(30) for the plan's start state, in whichever state formulation (Sec. IV-C3/4, V-A1).

The pMPC of Eq. (2) minimises ``sum_k E[l(x_k)]`` over controls inside the boxes. This module
assembles, from a start state ``x`` (under the ahead scheme of Sec. III-D: the predicted next state
``x_hat_{t+1}``) and its layout (:class:`eed.states.NamedState` subclass):

* the named quantities the losses and control spaces need (:func:`planning_quantities`): task angles,
  torso pitch and the energies E_g, E_T (signed) -- read from the energy/TDE2 entries, or written from
  the standard state's ``P_z``, ``P_T_dot`` (``E_g = m g P_z``, ``E_T = sign(P_T_dot) 0.5 m P_T_dot^2``);
* the DS problem: :func:`eed.gait.losses.ds_loss_spec` and :func:`eed.gait.control_space.ds_control_space`
  with the psi_sup hold rate the controller will add (:func:`eed.gait.controller.ds_holds`);
* the SS problem: the support orientation ``psi^w_sup = psi_sup + theta_T`` of ``x`` extrapolated one
  step per horizon step at ``psi_sup_w_dot`` (deviation G5), the swing references at those
  orientations (Eq. 12-13), :func:`eed.gait.losses.ss_loss_spec` and
  :func:`eed.gait.control_space.ss_control_space`.

``mode="none"`` gives "No pMPC": :func:`theoretical_control` is the first box's (degenerate) value.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eed.gait import control_space as cs
from eed.gait import losses as gl
from eed.gait.controller import HoldGains, ds_holds
from eed.gait.phases import DS, SS, Phase
from eed.gait.reference import SwingReferenceParams, ds_reference
from eed.params import GaitParams, PlannerParams, RobotParams

_R = RobotParams()
_G = GaitParams()
_P = PlannerParams()


@dataclass(frozen=True)
class PlanningQuantities:
    """Named quantities of a state that the losses and control spaces use (rad, J)."""

    phi_swg: float
    psi_swg: float
    phi_sup: float
    psi_sup: float
    theta_T: float
    E_g: float
    E_T: float
    """Signed tangential energy, Eq. (18)."""

    @property
    def psi_swg_w(self) -> float:
        """Eq. (33): ``psi^w_swg = psi_swg + theta_T``."""
        return self.psi_swg + self.theta_T

    @property
    def psi_sup_w(self) -> float:
        """Eq. (33): ``psi^w_sup = psi_sup + theta_T``."""
        return self.psi_sup + self.theta_T


def planning_quantities(x, layout, robot: RobotParams = _R) -> PlanningQuantities:
    """Read :class:`PlanningQuantities` from a state vector ``x`` (D,) of ``layout``."""
    names = gl.layout_names(layout)
    x = np.asarray(x, dtype=float)
    if x.shape != (len(names),) or not np.all(np.isfinite(x)):
        raise ValueError(f"state must be a finite vector of shape ({len(names)},), got {x.shape}")
    v = dict(zip(names, map(float, x)))
    missing = [n for n in ("phi_swg", "psi_swg", "phi_sup", "psi_sup", "theta_T") if n not in v]
    if missing:
        raise KeyError(f"state layout lacks {missing} (entries: {names})")
    if "E_g" in v and "E_T" in v:
        E_g, E_T = v["E_g"], v["E_T"]
    elif "P_z" in v and "P_T_dot" in v:
        E_g = robot.m * robot.g * v["P_z"]
        E_T = float(np.sign(v["P_T_dot"])) * 0.5 * robot.m * v["P_T_dot"] ** 2
    else:
        raise KeyError(f"state layout has neither E_g/E_T nor P_z/P_T_dot (entries: {names})")
    return PlanningQuantities(v["phi_swg"], v["psi_swg"], v["phi_sup"], v["psi_sup"], v["theta_T"],
                              E_g, E_T)


@dataclass(frozen=True)
class StepProblem:
    """What the planner needs for one control step: the loss and the per-step control bounds."""

    phase: Phase
    loss: gl.LossSpec | None
    """None when built with ``with_loss=False`` (:func:`step_box`)."""
    box: cs.ControlBox
    reference: np.ndarray | None = None
    """SS: the swing references ``[phi*, psi^w*]`` (Eq. 12-13) of the first horizon step; None in DS."""


def step_problem(phase: Phase, x, layout, psi_sup_w_dot: float, H: int = _P.H,
                 mode: cs.Mode = "state-aware", delta: float = _P.delta_sim,
                 robot: RobotParams = _R, gait: GaitParams = _G, planner: PlannerParams = _P,
                 gains: HoldGains = HoldGains(),
                 shape: SwingReferenceParams = SwingReferenceParams(),
                 params: cs.ControlSpaceParams = cs.ControlSpaceParams(),
                 phi_sup_act: float | None = None, with_loss: bool = True) -> StepProblem:
    """The DS or SS planning problem from the start state ``x``.

    ``psi_sup_w_dot`` is the support leg's world rotation rate used to forecast the SS references
    (deviation G5), e.g. ``m.sup.psi_dot + frame.theta_T_dot`` from :func:`eed.states.measure`;
    it is ignored in DS. ``phi_sup_act``, the support leg's actuator-side inner angle (Eq. 34 of
    ``theta_act``), feeds the DS knee guard (:func:`eed.gait.control_space.ds_control_space`); without
    it the guard uses ``phi_sup``. For the standard state, the DS loss is linearised about ``x``
    (deviation G4). ``with_loss=False`` leaves the loss out (None): :func:`step_box`."""
    q = planning_quantities(x, layout, robot)
    if phase == DS:
        E_star = ds_reference(robot, gait).E_star
        hold = float(ds_holds(q.phi_swg, q.psi_swg, q.psi_sup, q.theta_T, gains, robot, gait)[2])
        box = cs.ds_control_space(q.E_g, q.E_T, q.phi_sup, hold, E_star, H, mode, delta, robot, params,
                                  phi_guard=phi_sup_act)
        return StepProblem(DS, gl.ds_loss_spec(layout, H, E_star, x_lin=x, robot=robot) if with_loss else None,
                           box)
    if phase == SS:
        psi_seq = gl.extrapolate_support_orientation(q.psi_sup_w, psi_sup_w_dot, H, robot.dt, first_step=1)
        targets = gl.ss_targets(psi_seq, robot, gait, shape)
        box = cs.ss_control_space(q.phi_swg, q.psi_swg_w, targets[:, 0], targets[:, 1], H, mode, delta,
                                  planner.alpha, robot, params)
        loss = gl.ss_loss_spec(layout, psi_seq, robot, gait, shape, targets) if with_loss else None
        return StepProblem(SS, loss, box, reference=targets[0])
    raise ValueError(f"phase must be 'DS' or 'SS', got {phase!r}")


def step_box(phase: Phase, x, layout, psi_sup_w_dot: float, **kwargs) -> cs.ControlBox:
    """Only the control space of :func:`step_problem` (its arguments, the same numbers), without
    building the loss: what a control step needs before its command goes out."""
    return step_problem(phase, x, layout, psi_sup_w_dot, with_loss=False, **kwargs).box


def theoretical_control(phase: Phase, x, layout, psi_sup_w_dot: float, **kwargs) -> np.ndarray:
    """"No pMPC" (Sec. V-A2): the feasible theoretical control u* of Eq. (26) or (27)-(28) for the
    first step, ``(1,)`` in DS, ``(2,)`` in SS."""
    return step_problem(phase, x, layout, psi_sup_w_dot, H=1, mode="none", **kwargs).box.lo[0].copy()
