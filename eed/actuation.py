"""The one place where actuator commands are made safe (Sec. IV-A1, III-D).

Every command to the four actuators, from any controller, in simulation or on hardware, passes
through :func:`clamp_actuator_velocities` before it reaches an actuator:

* each velocity is limited to ``+-u_max`` (6 rad/s, Sec. IV-A1);
* a joint at or beyond a hardware limit (theta1 in [36.5, 143.5] deg, theta2 in [-40.5, 83.5] deg,
  Sec. III-D) may not be driven further out, only back in.

Commands that are NaN or infinite are rejected with :class:`CommandError`: a non-finite command is
a bug upstream, and silently replacing it would hide it.
"""

from __future__ import annotations

import numpy as np

from eed.params import RobotParams


class CommandError(ValueError):
    """An actuator command that cannot be made safe (wrong shape, NaN or infinite)."""


def joint_limits(robot: RobotParams) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper hardware limits for the joint 4-vector (theta1 L, theta2 L, theta1 R, theta2 R)."""
    lo = np.array([robot.theta1_min, robot.theta2_min, robot.theta1_min, robot.theta2_min])
    hi = np.array([robot.theta1_max, robot.theta2_max, robot.theta1_max, robot.theta2_max])
    return lo, hi


def clamp_actuator_velocities(u, theta, robot: RobotParams = RobotParams()) -> np.ndarray:
    """Clamp four actuator velocity commands ``u`` (rad/s) given joint angles ``theta`` (rad).

    Returns a new array with ``|u_i| <= u_max`` and ``u_i`` zeroed where it would push joint ``i``
    further beyond its hardware limit.
    """
    u = np.asarray(u, dtype=float)
    theta = np.asarray(theta, dtype=float)
    if u.shape != (4,) or theta.shape != (4,):
        raise CommandError(f"expected 4 commands and 4 joint angles, got shapes {u.shape}, {theta.shape}")
    if not np.all(np.isfinite(u)):
        raise CommandError(f"actuator command is not finite: {u.tolist()}")
    if not np.all(np.isfinite(theta)):
        raise CommandError(f"joint angles are not finite: {theta.tolist()}")
    out = np.clip(u, -robot.u_max, robot.u_max)
    lo, hi = joint_limits(robot)
    out[(theta <= lo) & (out < 0.0)] = 0.0
    out[(theta >= hi) & (out > 0.0)] = 0.0
    return out


def within_joint_limits(theta, robot: RobotParams = RobotParams()) -> bool:
    """True when every joint angle lies inside its hardware range (a trial ends otherwise on hardware)."""
    lo, hi = joint_limits(robot)
    theta = np.asarray(theta, dtype=float)
    return bool(np.all((theta >= lo) & (theta <= hi)))
