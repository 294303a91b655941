"""Local <-> task <-> world space conversions of the biped's legs: Appendix A, Eq. (33)-(38).

Spaces (Table I):

* local: joint angles theta1 (thigh) and theta2 (lever) of one leg, each the sum of an actuator and a
  spring reading, Eq. (38) ``theta_i = theta_i^act + theta_i^spr``;
* task: the leg's inner angle phi, Eq. (34), its orientation psi relative to the torso, Eq. (35), and
  its length L, Eq. (36), with the rate of Eq. (37);
* world: the leg's orientation in the world, Eq. (33) ``psi^w = psi + theta_T``, and the hip (CoM)
  position relative to the support foot.

Geometry (``../shared/design/geometry-and-energy.md``): the lever, rod, knee link and hip form a
parallelogram, so the shin's angle is ``theta2 + theta_knee`` and the foot is at
``l_thigh u(theta1) + l_shin u(theta2 + theta_knee)`` with ``u(t) = (-cos t, -sin t)`` in the torso's
(x, z) (conventions in :mod:`eed.params`). All functions are pure and broadcast over numpy arrays;
their independent twin is :mod:`eed.symbolic` (CasADi), checked in ``tests/test_kinematics.py``.
"""

from __future__ import annotations

import numpy as np

from eed.params import RobotParams

_R = RobotParams()


def link_direction(t):
    """Unit vector ``u(t) = (-cos t, -sin t)`` of a link at angle t in the torso's (x, z) plane."""
    t = np.asarray(t, dtype=float)
    return np.stack([-np.cos(t), -np.sin(t)], axis=-1)


# --- Eq. (38): joint = actuator + spring -----------------------------------------------------------


def joint_angles(theta_act, theta_spr):
    """Eq. (38): ``theta_i = theta_i^act + theta_i^spr``."""
    return np.asarray(theta_act, dtype=float) + np.asarray(theta_spr, dtype=float)


# --- Eq. (34)-(35) and their inverse: local <-> task -----------------------------------------------


def task_from_local(theta1, theta2, theta_knee: float = _R.theta_knee):
    """Eq. (34) ``phi = 0.5 (theta_knee - theta1 + theta2)`` and
    Eq. (35) ``psi = 0.5 (pi - theta_knee - theta1 - theta2)``. Returns ``(phi, psi)``."""
    theta1 = np.asarray(theta1, dtype=float)
    theta2 = np.asarray(theta2, dtype=float)
    phi = 0.5 * (theta_knee - theta1 + theta2)
    psi = 0.5 * (np.pi - theta_knee - theta1 - theta2)
    return phi, psi


def local_from_task(phi, psi, theta_knee: float = _R.theta_knee):
    """Inverse of Eq. (34)-(35): ``theta1 = pi/2 - phi - psi``,
    ``theta2 = pi/2 - theta_knee + phi - psi``. Returns ``(theta1, theta2)``."""
    phi = np.asarray(phi, dtype=float)
    psi = np.asarray(psi, dtype=float)
    return 0.5 * np.pi - phi - psi, 0.5 * np.pi - theta_knee + phi - psi


def task_rates_from_local(theta1_dot, theta2_dot):
    """Time derivative of Eq. (34)-(35): ``phi_dot = 0.5 (theta2_dot - theta1_dot)``,
    ``psi_dot = -0.5 (theta1_dot + theta2_dot)``. Returns ``(phi_dot, psi_dot)``."""
    theta1_dot = np.asarray(theta1_dot, dtype=float)
    theta2_dot = np.asarray(theta2_dot, dtype=float)
    return 0.5 * (theta2_dot - theta1_dot), -0.5 * (theta1_dot + theta2_dot)


def local_rates_from_task(phi_dot, psi_dot):
    """Velocity map task -> local: ``theta1_dot = -phi_dot - psi_dot``,
    ``theta2_dot = phi_dot - psi_dot``. Returns ``(theta1_dot, theta2_dot)``.

    Used to turn the planner's task-space controls (Eq. 20, 22) into actuator velocity commands;
    spring deflection rates are ignored there, as on the robot (the actuators are commanded)."""
    phi_dot = np.asarray(phi_dot, dtype=float)
    psi_dot = np.asarray(psi_dot, dtype=float)
    return -phi_dot - psi_dot, phi_dot - psi_dot


# --- Eq. (36)-(37): leg length and its rate --------------------------------------------------------


def leg_length(phi, l_leg: float = _R.l_leg):
    """Eq. (36): hip-foot distance ``L = (l_thigh + l_shin) cos(phi)``."""
    return l_leg * np.cos(np.asarray(phi, dtype=float))


def leg_compression_rate(phi, phi_dot, l_leg: float = _R.l_leg):
    """Eq. (37) as printed: ``L_dot = (l_thigh + l_shin) phi_dot sin(phi)``.

    Note the sign: this is ``-dL/dt``, the rate at which the leg *shortens* (phi grows as the knee
    bends). :func:`leg_extension_rate` is ``dL/dt``. See deviations.md, row D1."""
    return l_leg * np.asarray(phi_dot, dtype=float) * np.sin(np.asarray(phi, dtype=float))


def leg_extension_rate(phi, phi_dot, l_leg: float = _R.l_leg):
    """``dL/dt = -(l_thigh + l_shin) phi_dot sin(phi)``: the true time derivative of Eq. (36)."""
    return -leg_compression_rate(phi, phi_dot, l_leg)


def phi_from_length(L, l_leg: float = _R.l_leg):
    """Inverse of Eq. (36): ``phi = arccos(L / (l_thigh + l_shin))`` for ``0 <= L <= l_leg``."""
    ratio = np.asarray(L, dtype=float) / l_leg
    if np.any((ratio < 0.0) | (ratio > 1.0)):
        raise ValueError(f"leg length must lie in [0, {l_leg}] m, got {L!r}")
    return np.arccos(ratio)


def phi_rate_from_extension_rate(phi, L_ext_dot, l_leg: float = _R.l_leg):
    """Inverse of :func:`leg_extension_rate`: ``phi_dot = -dL/dt / ((l_thigh + l_shin) sin phi)``.

    Used to convert the kick of Eq. (26) (an extension rate) into ``phi_sup_dot``; a kick that
    extends the leg makes phi *decrease*."""
    s = np.sin(np.asarray(phi, dtype=float))
    if np.any(np.abs(s) < 1e-9):
        raise ValueError("phi is 0: the leg is straight and its length cannot change with phi")
    return -np.asarray(L_ext_dot, dtype=float) / (l_leg * s)


# --- Eq. (33): task <-> world ----------------------------------------------------------------------


def world_orientation(psi, theta_T):
    """Eq. (33): ``psi^w = psi + theta_T``."""
    return np.asarray(psi, dtype=float) + np.asarray(theta_T, dtype=float)


def torso_relative_orientation(psi_w, theta_T):
    """Inverse of Eq. (33): ``psi = psi^w - theta_T``."""
    return np.asarray(psi_w, dtype=float) - np.asarray(theta_T, dtype=float)


# --- Parallelogram geometry: where the links and the foot are --------------------------------------


def leg_points(theta1, theta2, robot: RobotParams = _R):
    """Positions, in the torso frame (hip at the origin, (x, z)), of the linkage's points:
    ``{"knee", "foot", "lever_tip", "rod_end"}``, each of shape ``(..., 2)``.

    The thigh runs hip -> knee at theta1; the lever runs hip -> lever tip at theta2; the rod (as long
    as the thigh, parallel to it) runs lever tip -> rod end; the knee link (as long as the lever,
    parallel to it) runs knee -> rod end, rigid with the shin at the fixed angle theta_knee, so the
    shin points along ``theta2 + theta_knee``."""
    u1 = link_direction(theta1)
    u2 = link_direction(theta2)
    knee = robot.l_thigh * u1
    lever_tip = robot.l_lever * u2
    return {
        "knee": knee,
        "foot": knee + robot.l_shin * link_direction(np.asarray(theta2) + robot.theta_knee),
        "lever_tip": lever_tip,
        "rod_end": lever_tip + robot.l_rod * u1,
    }


def foot_position_local(theta1, theta2, robot: RobotParams = _R):
    """Foot relative to the hip in the torso frame: ``l_thigh u(theta1) + l_shin u(theta2 + theta_knee)``."""
    return leg_points(theta1, theta2, robot)["foot"]


def rotate_torso_to_world(v, theta_T):
    """Rotate torso-frame (x, z) vectors into the world by the pitch theta_T (sense of Eq. 33:
    positive pitches the front down, i.e. a downward-pointing leg swings backward)."""
    v = np.asarray(v, dtype=float)
    c, s = np.cos(theta_T), np.sin(theta_T)
    x, z = v[..., 0], v[..., 1]
    return np.stack([c * x + s * z, -s * x + c * z], axis=-1)


def foot_position_world(hip, theta1, theta2, theta_T, robot: RobotParams = _R):
    """World (x, z) of the foot, given the hip's world (x, z), joint angles and torso pitch."""
    return np.asarray(hip, dtype=float) + rotate_torso_to_world(
        foot_position_local(theta1, theta2, robot), theta_T)


def hip_relative_to_foot(L, psi_w):
    """World (x, z) of the hip relative to the foot: ``(L sin psi^w, L cos psi^w)``.

    With psi^w > 0 the foot is behind the hip. This is how the CoM position is "approximated with the
    hip joint, obtained from support leg" (Table I)."""
    L = np.asarray(L, dtype=float)
    psi_w = np.asarray(psi_w, dtype=float)
    return np.stack([L * np.sin(psi_w), L * np.cos(psi_w)], axis=-1)


def hip_velocity_relative_to_foot(L, L_ext_dot, psi_w, psi_w_dot):
    """Time derivative of :func:`hip_relative_to_foot` for a foot at rest:
    ``L_dot (sin, cos) + L psi^w_dot (cos, -sin)``, with ``L_dot = dL/dt``."""
    L, L_ext_dot = np.asarray(L, dtype=float), np.asarray(L_ext_dot, dtype=float)
    psi_w, psi_w_dot = np.asarray(psi_w, dtype=float), np.asarray(psi_w_dot, dtype=float)
    s, c = np.sin(psi_w), np.cos(psi_w)
    return np.stack([L_ext_dot * s + L * psi_w_dot * c, L_ext_dot * c - L * psi_w_dot * s], axis=-1)


def radial_tangential_rates(L_ext_dot, L, psi_w_dot):
    """CoM velocity split w.r.t. the support leg (Sec. IV-B, Fig. 3c): the radial rate
    ``P_R_dot = dL/dt`` (positive when the leg extends) and the tangential rate
    ``P_T_dot = L psi^w_dot`` (positive when the hip moves forward over the foot)."""
    return np.asarray(L_ext_dot, dtype=float), np.asarray(L, dtype=float) * np.asarray(psi_w_dot, dtype=float)
