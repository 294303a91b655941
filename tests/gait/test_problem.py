"""The per-step planning problem (eed.gait.problem) and the scripted No-pMPC diagnostic."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from eed.gait import control_space as cs
from eed.gait import losses as gl
from eed.gait import problem as pb
from eed.gait.controller import ds_holds
from eed.gait.reference import ds_reference
from eed.params import DEG, RobotParams
from eed.states import EnergyState, StandardState, TDE2State

R = RobotParams()
E_STAR = ds_reference().E_star
COMMON = dict(phi_swg=16 * DEG, psi_swg=10 * DEG, phi_sup=15 * DEG, psi_sup=-8 * DEG, theta_T=-4 * DEG)


def vec(cls, **entries):
    x = np.zeros(cls.dim())
    for k, v in entries.items():
        x[cls.index(k)] = v
    return x


def test_quantities_from_the_three_layouts():
    xe = vec(EnergyState, **COMMON, E_g=52.0, E_R=0.3, E_T=-0.7, E_S=0.4)
    xt = vec(TDE2State, **COMMON, E_g=52.0, E_R=0.3, E_T=-0.7, E_S=0.4)
    P_T_dot = -math.sqrt(2 * 0.7 / R.m)
    xs = vec(StandardState, **COMMON, P_z=52.0 / (R.m * R.g), P_T_dot=P_T_dot)
    for x, cls in ((xe, EnergyState), (xt, TDE2State), (xs, StandardState)):
        q = pb.planning_quantities(x, cls)
        assert (q.phi_swg, q.psi_swg, q.phi_sup, q.psi_sup, q.theta_T) == pytest.approx(
            tuple(COMMON.values()))
        assert q.E_g == pytest.approx(52.0) and q.E_T == pytest.approx(-0.7)
        assert q.psi_swg_w == pytest.approx(6 * DEG) and q.psi_sup_w == pytest.approx(-12 * DEG)
    with pytest.raises(KeyError):
        pb.planning_quantities(np.zeros(3), ("phi_swg", "psi_swg", "theta_T"))
    with pytest.raises(ValueError):
        pb.planning_quantities(np.zeros(4), EnergyState)


def test_ds_problem_matches_its_parts():
    x = vec(EnergyState, **COMMON, E_g=52.0, E_R=0.3, E_T=0.6, E_S=0.4)
    prob = pb.step_problem("DS", x, EnergyState, psi_sup_w_dot=0.0, H=3)
    hold = ds_holds(COMMON["phi_swg"], COMMON["psi_swg"], COMMON["psi_sup"], COMMON["theta_T"])[2]
    box = cs.ds_control_space(52.0, 0.6, 15 * DEG, hold, E_STAR, 3)
    np.testing.assert_allclose(prob.box.lo, box.lo)
    np.testing.assert_allclose(prob.box.hi, box.hi)
    np.testing.assert_allclose(gl.evaluate(prob.loss, x), [-math.exp(-abs(E_STAR - 53.3))] * 3)
    # this pose is far from R^DS (psi_sup = -8 deg): the psi_sup hold takes 4.5 rad/s of the budget
    assert hold == pytest.approx(10.0 * 26 * DEG)
    u = pb.theoretical_control("DS", x, EnergyState, 0.0)
    assert u.shape == (1,) and u[0] == pytest.approx(-(R.u_max - hold))
    near = vec(EnergyState, phi_swg=14 * DEG, psi_swg=-10 * DEG, phi_sup=15 * DEG, psi_sup=17 * DEG,
               theta_T=-4 * DEG, E_g=52.0, E_T=0.6)
    u = pb.theoretical_control("DS", near, EnergyState, 0.0)
    assert u[0] == pytest.approx(cs.theoretical_kick(52.0, 0.6, 15 * DEG, E_STAR))


def test_ss_problem_forecasts_the_support_leg_one_step_per_horizon_step():
    x = vec(EnergyState, **COMMON, E_g=52.0, E_T=1.0)
    prob = pb.step_problem("SS", x, EnergyState, psi_sup_w_dot=1.1, H=3)
    psi_seq = -12 * DEG + np.arange(1, 4) * R.dt * 1.1
    np.testing.assert_allclose(prob.loss.a, gl.ss_targets(psi_seq))
    box = cs.ss_control_space(16 * DEG, 6 * DEG, prob.loss.a[:, 0], prob.loss.a[:, 1])
    np.testing.assert_allclose(prob.box.lo, box.lo)
    np.testing.assert_allclose(prob.box.hi, box.hi)
    u = pb.theoretical_control("SS", x, EnergyState, 1.1)
    assert u.shape == (2,)
    np.testing.assert_allclose(u, np.clip(box.u_star[0], box.lo[0], box.hi[0]))
    with pytest.raises(ValueError):
        pb.step_problem("flight", x, EnergyState, 0.0)


@given(st.sampled_from(["DS", "SS"]), st.floats(5 * DEG, 40 * DEG), st.floats(-0.5, 0.5), st.floats(-0.3, 0.3),
       st.floats(40.0, 60.0), st.floats(-2.0, 2.0), st.floats(-2.0, 2.0), st.integers(1, 4),
       st.sampled_from(["state-aware", "full", "none"]), st.floats(0.0, 3.0),
       st.one_of(st.none(), st.floats(5 * DEG, 40 * DEG)))
def test_the_box_without_the_loss_is_the_problems_box(phase, phi_sup, psi_sup, theta_T, E_g, E_T, rate, H, mode,
                                                      delta, phi_act):
    # a control step's box is computed without the loss (with_loss=False); it must be the problem's box
    x = vec(EnergyState, phi_swg=16 * DEG, psi_swg=0.1, phi_sup=phi_sup, psi_sup=psi_sup, theta_T=theta_T,
            E_g=E_g, E_T=E_T)
    kw = dict(H=H, mode=mode, delta=delta, phi_sup_act=phi_act)
    light = pb.step_problem(phase, x, EnergyState, rate, with_loss=False, **kw)
    full = pb.step_problem(phase, x, EnergyState, rate, **kw)
    assert light.loss is None and full.loss is not None
    for a, b in ((light.box.lo, full.box.lo), (light.box.hi, full.box.hi), (light.box.u_star, full.box.u_star)):
        np.testing.assert_array_equal(a, b)
    if phase == "SS":
        np.testing.assert_array_equal(light.reference, full.reference)
    else:
        assert light.reference is None and full.reference is None
    with pytest.raises(ValueError):
        pb.step_problem("flight", x, EnergyState, 0.0, with_loss=False)


@pytest.mark.smoke
def test_scripted_trial_runs_on_the_replica():
    from eed.gait.scripted import run_trial
    from eed.sim.env import WalkerEnv

    out = run_trial(WalkerEnv(), seed=0, initial_speed=0.4, max_time=0.5)
    assert 0.0 < out["time_s"] <= 0.5 + R.dt
    assert out["distance_m"] > 0.0
    assert 0.0 <= out["saturated_fraction"] <= 1.0
