"""A passive demo of the replica: stand in double support, then retract one leg (no learning).

Scripted commands only, built with the task -> local velocity map of Appendix A
(``theta1_dot = -phi_dot - psi_dot``, ``theta2_dot = phi_dot - psi_dot``): the robot settles in the
default double-support pose, stands for ``t_stand`` with zero commands, then bends one knee at
``phi_dot = phi_rate`` for ``t_retract`` (the foot unloads and lifts: the DS -> SS event of Sec. IV-C1),
then holds. Nothing balances the torso, so after the retraction the robot tips over on its support
leg: this is a demo of the model and of the sensors, not of walking.

``python -m eed.sim.demo`` prints a table; ``python -m eed.sim.demo --png out.png`` also renders one
offscreen image (needs ``MUJOCO_GL=egl`` or ``osmesa``).
"""

from __future__ import annotations

import argparse

import numpy as np

from eed.kinematics import local_rates_from_task, task_from_local
from eed.observation import LEG_NAMES, RIGHT, SensorFrame, leg_slice
from eed.sim.env import WalkerEnv


def retraction_command(leg: int, phi_dot: float) -> np.ndarray:
    """Actuator velocities that bend ``leg`` at ``phi_dot`` (rad/s) with psi held, others zero."""
    u = np.zeros(4)
    u[leg_slice(leg)] = local_rates_from_task(phi_dot, 0.0)
    return u


def stand_then_retract(env: WalkerEnv | None = None, seed: int = 0, leg: int = RIGHT,
                       t_stand: float = 0.5, t_retract: float = 0.1, phi_rate: float = 6.0,
                       t_after: float = 0.5) -> list[SensorFrame]:
    """Frames (40 Hz, the reset frame first) of: settle + stand ``t_stand`` s, retract ``leg`` at
    ``phi_rate`` for ``t_retract`` s, hold for ``t_after`` s. Each frame's ``extras["qpos"]`` can be
    replayed in a viewer with ``env.model``."""
    env = WalkerEnv() if env is None else env
    dt = env.robot.dt
    frames = [env.reset(seed)]
    zero, bend = np.zeros(4), retraction_command(leg, phi_rate)
    for n, u in ((t_stand, zero), (t_retract, bend), (t_after, zero)):
        for _ in range(int(round(n / dt))):
            frames.append(env.step(u))
    return frames


def render_png(env: WalkerEnv, path: str, width: int = 960, height: int = 540) -> None:
    """Render the env's current state from the robot's right side (offscreen) into a PNG file."""
    import mujoco
    from PIL import Image  # noqa: PLC0415 - optional, only for this helper

    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    hip = env.data.site_xpos[env.ix.hip_site]
    cam.lookat[:] = (hip[0], 0.0, 0.3)
    cam.distance, cam.azimuth, cam.elevation = 1.6, 90.0, -5.0
    with mujoco.Renderer(env.model, height, width) as r:
        r.update_scene(env.data, cam)
        Image.fromarray(r.render()).save(path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--png", help="render the standing pose into this PNG file")
    args = ap.parse_args(argv)
    env = WalkerEnv()
    frames = stand_then_retract(env)
    print(f"{'t/s':>6} {'P_z/m':>7} {'theta_T/deg':>11} " + " ".join(
        f"{'phi_' + n + '/deg':>12} {'F_' + n + '/N':>8}" for n in LEG_NAMES))
    for f in frames[::2]:
        cols = []
        for leg in range(2):
            phi, _ = task_from_local(*f.theta[leg_slice(leg)])
            cols.append(f"{np.degrees(phi):12.1f} {f.F_foot[leg]:8.1f}")
        print(f"{f.t:6.3f} {f.extras['P_z_true']:7.4f} {np.degrees(f.theta_T):11.2f} " + " ".join(cols))
    if args.png:
        env.reset(0)
        render_png(env, args.png)
        print(f"wrote {args.png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
