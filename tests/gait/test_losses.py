"""Immediate losses Eq. (21), (23) as planner specs (eed.gait.losses)."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from eed.gait import losses as L
from eed.gait.reference import swing_reference
from eed.params import DEG, RobotParams
from eed.states import EnergyState, StandardState, TDE2State

R = RobotParams()
E_STAR = 54.442
finite = st.floats(-5, 5, allow_nan=False)


def vec(cls, **entries):
    x = np.zeros(cls.dim())
    for k, v in entries.items():
        x[cls.index(k)] = v
    return x


@pytest.mark.parametrize("cls", [EnergyState, TDE2State])
def test_ds_row_picks_the_four_energy_entries(cls):
    spec = L.ds_loss_spec(cls, 3, E_STAR)
    want = np.zeros(cls.dim())
    want[[cls.index(n) for n in ("E_g", "E_R", "E_T", "E_S")]] = 1.0
    np.testing.assert_array_equal(spec.C, want[None, :])
    np.testing.assert_array_equal(spec.a, np.full((3, 1), E_STAR))
    np.testing.assert_array_equal(spec.weights, [1.0])
    if cls is EnergyState:
        np.testing.assert_array_equal(np.flatnonzero(spec.C[0]), [5, 6, 7, 8])


@pytest.mark.parametrize("cls", [EnergyState, TDE2State, StandardState])
def test_ss_rows_pick_phi_swg_and_world_psi_swg(cls):
    spec = L.ss_loss_spec(cls, [-14 * DEG, 0.0])
    assert spec.C.shape == (2, cls.dim()) and spec.a.shape == (2, 2)
    assert np.flatnonzero(spec.C[0]).tolist() == [cls.index("phi_swg")]
    assert sorted(np.flatnonzero(spec.C[1]).tolist()) == sorted([cls.index("psi_swg"), cls.index("theta_T")])
    np.testing.assert_array_equal(spec.weights, [0.5, 0.5])
    # first target: support at lift-off -> stance configuration of the swing leg (phi_min, +14 deg)
    np.testing.assert_allclose(spec.a[0], [14 * DEG, 14 * DEG], atol=1e-6)


@given(st.lists(finite, min_size=4, max_size=4))
def test_ds_spec_equals_the_plain_eq21(E):
    E = np.array(E) + np.array([50.0, 0.0, 0.0, 0.0])
    x = vec(EnergyState, phi_swg=0.3, theta_T=-0.1, E_g=E[0], E_R=E[1], E_T=E[2], E_S=E[3])
    spec = L.ds_loss_spec(EnergyState, 2, E_STAR)
    np.testing.assert_allclose(L.evaluate(spec, x), L.ds_loss(E, E_STAR), rtol=1e-12)
    assert L.ds_loss(E, E_STAR) == pytest.approx(-math.exp(-abs(E_STAR - E.sum())))


def test_ds_loss_anchor_values():
    assert L.ds_loss([E_STAR - 3.0, 1.0, 2.0, 0.0], E_STAR) == pytest.approx(-1.0)
    # signed tangential energy: walking backward (E_T < 0) is further from E* than forward
    fwd = L.ds_loss([53.0, 0.2, 0.9, 0.3], E_STAR)
    back = L.ds_loss([53.0, 0.2, -0.9, 0.3], E_STAR)
    assert fwd < back < 0


@given(st.floats(10 * DEG, 40 * DEG), st.floats(-0.4, 0.4), st.floats(-0.2, 0.2),
       st.lists(st.floats(-0.3, 0.3), min_size=3, max_size=3))
def test_ss_spec_equals_the_plain_eq23(phi, psi, theta_T, psi_sup_w):
    spec = L.ss_loss_spec(EnergyState, psi_sup_w)
    x = vec(EnergyState, phi_swg=phi, psi_swg=psi, theta_T=theta_T, E_g=50.0)
    ref = swing_reference(np.array(psi_sup_w))
    np.testing.assert_allclose(L.evaluate(spec, x), L.ss_loss(ref.phi, ref.psi_w, phi, psi, theta_T),
                               rtol=1e-12)


def test_ss_loss_by_hand():
    # phi error 0.1, world psi error 0.2 - 0.05 - 0.1 = 0.05
    got = L.ss_loss(0.5, 0.2, 0.4, 0.05, 0.1)
    assert got == pytest.approx(-0.5 * math.exp(-0.1) - 0.5 * math.exp(-0.05))
    assert L.ss_loss(0.5, 0.2, 0.5, 0.1, 0.1) == pytest.approx(-1.0)


def test_standard_state_energy_and_gradient():
    x = vec(StandardState, P_z=0.47, P_R_dot=0.3, P_T_dot=-0.4, theta_spr_1L=0.05, theta_spr_2R=-0.02)
    E, g = L.standard_state_energy(x)
    hand = (11.25 * 9.81 * 0.47 + 0.5 * 11.25 * 0.09 - 0.5 * 11.25 * 0.16
            + 0.5 * 150 * (0.05**2 + 0.02**2))
    assert E == pytest.approx(hand, rel=1e-12)
    h = 1e-6
    fd = np.array([(L.standard_state_energy(x + h * e)[0] - L.standard_state_energy(x - h * e)[0]) / (2 * h)
                   for e in np.eye(x.size)])
    np.testing.assert_allclose(g, fd, atol=1e-5)


def test_standard_state_ds_loss_is_exact_at_the_linearisation_point():
    x0 = vec(StandardState, P_z=0.46, P_R_dot=0.1, P_T_dot=0.5, theta_spr_1R=0.04)
    spec = L.ds_loss_spec(StandardState, 3, E_STAR, x_lin=x0)
    E0, _ = L.standard_state_energy(x0)
    np.testing.assert_allclose(L.evaluate(spec, x0), -math.exp(-abs(E_STAR - E0)), rtol=1e-12)
    # first order: a small step is close to the exact loss
    x1 = x0 + vec(StandardState, P_z=1e-3, P_R_dot=0.01)
    E1, _ = L.standard_state_energy(x1)
    assert L.evaluate(spec, x1)[0] == pytest.approx(-math.exp(-abs(E_STAR - E1)), rel=1e-3)
    with pytest.raises(ValueError, match="x_lin"):
        L.ds_loss_spec(StandardState, 3, E_STAR)


def test_extrapolated_support_orientation_by_hand():
    got = L.extrapolate_support_orientation(-0.2, 1.2, 3)
    np.testing.assert_allclose(got, [-0.2 + 2 * 0.025 * 1.2, -0.2 + 3 * 0.03, -0.2 + 4 * 0.03])
    np.testing.assert_allclose(L.extrapolate_support_orientation(0.1, -1.0, 2, first_step=1),
                               [0.075, 0.05])


def test_bad_layouts_and_inputs_raise():
    with pytest.raises(KeyError, match="E_g"):
        L.ds_loss_spec(("phi_swg", "psi_swg", "theta_T"), 3, E_STAR)
    with pytest.raises(KeyError, match="theta_T"):
        L.ss_loss_spec(("phi_swg", "psi_swg"), [0.0])
    with pytest.raises(ValueError):
        L.ds_loss_spec(EnergyState, 0, E_STAR)
    with pytest.raises(ValueError):
        L.LossSpec(weights=np.ones(2), C=np.ones((1, 9)), a=np.ones((3, 1)))
    with pytest.raises(ValueError):
        L.ds_loss([1.0, 2.0], E_STAR)


@given(st.floats(10 * DEG, 40 * DEG), st.floats(-0.4, 0.4), st.floats(-0.2, 0.2), st.floats(1e-4, 0.05))
def test_planner_expectation_matches_monte_carlo_and_the_point_value(phi, psi, theta_T, sd):
    """The planner's closed form E[l_k] (eed.planner.losses) on our Eq. (23) spec: equals the point
    value as the spread vanishes and a Monte Carlo average for a finite spread."""
    spec = L.ss_loss_spec(EnergyState, [-0.1, 0.0, 0.1])
    mu = vec(EnergyState, phi_swg=phi, psi_swg=psi, theta_T=theta_T, E_g=50.0)
    tiny, _, _ = spec.expected(1, mu, 1e-14 * np.eye(9))
    assert tiny == pytest.approx(L.evaluate(spec, mu)[1], abs=1e-6)
    S = sd**2 * np.eye(9)
    value, _, _ = spec.expected(2, mu, S)
    rng = np.random.default_rng(0)
    xs = mu + sd * rng.standard_normal((4000, 9))
    mc = np.mean(-np.sum(spec.weights * np.exp(-np.abs(spec.a[2] - xs @ spec.C.T)), axis=-1))
    assert value == pytest.approx(mc, abs=4 * 0.5 * sd / np.sqrt(4000) + 1e-3)
