"""Energy, Eq. (3)-(5), (8)-(10), (18): conservation and exchange on closed-form systems
integrated accurately, the actuator work of Eq. (4), and the CasADi twin."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from eed import energy, symbolic
from eed.params import RobotParams
from tests import strategies as S

R = RobotParams()
m, g = R.m, R.g


def integrate(rhs, y0, T, n=400):
    sol = solve_ivp(rhs, (0.0, T), y0, method="DOP853", rtol=1e-11, atol=1e-12,
                    t_eval=np.linspace(0.0, T, n))
    assert sol.success
    return sol.t, sol.y


@settings(max_examples=15)
@given(st.floats(0.01, 0.08), st.floats(-0.5, 0.5), st.floats(2e3, 2e4))
def test_spring_mass_conserves_and_exchanges_energy(z0, v0, k):
    # A mass on an undamped vertical spring under gravity: E_g + E_k + E_s of Eq. (3) is constant.
    rest = 0.5
    def rhs(t, y):
        return [y[1], -k * (y[0] - rest) / m - g]
    t, (z, v) = integrate(rhs, [rest + z0, v0], T=0.5)
    E = energy.system_energy(z, v[:, None], (z - rest)[:, None], [k], m, g)
    total = E.sum(axis=1)
    assert np.ptp(total) < 1e-7 * max(1.0, abs(total[0]))
    # Exchange is visible: the elastic and kinetic parts each swing by more than 10 mJ.
    assert np.ptp(E[:, 2]) > 1e-2 and np.ptp(E[:, 1]) > 1e-2


@settings(max_examples=15)
@given(st.floats(0.05, 1.2), st.floats(-1.0, 1.0), st.floats(0.2, 1.0))
def test_simple_pendulum_conserves_energy(a0, w0, l):
    def rhs(t, y):
        return [y[1], -g / l * np.sin(y[0])]
    t, (a, w) = integrate(rhs, [a0, w0], T=2.0)
    h = -l * np.cos(a)
    v = np.column_stack([l * w * np.cos(a), l * w * np.sin(a)])
    E = energy.system_energy(h, v, np.zeros((len(t), 1)), [0.0], m, g)
    assert np.ptp(E.sum(axis=1)) < 1e-8 * (m * g * l)
    assert np.ptp(E[:, 0]) > 1e-3  # gravitational <-> kinetic exchange


@settings(max_examples=12)
@given(st.floats(0.0, 0.25), st.floats(-0.6, 0.0), st.floats(0.2, 1.0), st.floats(3e3, 2e4))
def test_slip_radial_tangential_split_conserves_energy(psi0, r_dot0, psi_dot0, k):
    # Spring-loaded inverted pendulum about a planted foot (the support-leg picture of Eq. 18):
    # polar coordinates (r, psi^w), hip = (r sin psi, r cos psi). E_g + E_R + |E_T| + E_s is constant.
    r0 = 0.485
    def rhs(t, y):
        r, rd, p, pd = y
        rdd = r * pd**2 - g * np.cos(p) - k * (r - r0) / m
        pdd = (g * np.sin(p) - 2 * rd * pd) / r
        return [rd, rdd, pd, pdd]
    t, (r, rd, p, pd) = integrate(rhs, [r0, r_dot0, psi0, psi_dot0], T=0.15)
    keep = r * np.cos(p) > 0.2
    P_R_dot, P_T_dot = rd, r * pd
    E_vec = energy.energy_vector(r * np.cos(p), P_R_dot, P_T_dot, np.zeros((len(t), 4)),
                                 R.spring_constants, m, g)
    E_s = 0.5 * k * (r - r0) ** 2
    total = E_vec[:, 0] + E_vec[:, 1] + np.abs(E_vec[:, 2]) + E_s
    assert np.ptp(total[keep]) < 1e-7 * total[0]
    # E_R + |E_T| is the whole point-mass kinetic energy
    v = np.column_stack([rd * np.sin(p) + r * pd * np.cos(p), rd * np.cos(p) - r * pd * np.sin(p)])
    np.testing.assert_allclose(E_vec[:, 1] + np.abs(E_vec[:, 2]), energy.kinetic_energy(v, m).sum(1),
                               rtol=1e-10, atol=1e-12)
    # Eq. (18): the tangential entry is positive when moving forward (psi^w growing).
    assert np.all(np.sign(E_vec[:, 2][pd > 1e-6]) > 0)


@settings(max_examples=10)
@given(st.floats(0.01, 0.2), st.floats(5.0, 200.0), st.floats(0.1, 3.0), st.floats(0.5, 10.0))
def test_actuator_energy_eq4_equals_actuator_work(J, K, D, tau_amp):
    # tau = J theta_ddot + K theta + D theta_dot (the actuator equation of motion of Sec. III-B):
    # integral tau theta_dot dt = E_act(t) - E_act(0) with E_act of Eq. (4).
    def tau(t):
        return tau_amp * np.sin(7.0 * t) + 0.3 * tau_amp
    def rhs(t, y):
        th, thd, work = y
        return [thd, (tau(t) - K * th - D * thd) / J, tau(t) * thd]
    t, (th, thd, work) = integrate(rhs, [0.02, 0.0, 0.0], T=1.0, n=20001)
    W_D = energy.damping_work(t, thd[:, None], [D])
    E_act = energy.actuator_energy(th[:, None], thd[:, None], [J], [K], W_D)
    np.testing.assert_allclose(E_act - E_act[0], work, atol=1e-5 * max(1.0, np.abs(work).max()))


def test_eq5_position_and_velocity_are_implicit_in_one_another():
    # Eq. (5): 1^T E = 0.5 J theta_dot^2 + 0.5 K theta^2 + C. Given the energy and theta, the root-finder
    # of the CasADi twin recovers theta_dot.
    rel = symbolic.actuator_energy_relation()
    J, K, C = 0.05, 150.0, 3.0
    for th, thd in [(0.1, 2.0), (-0.3, 0.5), (0.0, 5.0)]:
        E = float(rel["energy"](th, thd, J, K, C))
        assert abs(E - (0.5 * J * thd**2 + 0.5 * K * th**2 + C)) < 1e-12
        assert abs(float(rel["velocity_from_energy"](E, th, J, K, C, 1.0)) - thd) < 1e-9


def test_target_energy_parts_eq8_to_10():
    assert abs(energy.target_gravitational_energy() - m * g * 0.5 * np.cos(np.radians(14))) < 1e-12
    assert abs(energy.target_kinetic_energy() - 0.5 * m * 0.4**2) < 1e-12
    assert abs(energy.target_energy() - 54.4421) < 1e-3
    assert abs(energy.lifted_length() - 0.5 * np.cos(np.radians(37))) < 1e-12


def test_elastic_energy_matrix_and_diagonal_agree():
    th = np.array([0.1, -0.2, 0.05, 0.3])
    Kd = np.array(R.spring_constants)
    assert abs(energy.elastic_energy(th, Kd) - energy.elastic_energy(th, np.diag(Kd))) < 1e-14
    assert abs(energy.elastic_energy(th, Kd) - 0.5 * 150 * np.sum(th**2)) < 1e-12


@given(S.rate)
def test_signed_tangential_energy(P_T_dot):
    E_R, E_T = energy.radial_tangential_energies(0.0, P_T_dot)
    s = energy.signed_tangential_energy(E_T, P_T_dot)
    assert abs(abs(s) - 0.5 * m * P_T_dot**2) < 1e-12
    assert s * P_T_dot >= 0  # same sign as the tangential rate (positive walking forward)


@given(S.theta1, S.theta2, S.theta_T, S.rate, S.rate, S.rate, st.lists(S.spring, min_size=4, max_size=4))
def test_energy_vector_equals_symbolic_first_principles(t1, t2, tT, t1d, t2d, tTd, spr):
    # Numeric path (states.measure) vs the CasADi twin (Jacobian of the hip position, projections).
    from eed.observation import SensorFrame
    from eed.states import measure
    theta = np.array([t1, t2, 1.0, 0.1])
    frame = SensorFrame(t=0.0, theta_act=theta - np.array(spr), theta_spr=np.array(spr),
                        theta_act_dot=np.array([t1d, t2d, 0.0, 0.0]), theta_spr_dot=np.zeros(4),
                        theta_T=tT, theta_T_dot=tTd, F_foot=np.zeros(2))
    E_num = measure(frame, support=0).E
    E_sym = np.array(symbolic.support_leg_energy()([t1, t2, tT], [t1d, t2d, tTd], spr)).ravel()
    # sign() of a near-zero tangential rate may differ; compare magnitudes there.
    if abs(E_num[2]) < 1e-9:
        E_sym[2] = abs(E_sym[2])
        E_num[2] = abs(E_num[2])
    np.testing.assert_allclose(E_num, E_sym, rtol=1e-9, atol=1e-9)
