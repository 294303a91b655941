"""The loop's timing: the moment a command acts, and the state at that moment (Sec. III-D).

With a command latency d (``LearnConfig.command_latency``) the command computed from frame t acts
over ``[t + d, t + 1 + d]`` (:mod:`eed.sim.latency`). Two frames follow from that:

* :func:`extrapolate`: the frame at t + d *predicted* from frame t at its measured rates (theta_act,
  theta_spr and theta_T advanced by d times their rates; the foot forces left as measured). The
  "u* + predictor" baseline and ``predict = "constant-rate"`` compute u*, the holds and the box
  from it;
* :func:`interpolate`: the frame at t + d *in hindsight*, once frame t+1 is in, linear between the
  two. The transition of the command c_t is then ``(x(t + d), c_t, x(t + 1 + d))``: c_t alone acts
  over it. Deviation L18: a sample pairs the states at the moments a command starts and stops
  acting, not at the frames.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from eed import kinematics
from eed.gait.phases import DS, SS, GaitPhase, transition
from eed.observation import SensorFrame
from eed.params import GaitParams, RobotParams
from eed.states import measure_leg


def extrapolate(frame: SensorFrame, lead: float) -> SensorFrame:
    """``frame`` advanced by ``lead`` seconds at its measured rates."""
    if lead == 0.0:
        return frame
    return dataclasses.replace(frame, t=frame.t + lead,
                               theta_act=frame.theta_act + lead * frame.theta_act_dot,
                               theta_spr=frame.theta_spr + lead * frame.theta_spr_dot,
                               theta_T=frame.theta_T + lead * frame.theta_T_dot)


def extrapolate_accelerating(frame: SensorFrame, previous: SensorFrame | None, lead: float) -> SensorFrame:
    """``frame`` advanced by ``lead`` seconds at its measured rates and at the accelerations between
    ``previous`` and ``frame`` (option L27, the hand-made control of the learned frame, L26): angles
    by ``v lead + a lead^2 / 2``, rates by ``a lead``. Without a ``previous`` frame, :func:`extrapolate`."""
    if lead == 0.0 or previous is None or not frame.t > previous.t:
        return extrapolate(frame, lead)
    h = frame.t - previous.t

    def advance(p, v, v_prev):
        a = (np.asarray(v, dtype=float) - v_prev) / h
        return p + lead * v + 0.5 * lead * lead * a, v + lead * a

    act, act_dot = advance(frame.theta_act, frame.theta_act_dot, previous.theta_act_dot)
    spr, spr_dot = advance(frame.theta_spr, frame.theta_spr_dot, previous.theta_spr_dot)
    T, T_dot = advance(frame.theta_T, frame.theta_T_dot, previous.theta_T_dot)
    return dataclasses.replace(frame, t=frame.t + lead, theta_act=act, theta_spr=spr, theta_T=float(T),
                               theta_act_dot=act_dot, theta_spr_dot=spr_dot, theta_T_dot=float(T_dot))


def interpolate(a: SensorFrame, b: SensorFrame, f: float) -> SensorFrame:
    """The frame a fraction ``f`` (in [0, 1]) of the way from ``a`` to ``b``, linear in every reading;
    the extras of the nearer frame."""
    if not 0.0 <= f <= 1.0:
        raise ValueError(f"f must lie in [0, 1], got {f!r}")

    def mix(u, v):
        return (1.0 - f) * u + f * v

    return SensorFrame(t=mix(a.t, b.t), theta_act=mix(a.theta_act, b.theta_act),
                       theta_spr=mix(a.theta_spr, b.theta_spr), theta_act_dot=mix(a.theta_act_dot, b.theta_act_dot),
                       theta_spr_dot=mix(a.theta_spr_dot, b.theta_spr_dot), theta_T=mix(a.theta_T, b.theta_T),
                       theta_T_dot=mix(a.theta_T_dot, b.theta_T_dot), F_foot=mix(a.F_foot, b.F_foot),
                       extras=(a if f < 0.5 else b).extras)


def swing_clearance(frame: SensorFrame, support: int, robot: RobotParams = RobotParams()) -> float:
    """Height of the swing foot above the support foot, m, from the legs' kinematics (Eq. 33-36):
    ``P_z`` from the support leg minus ``P_z`` from the swing leg. 0 when both feet touch flat
    ground; > 0 with the swing foot lifted."""
    heights = [float(kinematics.hip_relative_to_foot(leg.L, leg.psi_w)[1])
               for leg in (measure_leg(frame, support, robot), measure_leg(frame, 1 - support, robot))]
    return heights[0] - heights[1]


def predicted_phase(state: GaitPhase, frame: SensorFrame, previous: SensorFrame | None, lead: float,
                    robot: RobotParams = RobotParams(), gait: GaitParams = GaitParams(),
                    ahead: SensorFrame | None = None) -> GaitPhase:
    """The phase of Sec. IV-C1's rule ``lead`` seconds after ``frame`` (option L23), the tracker's
    ``state`` being that of ``frame``:

    * DS: lift-off when the support foot's force extrapolated at its rate between ``previous`` and
      ``frame`` falls to F_liftoff;
    * SS: touchdown when the swing foot is coming down (its clearance above the support foot falls
      from ``frame`` to the frame extrapolated by ``lead``) and reaches the support foot's height
      (clearance <= 0; on flat ground).

    Without a ``previous`` frame (the first step) DS is kept. ``ahead``: the frame at ``lead`` to read
    the touchdown in (default: ``frame`` extrapolated at its rates; option L29: the learned frame)."""
    if lead == 0.0:
        return state
    F = np.abs(np.asarray(frame.F_foot, dtype=float)).copy()
    if state.phase == DS:
        if previous is None or not frame.t > previous.t:
            return state
        F_prev = np.abs(np.asarray(previous.F_foot, dtype=float))
        F = F + lead * (F - F_prev) / (frame.t - previous.t)
    elif state.phase == SS:
        now = swing_clearance(frame, state.support, robot)
        then = swing_clearance(extrapolate(frame, lead) if ahead is None else ahead, state.support, robot)
        if then <= 0.0 and then < now:
            F[state.swing] = max(F[state.swing], gait.F_touchdown)
    return transition(state, F, gait)[0]
