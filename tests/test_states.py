"""State formulations: dimensions 9 / 13 / 16 (Eq. 16, 32, 31), the 2k - 1 reduction of Eq. (6)
over Eq. (7), named entries built from one sensor frame, and consistency between formulations."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from eed import energy, kinematics
from eed.observation import LEFT, RIGHT, SensorFrame
from eed.params import DEG, RobotParams
from eed.states import (STATE_FORMULATIONS, EnergyState, StandardState, TDE2State, build_state,
                        dimension_reduction, measure, point_mass_energy_state,
                        point_mass_standard_state)
from tests import strategies as S

R = RobotParams()


def make_frame(theta_act, theta_spr, rates=np.zeros(4), theta_T=0.0, theta_T_dot=0.0):
    return SensorFrame(t=0.0, theta_act=theta_act, theta_spr=theta_spr, theta_act_dot=rates,
                       theta_spr_dot=np.zeros(4), theta_T=theta_T, theta_T_dot=theta_T_dot,
                       F_foot=np.array([50.0, 60.0]))


def test_dimensions():
    assert (EnergyState.dim(), TDE2State.dim(), StandardState.dim()) == (9, 13, 16)
    assert EnergyState.names()[:5] == ("phi_swg", "psi_swg", "phi_sup", "psi_sup", "theta_T")
    assert EnergyState.names()[5:] == ("E_g", "E_R", "E_T", "E_S")
    assert set(STATE_FORMULATIONS) == {"eed", "tde2", "standard"}


@given(st.integers(1, 8), st.integers(1, 3), st.data())
def test_point_mass_reduction_is_2k_minus_1(k, V, data):
    fl = st.floats(-1, 1)
    Theta = np.array(data.draw(st.lists(fl, min_size=k, max_size=k)))
    Theta_dot = np.array(data.draw(st.lists(fl, min_size=k, max_size=k)))
    Theta_S = np.array(data.draw(st.lists(fl, min_size=k, max_size=k)))
    v = np.array(data.draw(st.lists(fl, min_size=V, max_size=V)))
    x6 = point_mass_energy_state(Theta, 0.5, v, Theta_S, np.full(k, 100.0))
    x7 = point_mass_standard_state(Theta, Theta_dot, 0.5, v, Theta_S)
    assert x6.shape == (k + V + 2,) and x7.shape == (3 * k + V + 1,)
    assert x7.size - x6.size == 2 * k - 1 == dimension_reduction(k, V)
    # the energy entries of Eq. (6) are Eq. (3)'s
    assert abs(x6[k] - R.m * R.g * 0.5) < 1e-12
    np.testing.assert_allclose(x6[k + 1:k + 1 + V], 0.5 * R.m * v**2)


@given(S.joint_vectors(), S.theta_T, st.sampled_from([LEFT, RIGHT]))
def test_states_share_entries_and_round_trip(vectors, theta_T, support):
    act, spr = vectors
    rates = np.array([0.3, -0.2, 0.5, 0.1])
    frame = make_frame(act, spr, rates, theta_T, 0.2)
    e, t, s = (build_state(n, frame, support) for n in ("eed", "tde2", "standard"))
    for name in EnergyState.names():
        assert getattr(e, name) == getattr(t, name)
    for name in ("phi_swg", "psi_swg", "phi_sup", "psi_sup", "theta_T"):
        assert getattr(s, name) == getattr(e, name)
    for cls, st_ in ((EnergyState, e), (TDE2State, t), (StandardState, s)):
        v = st_.to_vector()
        assert v.shape == (cls.dim(),) and np.all(np.isfinite(v))
        assert cls.from_vector(v) == st_
    # E_S of Eq. (18) is the springs' energy, independent of the support leg
    assert abs(e.E_S - 0.5 * 150.0 * np.sum(spr**2)) < 1e-12


def test_support_leg_roles_and_stance_energy():
    # DS stance: rear (support) leg psi^w = +14 deg, front leg -14 deg, phi = 14 deg, at rest.
    t1r, t2r = kinematics.local_from_task(14 * DEG, 14 * DEG)
    t1f, t2f = kinematics.local_from_task(14 * DEG, -14 * DEG)
    frame = make_frame(np.array([t1r, t2r, t1f, t2f]), np.zeros(4))
    e = build_state("eed", frame, support=LEFT)
    assert abs(e.psi_sup - 14 * DEG) < 1e-12 and abs(e.psi_swg + 14 * DEG) < 1e-12
    L = energy.stance_length()
    assert abs(e.E_g - R.m * R.g * L * np.cos(14 * DEG)) < 1e-9
    assert e.E_R == 0 and e.E_T == 0 and e.E_S == 0
    swapped = build_state("eed", frame, support=RIGHT)
    assert swapped.psi_sup == e.psi_swg and swapped.phi_sup == e.phi_swg


def test_measure_velocity_split():
    # A pure swing of the support leg about its foot: only tangential energy, positive forward.
    t1, t2 = kinematics.local_from_task(14 * DEG, 0.0)
    rates = np.zeros(4)
    rates[0:2] = kinematics.local_rates_from_task(0.0, 1.0)  # psi_sup_dot = 1 rad/s
    m_ = measure(make_frame(np.array([t1, t2, t1, t2]), np.zeros(4), rates), support=LEFT)
    L = energy.stance_length()
    assert abs(m_.P_T_dot - L) < 1e-12 and abs(m_.P_R_dot) < 1e-12
    assert abs(m_.E[2] - 0.5 * R.m * L**2) < 1e-9 and abs(m_.P_x_dot - L) < 1e-12


def test_bad_inputs_raise():
    with pytest.raises(ValueError):
        EnergyState.from_vector(np.zeros(8))
    with pytest.raises(KeyError):
        build_state("nine", make_frame(np.zeros(4), np.zeros(4)), LEFT)
    with pytest.raises(KeyError):
        EnergyState.index("P_z")
    with pytest.raises(ValueError):
        make_frame(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError):
        make_frame(np.array([np.nan, 0, 0, 0]), np.zeros(4))
    with pytest.raises(ValueError):
        measure(make_frame(np.zeros(4), np.zeros(4)), support=2)
