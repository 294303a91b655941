"""Control strategy of Sec. IV-C3: planner controls Eq. (20), (22), PD holds, actuator commands.

* DS, Eq. (20): the planner (or u*) sets the kick ``u^DS = [phi_sup_dot]``; the other task-space
  variables are held. Interpretation (deviation row G2, ``geometry-and-energy.md``): the paper lists
  ``phi_sup, psi_sup, psi_swg`` as PD-held, but phi_sup is the controlled joint; we hold
  ``phi_swg`` at stance length (``R^DS: L_swg = L_stan``) and ``psi_sup``, ``psi_swg`` at their
  ``R^DS`` world orientations converted with Eq. (33): ``psi* = psi^w* - theta_T``.
* SS, Eq. (22): the planner sets the swing leg ``u^SS = [phi_swg_dot, psi_swg_dot]``; the support leg
  is held at stance length (``R^SS``) and its orientation moves the torso towards -5 deg.
* Task -> local: ``theta1_dot = -phi_dot - psi_dot``, ``theta2_dot = phi_dot - psi_dot`` per leg
  (:func:`eed.kinematics.local_rates_from_task`), then :func:`eed.actuation.clamp_actuator_velocities`
  (+-6 rad/s, never further beyond a joint limit): every command leaves through that one clamp.

The holds are proportional position loops around the velocity-controlled actuators,
``q_dot = K (q* - q)`` (gain K in 1/s): the servo's own velocity loop supplies the damping a PD
position loop would add on a torque-driven joint (interpretation, deviation row G2). The leg-length
holds measure the actuator-side inner angle by default (``HoldGains.length_hold``, deviation row
G10): holding the spring-inclusive phi closes a loop around the stance spring mode and takes away
most of its damping.

Torso loop sign (deviation row G3). The paper writes ``psi_sup = (-5 deg - theta_T)``. With the
support foot planted, ``psi_sup^w`` is set by where the hip is over the foot (slow pendulum motion),
and Eq. (33) gives ``theta_T = psi_sup^w - psi_sup``, hence ``theta_T_dot = psi_sup^w_dot -
psi_sup_dot``. The hold ``psi_sup_dot = K_T (theta_T - theta_T*)`` gives ``theta_T_dot = -K_T
(theta_T - theta_T*) + psi_sup^w_dot``: the torso error decays at rate K_T (stable). The literal sign
``psi_sup_dot = K_T (theta_T* - theta_T)`` gives ``+K_T``: the error grows (unstable). The stable law
is the same as holding the position target ``psi_sup* = psi_sup^w - theta_T*`` (the joint angle that
yields the desired pitch at the current leg orientation), which is what we implement:
``psi_sup_dot = K_T (psi_sup^w - theta_T* - psi_sup) = K_T (theta_T - theta_T*)``.
``tests/gait/test_controller.py`` checks both signs in closed form.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eed import kinematics
from eed.actuation import clamp_actuator_velocities
from eed.gait.phases import DS, SS, GaitPhase, ds_requirements
from eed.observation import SensorFrame, leg_slice
from eed.params import GaitParams, RobotParams, param
from eed.states import Measurements, measure

_R = RobotParams()
_G = GaitParams()


LENGTH_HOLDS = ("actuator", "joint")
"""What the leg-length holds measure: the actuator-side or the spring-inclusive inner angle phi."""


@dataclass(frozen=True)
class HoldGains:
    """Gains (velocity command per rad of error) and hold variable of the PD holds of Sec. IV-C3.

    Shared by every variant (state formulation, control space, terrain, speed): never tuned per
    ablation. The values below are chosen on the physical grounds given per field (the scripted
    prototype of ``walking-notes.md`` agrees with them; that is noted, not the reason)."""

    K_length: float = param(
        10.0, "K_phi", "1/s",
        "chosen here because a P loop on a velocity servo sampled at f = 40 Hz with one step of "
        "command delay, e_{k+1} = e_k - K dt e_{k-1}, has real (non-oscillating) roots only for "
        "K dt <= 1/4, i.e. K <= 10/s; 20/s (K dt = 0.5) rings (|z| = 0.71). Leg-length holds: phi_swg "
        "in DS, phi_sup in SS")
    K_orient: float = param(
        10.0, "K_psi", "1/s",
        "chosen here for the same reason as K_phi (largest non-oscillating gain at 40 Hz with one step "
        "of delay); holds psi_sup and psi_swg at R^DS during DS")
    K_torso: float = param(
        5.0, "K_T", "1/s",
        "chosen here: half of K_phi because theta_T is not collocated with the actuator (the torso "
        "responds through the hip springs, whose leg/torso modes lie at ~7-12 Hz per the walking "
        "notes), which adds phase lag to the loop; halving the bandwidth keeps margin. Torso hold via "
        "psi_sup in SS")
    length_hold: str = param(
        "actuator", "-", "-",
        "chosen here (interpretation G10): the leg-length holds act on the actuator-side inner angle "
        "(Eq. 34 of theta_act), so each leg is a passive spring of rest length L_stan. A hold on the "
        "spring-inclusive phi ('joint') closes an integrating loop around the stance spring mode: in a "
        "1-D stance model (torso mass m on the radial spring, 40 Hz zero-order hold) it cuts that "
        "mode's damping ratio from 0.20 to 0.07 at K_phi = 10/s and makes it unstable at 20/s; the "
        "actuator-side hold leaves 0.20 (tests/gait/test_controller.py). 'joint' is kept as an option")
    torso_feedforward: bool = param(
        False, "-", "-",
        "option beyond the paper (deviation G11), off by default (paper: P hold only): add the "
        "support leg's world rotation rate psi_sup^w_dot = P_T_dot / L_sup to the torso hold, which "
        "removes the steady lag psi_sup^w_dot / K_T (0.2 rad = 11.5 deg at 1 rad/s) of a P hold")

    def __post_init__(self) -> None:
        for name in ("K_length", "K_orient", "K_torso"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                raise ValueError(f"HoldGains.{name} must be finite and >= 0, got {value!r}")
        if self.length_hold not in LENGTH_HOLDS:
            raise ValueError(f"HoldGains.length_hold must be one of {LENGTH_HOLDS}, got {self.length_hold!r}")


@dataclass(frozen=True)
class TaskCommand:
    """Task-space velocity commands for both legs by role, rad/s."""

    phi_swg_dot: float
    psi_swg_dot: float
    phi_sup_dot: float
    psi_sup_dot: float


def ds_holds(phi_swg, psi_swg, psi_sup, theta_T, gains: HoldGains = HoldGains(),
             robot: RobotParams = _R, gait: GaitParams = _G):
    """PD holds during DS (interpretation G2): ``phi_swg_dot = K_phi (phi_min - phi_swg)`` (phi_swg
    actuator-side or spring-inclusive, per ``HoldGains.length_hold``),
    ``psi_swg_dot = K_psi ((-0.5 theta_stride - theta_T) - psi_swg)``,
    ``psi_sup_dot = K_psi ((+0.5 theta_stride - theta_T) - psi_sup)``.
    Returns ``(phi_swg_dot, psi_swg_dot, psi_sup_dot)``."""
    # Deviation: G2 -- the paper holds "phi_sup, psi_sup, psi_swg"; phi_sup is the kick, so we hold
    # phi_swg (L_swg = L_stan) instead, and psi at the R^DS world orientations via Eq. (33).
    req = ds_requirements(robot, gait)
    return (gains.K_length * (req.phi_swg - np.asarray(phi_swg, dtype=float)),
            gains.K_orient * (kinematics.torso_relative_orientation(req.psi_swg_w, theta_T) - psi_swg),
            gains.K_orient * (kinematics.torso_relative_orientation(req.psi_sup_w, theta_T) - psi_sup))


def ss_holds(phi_sup, theta_T, gains: HoldGains = HoldGains(), gait: GaitParams = _G,
             psi_sup_w_dot=0.0):
    """PD holds during SS: ``phi_sup_dot = K_phi (phi_min - phi_sup)`` (``R^SS``) and the torso
    loop ``psi_sup_dot = K_T (theta_T - theta_T*)`` with ``theta_T* = -5 deg`` (sign: see the module
    docstring, deviation G3), plus ``psi_sup_w_dot`` when ``gains.torso_feedforward`` (G11).
    Returns ``(phi_sup_dot, psi_sup_dot)``."""
    # Deviation: G3 -- the paper's "psi_sup = (-5 deg - theta_T)" taken with the sign that makes the
    # torso loop stable under Eq. (33) with a planted foot (theta_T = psi_sup^w - psi_sup).
    psi_sup_dot = gains.K_torso * (np.asarray(theta_T, dtype=float) - gait.theta_T_ss)
    if gains.torso_feedforward:
        # Deviation: G11 -- optional feedforward of the support leg's rotation (not in the paper).
        psi_sup_dot = psi_sup_dot + psi_sup_w_dot
    return gains.K_length * (gait.phi_min - np.asarray(phi_sup, dtype=float)), psi_sup_dot


def actuator_inner_angles(frame: SensorFrame, robot: RobotParams = _R) -> np.ndarray:
    """Eq. (34) on the actuator encoders only, ``0.5 (theta_knee - theta1^act + theta2^act)`` per leg
    (LEFT, RIGHT): the inner angle the leg would have with relaxed springs. Returns (2,)."""
    phi, _ = kinematics.task_from_local(frame.theta_act[[0, 2]], frame.theta_act[[1, 3]], robot.theta_knee)
    return np.asarray(phi)


def task_command(gait_phase: GaitPhase, m: Measurements, u, gains: HoldGains = HoldGains(),
                 robot: RobotParams = _R, gait: GaitParams = _G, phi_act=None) -> TaskCommand:
    """Combine the planner control ``u`` (Eq. 20 in DS: ``[phi_sup_dot]``; Eq. 22 in SS:
    ``[phi_swg_dot, psi_swg_dot]``) with the holds of the current phase.

    ``phi_act`` (2,): actuator-side inner angles per leg (LEFT, RIGHT), :func:`actuator_inner_angles`;
    required when ``gains.length_hold == "actuator"`` (the default), where the leg-length holds use
    them instead of the spring-inclusive ``m.swg.phi`` / ``m.sup.phi``."""
    u = np.atleast_1d(np.asarray(u, dtype=float))
    if not np.all(np.isfinite(u)):
        raise ValueError(f"planner control is not finite: {u.tolist()}")
    if gains.length_hold == "actuator":
        if phi_act is None:
            raise ValueError("length_hold='actuator' needs phi_act, the actuator-side inner angles "
                             "(actuator_inner_angles(frame))")
        phi_act = np.asarray(phi_act, dtype=float)
        # Deviation: G10 -- leg-length holds on the actuator-side phi (passive spring leg).
        phi_swg, phi_sup = float(phi_act[gait_phase.swing]), float(phi_act[gait_phase.support])
    else:
        phi_swg, phi_sup = m.swg.phi, m.sup.phi
    if gait_phase.phase == DS:
        if u.shape != (1,):
            raise ValueError(f"DS control is [phi_sup_dot] (Eq. 20), got shape {u.shape}")
        phi_swg_dot, psi_swg_dot, psi_sup_dot = ds_holds(phi_swg, m.swg.psi, m.sup.psi, m.theta_T,
                                                         gains, robot, gait)
        return TaskCommand(float(phi_swg_dot), float(psi_swg_dot), float(u[0]), float(psi_sup_dot))
    if gait_phase.phase == SS:
        if u.shape != (2,):
            raise ValueError(f"SS control is [phi_swg_dot, psi_swg_dot] (Eq. 22), got shape {u.shape}")
        phi_sup_dot, psi_sup_dot = ss_holds(phi_sup, m.theta_T, gains, gait,
                                            psi_sup_w_dot=m.P_T_dot / m.sup.L)
        return TaskCommand(float(u[0]), float(u[1]), float(phi_sup_dot), float(psi_sup_dot))
    raise ValueError(f"unknown phase {gait_phase.phase!r}")  # pragma: no cover - GaitPhase validates


def actuator_velocities(cmd: TaskCommand, support: int) -> np.ndarray:
    """Map task-space rates to the four joint-rate commands (joint order theta1 L, theta2 L,
    theta1 R, theta2 R) with ``theta1_dot = -phi_dot - psi_dot``, ``theta2_dot = phi_dot - psi_dot``.
    Not clamped: use :func:`actuator_commands`."""
    out = np.empty(4)
    for leg, (phi_dot, psi_dot) in ((support, (cmd.phi_sup_dot, cmd.psi_sup_dot)),
                                    (1 - support, (cmd.phi_swg_dot, cmd.psi_swg_dot))):
        out[leg_slice(leg)] = kinematics.local_rates_from_task(phi_dot, psi_dot)
    return out


def actuator_commands(cmd: TaskCommand, support: int, theta, robot: RobotParams = _R) -> np.ndarray:
    """:func:`actuator_velocities` passed through THE clamp,
    :func:`eed.actuation.clamp_actuator_velocities` (+-u_max, joint limits)."""
    return clamp_actuator_velocities(actuator_velocities(cmd, support), theta, robot)


def control(frame: SensorFrame, gait_phase: GaitPhase, u, gains: HoldGains = HoldGains(),
            robot: RobotParams = _R, gait: GaitParams = _G, measured: Measurements | None = None) -> np.ndarray:
    """One control step: measure (:func:`eed.states.measure`), add the holds to ``u``, map to the
    actuators and clamp. Returns the four safe actuator velocity commands, rad/s. ``measured``: the
    caller's ``measure(frame, gait_phase.support, robot)`` if it has it already (saves computing it
    again; it must be of this frame, support leg and robot)."""
    m = measure(frame, gait_phase.support, robot) if measured is None else measured
    cmd = task_command(gait_phase, m, u, gains, robot, gait, phi_act=actuator_inner_angles(frame, robot))
    return actuator_commands(cmd, gait_phase.support, frame.theta, robot)


@dataclass(frozen=True)
class Command:
    """What one control step sends, and what it amounts to."""

    actuators: np.ndarray
    """The four actuator velocity commands after THE clamp, rad/s."""
    u: np.ndarray
    """The task-space control they command (Eq. 20 in DS, Eq. 22 in SS), after the clamp: the control
    the transition sample records, which is the planner's only where the clamp left it alone."""


def commanded_control(actuators, gait_phase: GaitPhase) -> np.ndarray:
    """The task-space control of four (clamped) actuator commands: the rate map of Eq. (34)-(35)
    (:func:`eed.kinematics.task_rates_from_local`) on the support leg's phi in DS, ``[phi_sup_dot]``,
    and on the swing leg in SS, ``[phi_swg_dot, psi_swg_dot]``."""
    actuators = np.asarray(actuators, dtype=float)
    if gait_phase.phase == DS:
        phi_sup_dot, _ = kinematics.task_rates_from_local(*actuators[leg_slice(gait_phase.support)])
        return np.array([phi_sup_dot])
    phi_swg_dot, psi_swg_dot = kinematics.task_rates_from_local(*actuators[leg_slice(gait_phase.swing)])
    return np.array([phi_swg_dot, psi_swg_dot])


def command(frame: SensorFrame, gait_phase: GaitPhase, u, gains: HoldGains = HoldGains(),
            robot: RobotParams = _R, gait: GaitParams = _G, measured: Measurements | None = None) -> Command:
    """:func:`control`, with the task-space control the clamped commands amount to beside them."""
    actuators = control(frame, gait_phase, u, gains, robot, gait, measured)
    return Command(actuators, commanded_control(actuators, gait_phase))
