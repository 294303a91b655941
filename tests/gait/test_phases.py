"""Phases, roles and requirements: Sec. III-A, IV-C1 (eed.gait.phases)."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from eed.gait import phases as ph
from eed.observation import LEFT, RIGHT
from eed.params import DEG

LOADED, OFF = 120.0, 0.0


def test_one_full_step_on_a_synthetic_force_sequence():
    # start: both feet loaded, left foot behind (psi^w = +14 deg) -> DS, left is support (kicks)
    tr = ph.PhaseTracker.start(14 * DEG, -14 * DEG, [LOADED, LOADED])
    assert (tr.phase, tr.support, tr.swing) == ("DS", LEFT, RIGHT)
    seq = [  # (F_left, F_right), expected (phase, support) after the update
        ((60.0, 150.0), ("DS", LEFT)),    # rear foot unloading, still > 5 N
        ((5.01, 200.0), ("DS", LEFT)),
        ((5.0, 210.0), ("SS", RIGHT)),    # |F_sup| <= 5 N: lift-off, roles swap
        ((0.0, 220.0), ("SS", RIGHT)),    # left is now the swing leg
        ((19.99, 200.0), ("SS", RIGHT)),
        ((20.0, 180.0), ("DS", RIGHT)),   # |F_swg| >= 20 N: touchdown, labels stay
        ((150.0, 100.0), ("DS", RIGHT)),  # right (rear now) is support in DS and kicks
        ((140.0, 3.0), ("SS", LEFT)),     # right lifts off: left becomes support
    ]
    switched = []
    for F, expected in seq:
        switched.append(tr.update(F))
        assert (tr.phase, tr.support) == expected, F
        assert tr.swing == 1 - tr.support
    assert switched == [False, False, True, False, False, True, False, True]
    assert tr.n_switches == 3 and tr.steps_in_phase == 0


@given(st.lists(st.tuples(st.floats(0, 300), st.floats(0, 300)), min_size=1, max_size=60))
def test_roles_swap_exactly_at_lift_off_and_never_in_single_support(forces):
    state = ph.GaitPhase("DS", RIGHT)
    for F in forces:
        nxt, switched = ph.transition(state, F)
        if state.phase == "DS" and F[state.support] <= 5.0:
            assert switched and nxt == ph.GaitPhase("SS", state.swing)
        elif state.phase == "SS" and F[state.swing] >= 20.0:
            assert switched and nxt == ph.GaitPhase("DS", state.support)
        else:
            assert not switched and nxt == state
        state = nxt


def test_negative_force_readings_use_the_magnitude():
    nxt, switched = ph.transition(ph.GaitPhase("SS", LEFT), [100.0, -25.0])
    assert switched and nxt == ph.GaitPhase("DS", LEFT)


def test_start_up_picks_the_rear_leg_and_refuses_an_unsettled_robot():
    assert ph.initial_phase(-10 * DEG, 12 * DEG, [50, 60]) == ph.GaitPhase("DS", RIGHT)
    assert ph.initial_phase(3 * DEG, -1 * DEG, [50, 60]) == ph.GaitPhase("DS", LEFT)
    with pytest.raises(ValueError, match="settle"):
        ph.initial_phase(3 * DEG, -1 * DEG, [0.0, 0.0])   # posed in the air: both feet 0 N


def test_requirements_values():
    ds, ss = ph.ds_requirements(), ph.ss_requirements()
    assert ds.psi_swg_w == pytest.approx(-14 * DEG) and ds.psi_sup_w == pytest.approx(14 * DEG)
    assert ds.L_swg == pytest.approx(0.5 * math.cos(14 * DEG)) and ds.phi_swg == pytest.approx(14 * DEG)
    assert ss.L_sup == pytest.approx(0.5 * math.cos(14 * DEG)) and ss.phi_sup == pytest.approx(14 * DEG)


def test_bad_inputs_raise():
    with pytest.raises(ValueError):
        ph.GaitPhase("flight", LEFT)
    with pytest.raises(ValueError):
        ph.GaitPhase("DS", 2)
    with pytest.raises(ValueError):
        ph.transition(ph.GaitPhase("DS", LEFT), [1.0, np.nan])
    with pytest.raises(ValueError):
        ph.transition(ph.GaitPhase("DS", LEFT), [1.0, 2.0, 3.0])
