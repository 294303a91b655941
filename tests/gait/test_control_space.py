"""State-aware control space Eq. (24)-(30) (eed.gait.control_space)."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from eed import kinematics
from eed.gait import control_space as cs
from eed.params import DEG, RobotParams

R = RobotParams()
E_STAR = 54.442
FLOOR = R.phi_stop + cs.ControlSpaceParams().phi_margin


def test_kick_by_hand():
    # E_R* = 54.442 - 52.0 - 0.5 = 1.942 J; L_dot* = sqrt(2 * 1.942 / 11.25); phi_dot = -L_dot / (0.5 sin 16 deg)
    E_R = cs.required_radial_energy(52.0, 0.5, E_STAR)
    assert E_R == pytest.approx(1.942)
    L_dot = math.sqrt(2 * 1.942 / 11.25)
    assert cs.kick_extension_rate(E_R) == pytest.approx(L_dot)
    want = -L_dot / (0.5 * math.sin(16 * DEG))
    assert cs.theoretical_kick(52.0, 0.5, 16 * DEG, E_STAR) == pytest.approx(want)
    assert want == pytest.approx(-0.587575 / 0.137819, abs=1e-4)  # = -4.2634
    # the kick extends the leg: dL/dt > 0 by the true derivative of Eq. (36)
    assert kinematics.leg_extension_rate(16 * DEG, want) == pytest.approx(L_dot)


@given(st.floats(40, 70), st.floats(-3, 3))
def test_no_kick_when_the_energy_is_already_there(E_g, E_T):
    E_R = cs.required_radial_energy(E_g, E_T, E_STAR)
    if E_g + E_T >= E_STAR:
        assert E_R == 0.0 and cs.theoretical_kick(E_g, E_T, 15 * DEG, E_STAR) == 0.0
    else:
        assert E_R == pytest.approx(E_STAR - E_g - E_T)


def test_signed_tangential_energy_asks_for_a_harder_kick_when_moving_back():
    assert cs.required_radial_energy(53.0, -0.5, E_STAR) > cs.required_radial_energy(53.0, 0.5, E_STAR)


def test_swing_u_star_by_hand():
    phi_dot, psi_dot = cs.theoretical_swing(20 * DEG, -5 * DEG, 18 * DEG, -2 * DEG)
    assert phi_dot == pytest.approx(40 * 2 * DEG) and psi_dot == pytest.approx(-40 * 3 * DEG)


def test_ds_box_by_hand():
    box = cs.ds_control_space(52.0, 0.5, 16 * DEG, 0.3, E_STAR, H=3)
    u = -4.26339
    np.testing.assert_allclose(box.u_star, np.full((3, 1), u), atol=1e-4)
    # step 1: [u - 1.2, u + 1.2] (inside |.| <= 6 - 0.3); guard inactive at 16 deg
    assert box.lo[0, 0] == pytest.approx(u - 1.2, abs=1e-4)
    assert box.hi[0, 0] == pytest.approx(u + 1.2, abs=1e-4)
    # step 2: after a step at lo_1 the guard angle is 16 deg + dt lo_1 = 8.2 deg; reaching 5 deg
    # allows -2.2 rad/s, above the whole box [u - 1.2, u + 1.2]: the box collapses onto the guard
    phi2 = 16 * DEG + R.dt * box.lo[0, 0]
    assert (FLOOR - phi2) / R.dt > u + 1.2
    assert box.lo[1, 0] == box.hi[1, 0] == pytest.approx((FLOOR - phi2) / R.dt, abs=1e-9)
    # step 3: the guard angle is at the floor, no further extension
    assert box.lo[2, 0] == box.hi[2, 0] == pytest.approx(0.0, abs=1e-9)
    tight = cs.ds_control_space(52.0, 0.5, 16 * DEG, 1.0, E_STAR, H=1)      # bound 6 - 1 = 5
    assert tight.lo[0, 0] == pytest.approx(-5.0) and tight.hi[0, 0] == pytest.approx(u + 1.2, abs=1e-4)


def test_guard_uses_the_actuator_side_angle_when_given():
    # loaded springs: measured phi 18 deg, actuators already at 8 deg -> only 3 deg of travel left
    box = cs.ds_control_space(50.0, 0.0, 18 * DEG, 0.0, E_STAR, H=2, phi_guard=8 * DEG)
    assert box.lo[0, 0] == pytest.approx((FLOOR - 8 * DEG) / R.dt)
    assert box.lo[1, 0] == pytest.approx(0.0, abs=1e-12) and box.hi[1, 0] >= 0.0
    free = cs.ds_control_space(50.0, 0.0, 18 * DEG, 0.0, E_STAR, H=1)
    assert free.lo[0, 0] < box.lo[0, 0]


def test_first_kick_guard_keeps_phi_above_the_knee_stop():
    # from rest with a large deficit at a nearly straight leg: u* would hyperextend within one step
    box = cs.ds_control_space(45.0, 0.0, 7 * DEG, 0.0, E_STAR, H=1)
    assert box.u_star[0, 0] < -20
    assert 7 * DEG + R.dt * box.lo[0, 0] == pytest.approx(FLOOR)
    for mode in cs.MODES:
        b = cs.ds_control_space(45.0, 0.0, 7 * DEG, 0.0, E_STAR, H=1, mode=mode)
        assert 7 * DEG + R.dt * b.lo[0, 0] >= FLOOR - 1e-12


@given(st.floats(40, 60), st.floats(-2, 2), st.floats(4 * DEG, 40 * DEG), st.floats(-8, 8),
       st.sampled_from(cs.MODES), st.sampled_from([1.2, 0.6]))
def test_ds_boxes_are_never_empty_and_actuator_feasible(E_g, E_T, phi, hold, mode, delta):
    box = cs.ds_control_space(E_g, E_T, phi, hold, E_STAR, H=3, mode=mode, delta=delta)
    A = max(R.u_max - abs(hold), 0.0)
    assert box.lo.shape == box.hi.shape == box.u_star.shape == (3, 1)
    assert np.all(box.lo <= box.hi)
    # both support actuators stay within +-u_max with the psi_sup hold: |phi_dot| + |hold| <= u_max
    assert np.all(np.abs(box.lo) <= A + 1e-12) and np.all(np.abs(box.hi) <= A + 1e-12)
    # step 1: u* made feasible (actuator bound, knee guard) lies in the box
    floor = np.clip((FLOOR - phi) / R.dt, -A, A)
    feasible = np.clip(box.u_star[0, 0], floor, A)
    assert box.lo[0, 0] - 1e-12 <= feasible <= box.hi[0, 0] + 1e-12
    if phi >= FLOOR:  # any control sequence inside the boxes keeps phi above the floor
        assert np.all(phi + R.dt * np.cumsum(box.lo[:, 0]) >= FLOOR - 1e-12)
    if mode == "state-aware":
        assert np.all(box.hi - box.lo <= 2 * delta + 1e-12)
    if mode == "none":
        np.testing.assert_array_equal(box.lo, box.hi)


@given(st.floats(5 * DEG, 40 * DEG), st.floats(-20 * DEG, 20 * DEG),
       st.lists(st.floats(10 * DEG, 40 * DEG), min_size=3, max_size=3),
       st.lists(st.floats(-16 * DEG, 16 * DEG), min_size=3, max_size=3),
       st.sampled_from(cs.MODES), st.sampled_from([1.2, 0.6]))
def test_ss_boxes_are_never_empty_and_within_the_actuator_diamond(phi, psi_w, phi_ref, psi_ref, mode, delta):
    box = cs.ss_control_space(phi, psi_w, phi_ref, psi_ref, mode=mode, delta=delta)
    assert box.lo.shape == box.hi.shape == box.u_star.shape == (3, 2)
    assert np.all(box.lo <= box.hi)
    if mode == "full":
        assert np.all(box.hi == R.u_max) and np.all(box.lo[:, 1] == -R.u_max)
        return
    # step 1: u* made feasible (split bounds, knee guard on phi) lies in the box
    A = cs.ss_swing_bounds(box.u_star[0], delta)
    lower = np.array([np.clip((FLOOR - phi) / R.dt, -A[0], A[0]), -A[1]])
    feasible = np.clip(box.u_star[0], lower, A)
    assert np.all((box.lo[0] - 1e-12 <= feasible) & (feasible <= box.hi[0] + 1e-12))
    # every corner maps to swing actuator rates within +-u_max
    for k in range(3):
        for a in (box.lo[k, 0], box.hi[k, 0]):
            for b in (box.lo[k, 1], box.hi[k, 1]):
                t1, t2 = kinematics.local_rates_from_task(a, b)
                assert abs(t1) <= R.u_max + 1e-9 and abs(t2) <= R.u_max + 1e-9
    if mode == "state-aware":
        assert np.all(box.hi - box.lo <= 2 * delta + 1e-12)


def test_ss_box_by_hand_and_nominal_propagation():
    # u*_1 = 40 (16 - 14) deg = 1.396 rad/s, 40 (10 - 14) deg = -2.793; needs 2.596 + 3.993 > 6: split
    box = cs.ss_control_space(14 * DEG, 14 * DEG, [16 * DEG, 18 * DEG], [10 * DEG, 6 * DEG])
    u1 = np.array([40 * 2 * DEG, -40 * 4 * DEG])
    np.testing.assert_allclose(box.u_star[0], u1)
    need = np.abs(u1) + 1.2
    A = 6.0 * need / need.sum()
    np.testing.assert_allclose(box.lo[0], np.maximum(u1 - 1.2, -A))
    np.testing.assert_allclose(box.hi[0], np.minimum(u1 + 1.2, A))
    # alpha = 1/dt: the nominal reaches the first reference exactly, so u*_2 is the reference step
    np.testing.assert_allclose(box.u_star[1], [40 * 2 * DEG, -40 * 4 * DEG])
    small = cs.ss_control_space(14 * DEG, 14 * DEG, [14.5 * DEG], [13 * DEG])
    np.testing.assert_allclose(small.lo[0], small.u_star[0] - 1.2)   # no split needed
    np.testing.assert_allclose(small.hi[0], small.u_star[0] + 1.2)


def test_none_mode_is_u_star_made_feasible():
    box = cs.ss_control_space(20 * DEG, 0.0, [21 * DEG], [-1 * DEG], mode="none")
    np.testing.assert_allclose(box.lo, box.u_star)
    np.testing.assert_allclose(box.hi, box.u_star)


def test_bad_inputs_raise():
    with pytest.raises(ValueError):
        cs.ds_control_space(50.0, 0.0, 15 * DEG, 0.0, E_STAR, H=3, mode="wide")
    with pytest.raises(ValueError):
        cs.ss_control_space(15 * DEG, 0.0, [0.3, 0.3], [0.1])
    with pytest.raises(ValueError):
        cs.kick_extension_rate(-1.0)
    with pytest.raises(ValueError):
        cs.ds_control_space(50.0, 0.0, 15 * DEG, 0.0, E_STAR, H=3, delta=-1.0)
