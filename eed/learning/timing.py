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

from eed.observation import SensorFrame


def extrapolate(frame: SensorFrame, lead: float) -> SensorFrame:
    """``frame`` advanced by ``lead`` seconds at its measured rates."""
    if lead == 0.0:
        return frame
    return dataclasses.replace(frame, t=frame.t + lead,
                               theta_act=frame.theta_act + lead * frame.theta_act_dot,
                               theta_spr=frame.theta_spr + lead * frame.theta_spr_dot,
                               theta_T=frame.theta_T + lead * frame.theta_T_dot)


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
