"""eed.studies.falls: which leaves its walking range first at the end of a failed trial."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from eed.studies import falls


def test_a_torso_that_pitches_over_while_the_hip_holds_is_torso_first():
    theta = np.r_[np.full(100, 0.25), 0.25 + 0.16 * np.arange(1, 13)]   # 12 steps of pitching over
    hip = np.r_[np.full(104, 0.50), 0.50 - 0.012 * np.arange(1, 9)]     # the hip drops in the last 8
    f = falls.classify(theta, hip, "fall", trial=3)
    assert f.torso_over and f.theta_T_end == pytest.approx(0.25 + 12 * 0.16)
    # theta is 0.64 rad off its median at its 4th pitching step (index 103): 9 steps before the end
    assert f.onset_before_end_s == pytest.approx(9 / 40)
    # the hip is 24 mm low at its 2nd dropping step (index 105): 7 steps before the end
    assert f.hip_onset_before_end_s == pytest.approx(7 / 40)
    assert f.hip_drop_at_onset_mm == pytest.approx(0.0, abs=1e-9)
    s = falls.summary([f])
    assert (s["torso_first"], s["hip_first"], s["torso_over"]) == (1, 0, 1)


def test_a_trial_that_ends_inside_the_band_has_no_onset():
    theta = np.r_[np.full(50, 0.2), np.full(5, 1.5), np.full(10, 0.2)]
    assert falls.torso_onset(theta) is None
    f = falls.classify(theta, None, "back")
    assert f.onset_before_end_s is None and f.hip_onset_before_end_s is None and not f.torso_over
    assert falls.summary([f])["with_onset"] == 0


@given(st.lists(st.floats(-3, 3), min_size=1, max_size=200), st.floats(0.05, 2.0))
def test_onset_is_the_start_of_the_final_run_outside_the_band(values, band):
    x = np.array(values)
    k = falls.final_excursion(x, band)
    dev = np.abs(x - np.median(x)) > band
    if k is None:
        assert not dev[-1]
    else:
        assert dev[k:].all() and (k == 0 or not dev[k - 1])


def test_last_touchdown_reads_a_scuff_behind_the_hip():
    # DS(3) SS(10) DS(3) SS(4) DS(5): the last touchdown at step 24, 4 SS steps after lift-off at 20
    phase = np.r_[np.zeros(3), np.ones(10), np.zeros(3), np.ones(4), np.zeros(5)].astype(int)
    psi_w = np.full(phase.size, -0.25)
    psi_w[19:24] = 0.3                                  # the swing foot still behind the hip
    k, deg, ss = falls.last_touchdown(phase, psi_w)
    assert (k, ss) == (20, 4) and deg == pytest.approx(np.degrees(0.3))
    assert falls.last_touchdown(np.ones(5, int), np.zeros(5)) is None
    f = falls.classify(np.zeros(phase.size), None, "fall", phase=phase, psi_w_swg=psi_w)
    assert f.touchdown_before_end_s == pytest.approx(5 / 40) and f.touchdown_after_ss_steps == 4
    assert falls.summary([f])["touchdown_foot_behind"] == 1


def test_flight_is_an_unloaded_support_foot_in_the_last_ss():
    phase = np.r_[np.zeros(3), np.ones(6), np.zeros(3)].astype(int)   # lift-off at 3, touchdown at 9
    F = np.full(phase.size, 80.0)
    assert falls.flight_before(phase, F, 9) is False
    F[6] = 0.3                                                        # airborne at step 6
    assert falls.flight_before(phase, F, 9) is True
    F2 = np.full(phase.size, 80.0)
    F2[1] = 0.0                                                       # before the lift-off: not this SS
    assert falls.flight_before(phase, F2, 9) is False
