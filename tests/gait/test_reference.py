"""Walking trajectory: Eq. (8)-(14) (eed.gait.reference)."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from eed import energy, kinematics
from eed.actuation import within_joint_limits
from eed.gait import reference as ref
from eed.params import DEG, GaitParams, RobotParams

R, G = RobotParams(), GaitParams()
HALF = 0.5 * G.theta_stride
L_STAN = 0.5 * math.cos(14 * DEG)
L_LIFT = 0.5 * math.cos(37 * DEG)
inside = st.floats(min_value=-HALF + 1e-4, max_value=HALF - 1e-4, allow_nan=False)


def test_target_energy_eq19_by_hand():
    # m g L_stan + 0.5 m v_p^2 = 11.25 * 9.81 * 0.5 cos(14 deg) + 0.5 * 11.25 * 0.4^2
    hand = 11.25 * 9.81 * L_STAN + 0.5 * 11.25 * 0.16
    ds = ref.ds_reference()
    assert ds.E_g == pytest.approx(11.25 * 9.81 * L_STAN, abs=1e-9)
    assert ds.E_k == pytest.approx(0.9, abs=1e-12)
    assert ds.E_star == pytest.approx(hand, abs=1e-9)
    assert ds.E_star == pytest.approx(54.442, abs=1e-3)
    assert ds.E_star == pytest.approx(energy.target_energy(), abs=1e-12)


def test_starts_and_ends_exactly_at_the_stance_configuration():
    r = ref.swing_reference(np.array([-HALF, HALF]))
    np.testing.assert_allclose(r.L, [L_STAN, L_STAN], atol=1e-12)
    np.testing.assert_allclose(r.phi, [G.phi_min, G.phi_min], atol=1e-6)
    # lift-off: swing leg behind at +14 deg; touchdown: in front at -14 deg (R^DS)
    np.testing.assert_allclose(r.psi_w, [HALF, -HALF], atol=1e-12)


def test_references_hold_outside_the_stride_with_zero_slope():
    r = ref.swing_reference(np.array([-30 * DEG, -HALF - 1e-3, HALF + 1e-3, 30 * DEG]))
    np.testing.assert_allclose(r.L, L_STAN, atol=1e-12)
    np.testing.assert_allclose(r.psi_w, [HALF, HALF, -HALF, -HALF], atol=1e-12)
    np.testing.assert_array_equal(r.dL, 0.0)
    np.testing.assert_array_equal(r.dpsi_w, 0.0)


def test_lift_reaches_L_lift_and_phi_max():
    r = ref.swing_reference(np.linspace(-HALF, HALF, 20001))
    assert r.L.min() == pytest.approx(L_LIFT, abs=1e-7)
    assert r.phi.max() == pytest.approx(G.phi_max, abs=1e-4)
    assert np.all(r.L <= L_STAN + 1e-12) and np.all(r.L >= L_LIFT - 1e-12)


def test_length_is_unimodal_and_orientation_monotone():
    psi = np.linspace(-HALF, HALF, 4001)
    r = ref.swing_reference(psi)
    k = int(np.argmin(r.L))
    assert 0 < k < psi.size - 1
    assert np.all(np.diff(r.L[: k + 1]) <= 1e-15)   # shortens to the minimum ...
    assert np.all(np.diff(r.L[k:]) >= -1e-15)       # ... then re-extends
    assert np.all(np.diff(r.psi_w) < 0)             # swings forward all the way
    # human-like timing: deepest lift within the first half of swing, back at L_stan before touchdown
    p = (psi + HALF) / G.theta_stride
    assert 0.3 < p[k] < 0.5
    assert r.phi[p >= 0.9].max() < G.phi_min + 1.0 * DEG  # within 1 deg of stance for the last 10%


@given(inside)
def test_derivatives_match_finite_differences(psi):
    h = 1e-6
    r, rp, rm = (ref.swing_reference(np.array([psi + d])) for d in (0.0, h, -h))
    for name in ("L", "phi", "psi_w"):
        fd = (getattr(rp, name) - getattr(rm, name)) / (2 * h)
        an = getattr(r, {"L": "dL", "phi": "dphi", "psi_w": "dpsi_w"}[name])
        np.testing.assert_allclose(an, fd, rtol=1e-5, atol=1e-6)


@given(inside)
def test_phi_reference_is_the_inverse_of_eq36(psi):
    r = ref.swing_reference(psi)
    assert kinematics.leg_length(r.phi) == pytest.approx(float(r.L), abs=1e-12)


@given(st.floats(min_value=-8 * DEG, max_value=5 * DEG))
def test_reference_pose_stays_inside_the_hardware_joint_limits(theta_T):
    # the torso is held near -5 deg in SS; the lifted rear leg is closest to theta1_min = 36.5 deg
    # (at theta_T = -5 deg the minimum is 40.7 deg), so the margin covers theta_T down to about -9 deg
    r = ref.swing_reference(np.linspace(-HALF, HALF, 401))
    psi = kinematics.torso_relative_orientation(r.psi_w, theta_T)
    t1, t2 = kinematics.local_from_task(r.phi, psi)
    for a, b in zip(t1, t2):
        assert within_joint_limits([a, b, a, b])


def test_normalised_sigmoid_end_values_and_slope():
    s, ds = ref.normalised_sigmoid(np.array([0.0, 0.3, 1.0]), 0.3, 0.1)
    np.testing.assert_allclose(s[[0, 2]], [0.0, 1.0], atol=1e-15)
    assert 0.45 < s[1] < 0.55 and np.all(ds > 0)
    with pytest.raises(ValueError):
        ref.normalised_sigmoid(0.5, 0.3, 0.0)


def test_perfect_tracker_stays_within_actuator_limits_at_walking_speeds():
    rep = ref.saturation_report()
    # 0.5 m/s constant: designed to need ~4 rad/s at most (the notes' steep lift saturated 38% of steps)
    assert rep["constant_speed"]["0.5"]["peak_rad_s"] == pytest.approx(4.02, abs=0.05)
    assert rep["constant_speed"]["0.5"]["fraction_above"] == 0.0
    assert rep["pendulum_peak_speed"]["0.4"]["fraction_above"] == 0.0
    # rates scale with the speed: 0.8 m/s exceeds the limit somewhere
    assert rep["constant_speed"]["0.8"]["fraction_above"] > 0.0


def test_implied_rates_by_hand_at_one_point():
    psi, rate = -5 * DEG, 1.2
    r = ref.swing_reference(psi)
    t = ref.implied_actuator_rates(psi, rate, theta_T_dot=0.3)
    phi_dot, psi_dot = float(r.dphi) * rate, float(r.dpsi_w) * rate - 0.3
    np.testing.assert_allclose(t, [-phi_dot - psi_dot, phi_dot - psi_dot], atol=1e-12)


def test_pendulum_trajectory_conserves_energy():
    psi, w = ref.pendulum_support_trajectory(0.4)
    L = L_STAN
    assert psi[0] == pytest.approx(-HALF) and psi[-1] <= HALF
    np.testing.assert_allclose((L * w) ** 2 - 2 * R.g * L * (1 - np.cos(psi)), 0.16, atol=1e-9)
    assert (L * w).min() == pytest.approx(0.4, abs=2e-3)
    # duration = integral dpsi / omega, checked by quadrature
    grid = np.linspace(-HALF, HALF, 200001)
    omega = np.sqrt(0.16 + 2 * R.g * L * (1 - np.cos(grid))) / L
    T = np.trapezoid(1 / omega, grid)
    assert psi.size * 1e-3 == pytest.approx(T, abs=2e-3)


def test_plot_writes_a_png(tmp_path):
    pytest.importorskip("matplotlib")
    out = tmp_path / "swing.png"
    ref.plot_swing_reference(str(out))
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_inputs_raise():
    with pytest.raises(ValueError):
        ref.swing_reference(np.nan)
    with pytest.raises(ValueError):
        ref.pendulum_support_trajectory(0.0)
    with pytest.raises(ValueError):
        ref.swing_reference(0.0, shape=ref.SwingReferenceParams(c_lift=0.9, c_extend=0.1))
