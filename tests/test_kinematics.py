"""Appendix A, Eq. (33)-(38): round trips, rates vs finite differences, numeric == CasADi twin."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from eed import kinematics as k
from eed import symbolic
from eed.params import DEG, RobotParams
from tests import strategies as S

R = RobotParams()
SYM = symbolic.kinematics(R)


@given(S.phi, S.psi)
def test_task_local_round_trip(phi, psi):
    t1, t2 = k.local_from_task(phi, psi)
    phi2, psi2 = k.task_from_local(t1, t2)
    assert abs(phi2 - phi) < 1e-12 and abs(psi2 - psi) < 1e-12


@given(S.theta1, S.theta2)
def test_local_task_round_trip(t1, t2):
    t1b, t2b = k.local_from_task(*k.task_from_local(t1, t2))
    assert abs(t1b - t1) < 1e-12 and abs(t2b - t2) < 1e-12


@given(S.psi, S.theta_T)
def test_world_round_trip_eq33(psi, theta_T):
    psi_w = k.world_orientation(psi, theta_T)
    assert abs(psi_w - (psi + theta_T)) < 1e-15
    assert abs(k.torso_relative_orientation(psi_w, theta_T) - psi) < 1e-12


@given(S.rate, S.rate)
def test_velocity_maps_are_inverse(phi_dot, psi_dot):
    t1d, t2d = k.local_rates_from_task(phi_dot, psi_dot)
    a, b = k.task_rates_from_local(t1d, t2d)
    assert abs(a - phi_dot) < 1e-12 and abs(b - psi_dot) < 1e-12


@given(S.joint_vectors())
def test_eq38_joint_is_actuator_plus_spring(vectors):
    act, spr = vectors
    np.testing.assert_allclose(k.joint_angles(act, spr), act + spr, atol=0)


@given(S.phi, S.psi)
def test_foot_from_parallelogram_matches_eq36(phi, psi):
    t1, t2 = k.local_from_task(phi, psi)
    foot = k.foot_position_local(t1, t2)
    L = k.leg_length(phi)
    assert abs(np.linalg.norm(foot) - L) < 1e-12
    # psi > 0 puts the foot behind the hip (convention C1): foot = L (-sin psi, -cos psi).
    np.testing.assert_allclose(foot, L * np.array([-np.sin(psi), -np.cos(psi)]), atol=1e-12)


@given(S.phi, S.psi, S.rate, S.rate)
def test_leg_rate_eq37_is_compression_rate_against_finite_difference(phi, psi, phi_dot, psi_dot):
    # dL/dt by central finite difference of |foot| along the motion.
    h = 1e-6
    def length_at(s):
        t1, t2 = k.local_from_task(phi + s * phi_dot, psi + s * psi_dot)
        return np.linalg.norm(k.foot_position_local(t1, t2))
    fd = (length_at(h) - length_at(-h)) / (2 * h)
    assert abs(k.leg_extension_rate(phi, phi_dot) - fd) < 1e-6
    # Eq. (37) as printed is the negative of dL/dt (deviation D1).
    assert abs(k.leg_compression_rate(phi, phi_dot) + fd) < 1e-6


@given(S.phi, S.rate)
def test_phi_rate_from_extension_rate_inverts(phi, phi_dot):
    L_dot = k.leg_extension_rate(phi, phi_dot)
    assert abs(k.phi_rate_from_extension_rate(phi, L_dot) - phi_dot) < 1e-9
    # A kick (positive extension) makes phi decrease.
    assert k.phi_rate_from_extension_rate(phi, 0.5) < 0


def test_phi_from_length_and_errors():
    assert abs(k.phi_from_length(k.leg_length(0.3)) - 0.3) < 1e-12
    with pytest.raises(ValueError):
        k.phi_from_length(0.6)
    with pytest.raises(ValueError):
        k.phi_rate_from_extension_rate(0.0, 1.0)


@given(S.phi, S.psi, S.theta_T, S.rate, S.rate, S.rate)
def test_hip_velocity_matches_finite_difference(phi, psi, theta_T, phi_dot, psi_dot, theta_T_dot):
    h = 1e-6
    def hip(s):
        p = phi + s * phi_dot
        psi_w = k.world_orientation(psi + s * psi_dot, theta_T + s * theta_T_dot)
        return k.hip_relative_to_foot(k.leg_length(p), psi_w)
    fd = (hip(h) - hip(-h)) / (2 * h)
    v = k.hip_velocity_relative_to_foot(k.leg_length(phi), k.leg_extension_rate(phi, phi_dot),
                                        k.world_orientation(psi, theta_T), psi_dot + theta_T_dot)
    np.testing.assert_allclose(v, fd, atol=1e-6)


@given(S.phi, S.psi, S.theta_T)
def test_world_foot_and_hip_are_consistent(phi, psi, theta_T):
    # Rotating the torso-frame foot by theta_T must give the foot at psi^w = psi + theta_T (Eq. 33).
    t1, t2 = k.local_from_task(phi, psi)
    hip = np.array([1.0, 0.5])
    foot = k.foot_position_world(hip, t1, t2, theta_T)
    np.testing.assert_allclose(hip - foot, k.hip_relative_to_foot(k.leg_length(phi),
                                                                   k.world_orientation(psi, theta_T)),
                               atol=1e-12)


def test_stance_pose_numbers():
    # geometry-and-energy.md: phi in [14, 37], psi in [-14, 14] deg -> theta1 in [39, 90], theta2 in [-20, 31].
    t1, t2 = k.local_from_task(np.array([14, 37, 14, 37]) * DEG, np.array([14, 14, -14, -14]) * DEG)
    np.testing.assert_allclose(np.degrees(t1), [62, 39, 90, 67], atol=1e-9)
    np.testing.assert_allclose(np.degrees(t2), [-20, 3, 8, 31], atol=1e-9)


# --- numeric == symbolic (values and Jacobians) -----------------------------------------------------


@given(S.theta1, S.theta2)
def test_numeric_equals_symbolic_values(t1, t2):
    phi, psi = k.task_from_local(t1, t2)
    phi_s, psi_s = SYM["task_from_local"](t1, t2)
    assert abs(float(phi_s) - phi) < 1e-12 and abs(float(psi_s) - psi) < 1e-12
    np.testing.assert_allclose(np.array(SYM["foot"](t1, t2)).ravel(), k.foot_position_local(t1, t2),
                               atol=1e-12)
    assert abs(float(SYM["leg_length"](t1, t2)) - k.leg_length(phi)) < 1e-12


@given(S.phi, S.psi)
def test_symbolic_inverse_equals_numeric_inverse(phi, psi):
    t1s, t2s = SYM["local_from_task"](phi, psi)
    t1, t2 = k.local_from_task(phi, psi)
    assert abs(float(t1s) - t1) < 1e-12 and abs(float(t2s) - t2) < 1e-12


@given(S.phi, S.psi, S.rate, S.rate)
def test_symbolic_velocity_map_equals_numeric(phi, psi, phi_dot, psi_dot):
    a, b = SYM["local_rates_from_task"](phi, psi, phi_dot, psi_dot)
    t1d, t2d = k.local_rates_from_task(phi_dot, psi_dot)
    assert abs(float(a) - t1d) < 1e-12 and abs(float(b) - t2d) < 1e-12
    # and the symbolic chain-rule leg rate equals dL/dt from Eq. (37) with its sign flipped
    t1, t2 = k.local_from_task(phi, psi)
    assert abs(float(SYM["leg_rate"](t1, t2, t1d, t2d)) - k.leg_extension_rate(phi, phi_dot)) < 1e-10


@given(S.theta1, S.theta2)
def test_symbolic_jacobian_equals_numeric_finite_difference(t1, t2):
    J = np.array(SYM["foot_jacobian"](t1, t2))
    h = 1e-6
    fd = np.column_stack([
        (k.foot_position_local(t1 + h, t2) - k.foot_position_local(t1 - h, t2)) / (2 * h),
        (k.foot_position_local(t1, t2 + h) - k.foot_position_local(t1, t2 - h)) / (2 * h),
    ])
    np.testing.assert_allclose(J, fd, atol=1e-7)
