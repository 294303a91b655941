"""Energies of the spring-loaded biped: Eq. (3)-(5), (8)-(10), (18), (19).

* Eq. (3): system energy ``E = [E_g, E_k, E_s] = [m |g| h, 0.5 m v**2 (element-wise), 0.5 (K Theta_S)^T Theta_S]``.
* Eq. (4): actuator energy ``E_act = 0.5 (J Theta_dot)^T Theta_dot + 0.5 (K Theta)^T Theta
  + integral (D Theta_dot)^T Theta_dot dt``, the integral of motion of ``tau = J Theta_ddot + K Theta + D Theta_dot``.
* Eq. (5): ``1^T E = E_act + const``: the energy the robot holds is set by the actuators.
* Eq. (8)-(10), (19): the target energy ``E* = m |g| L_stan + 0.5 m v_p**2`` and its parts.
* Eq. (18): the robot's energy 4-vector ``[E_g, E_R, sign(P_T_dot) E_T, E_S]`` with the CoM kinetic
  energy split into a radial and a tangential part with respect to the support leg.

Pure functions over arrays. The independent twin is :mod:`eed.symbolic`; closed-form systems that
exchange these energies are integrated in ``tests/test_energy.py``.
"""

from __future__ import annotations

import numpy as np

from eed.params import GaitParams, RobotParams

_R = RobotParams()
_G = GaitParams()


def gravitational_energy(h, m: float = _R.m, g: float = _R.g):
    """Eq. (3), first entry: ``E_g = m |g| h`` for a CoM height h (m) above the reference."""
    return m * g * np.asarray(h, dtype=float)


def kinetic_energy(v, m: float = _R.m):
    """Eq. (3), second entry: ``E_k = 0.5 m v**2`` element-wise over the velocity components."""
    return 0.5 * m * np.asarray(v, dtype=float) ** 2


def elastic_energy(theta_s, K) -> np.ndarray:
    """Eq. (3), third entry: ``E_s = 0.5 (K Theta_S)^T Theta_S``.

    ``K`` is a (k, k) stiffness matrix or the (k,) diagonal; ``theta_s`` has shape (..., k)."""
    theta_s = np.asarray(theta_s, dtype=float)
    K = np.asarray(K, dtype=float)
    Ktheta = theta_s * K if K.ndim == 1 else theta_s @ K.T
    return 0.5 * np.sum(Ktheta * theta_s, axis=-1)


def system_energy(h, v, theta_s, K, m: float = _R.m, g: float = _R.g) -> np.ndarray:
    """Eq. (3): the vector ``E = [E_g, E_k (V entries), E_s]`` of shape (..., V + 2)."""
    E_g = np.asarray(gravitational_energy(h, m, g))[..., None]
    E_k = np.atleast_1d(kinetic_energy(v, m))
    E_s = np.asarray(elastic_energy(theta_s, K))[..., None]
    E_k = np.broadcast_to(E_k, E_g.shape[:-1] + E_k.shape[-1:])
    return np.concatenate([E_g, E_k, E_s], axis=-1)


def actuator_energy(theta, theta_dot, J, K, damping_work=0.0):
    """Eq. (4): ``E_act = 0.5 (J Theta_dot)^T Theta_dot + 0.5 (K Theta)^T Theta + W_D`` where
    ``W_D = integral (D Theta_dot)^T Theta_dot dt`` is passed in (see :func:`damping_work`).
    ``J`` and ``K`` are (k,) diagonals or (k, k) matrices."""
    return elastic_energy(theta_dot, J) + elastic_energy(theta, K) + np.asarray(damping_work, dtype=float)


def damping_work(t, theta_dot, D) -> np.ndarray:
    """The dissipated term of Eq. (4), ``integral_0^t (D Theta_dot)^T Theta_dot dt``, by the
    trapezoidal rule over samples ``theta_dot`` of shape (T, k) at times ``t`` (T,). Returns (T,)."""
    t = np.asarray(t, dtype=float)
    power = 2.0 * elastic_energy(theta_dot, D)  # (D theta_dot)^T theta_dot
    out = np.zeros_like(t)
    out[1:] = np.cumsum(0.5 * (power[1:] + power[:-1]) * np.diff(t))
    return out


def stance_length(robot: RobotParams = _R, gait: GaitParams = _G) -> float:
    """``L_stan = (l_thigh + l_shin) cos(phi_min)`` (Sec. IV-C1, Eq. 36): 0.48515 m."""
    return float(robot.l_leg * np.cos(gait.phi_min))


def lifted_length(robot: RobotParams = _R, gait: GaitParams = _G) -> float:
    """``L_lift = (l_thigh + l_shin) cos(phi_max)`` (Sec. IV-C1, Eq. 36): 0.39932 m."""
    return float(robot.l_leg * np.cos(gait.phi_max))


def target_gravitational_energy(robot: RobotParams = _R, gait: GaitParams = _G) -> float:
    """Eq. (9): ``E_g* = m |g| L_stan``."""
    return float(gravitational_energy(stance_length(robot, gait), robot.m, robot.g))


def target_kinetic_energy(robot: RobotParams = _R, gait: GaitParams = _G) -> float:
    """Eq. (10): ``E_k* = 0.5 m v_p**2`` (v_p along x only, so one entry is non-zero)."""
    return float(kinetic_energy(gait.v_p, robot.m))


def target_energy(robot: RobotParams = _R, gait: GaitParams = _G) -> float:
    """Eq. (8) / (19): ``E* = m |g| L_stan + 0.5 m v_p**2``: 54.44 J with g = 9.81 (the paper
    prints 54.426 J; deviation D2)."""
    return target_gravitational_energy(robot, gait) + target_kinetic_energy(robot, gait)


def radial_tangential_energies(P_R_dot, P_T_dot, m: float = _R.m):
    """The CoM kinetic energy split w.r.t. the support leg (Sec. IV-B):
    ``E_R = 0.5 m P_R_dot**2``, ``E_T = 0.5 m P_T_dot**2``. Returns ``(E_R, E_T)``."""
    return kinetic_energy(P_R_dot, m), kinetic_energy(P_T_dot, m)


def signed_tangential_energy(E_T, P_T_dot):
    """Eq. (18), third entry: ``(P_T_dot / |P_T_dot|) E_T``, positive walking forward; 0 when
    ``P_T_dot = 0`` (where the paper's quotient is undefined and E_T is 0 anyway)."""
    return np.sign(np.asarray(P_T_dot, dtype=float)) * np.asarray(E_T, dtype=float)


def energy_vector(P_z, P_R_dot, P_T_dot, theta_spr, K, m: float = _R.m, g: float = _R.g) -> np.ndarray:
    """Eq. (18): ``E = [E_g, E_R, sign(P_T_dot) E_T, E_S]`` of shape (..., 4)."""
    E_g = gravitational_energy(P_z, m, g)
    E_R, E_T = radial_tangential_energies(P_R_dot, P_T_dot, m)
    E_S = elastic_energy(theta_spr, K)
    return np.stack(np.broadcast_arrays(E_g, E_R, signed_tangential_energy(E_T, P_T_dot), E_S), axis=-1)
