"""The effective-delay fit of eed.studies.servo_lag (deviation L21): exact on synthetic increments,
and on the replica the swing leg answers later with a latency than without."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from eed.states import STATE_FORMULATIONS
from eed.studies.servo_lag import effective_delay, exploring_trials, samples_at, window_fit

NAMES = STATE_FORMULATIONS["eed"].names()


@given(st.floats(0.001, 0.03), st.floats(0.001, 0.03), st.floats(0.001, 0.03), st.floats(0.001, 0.03))
def test_the_fit_recovers_the_split_of_the_motion_between_the_two_commands(a_phi, b_phi, a_psi, b_psi):
    rng = np.random.default_rng(0)
    n = 200
    X = rng.normal(size=(n, len(NAMES)))
    U = rng.uniform(-3, 3, size=(n, 4))          # [phi_prev, psi_prev, phi_new, psi_new]
    Xn = X.copy()
    Xn[:, NAMES.index("phi_swg")] += a_phi * U[:, 0] + b_phi * U[:, 2] + 0.01
    Xn[:, NAMES.index("psi_swg")] += a_psi * U[:, 1] + b_psi * U[:, 3]
    out = effective_delay(X, U, Xn, period=0.025)
    assert out["phi_swg"]["a_in_flight"] == pytest.approx(a_phi, abs=1e-5)
    assert out["phi_swg"]["b_new"] == pytest.approx(b_phi, abs=1e-5)
    assert out["phi_swg"]["d_eff_ms"] == pytest.approx(25.0 * a_phi / (a_phi + b_phi), abs=0.06)
    assert out["psi_swg"]["d_eff_ms"] == pytest.approx(25.0 * a_psi / (a_psi + b_psi), abs=0.06)
    assert out["phi_swg"]["R2"] == pytest.approx(1.0)


def test_on_the_replica_a_latency_delays_the_swing_legs_answer():
    samples, logs = exploring_trials(15.0, 8.0)
    late = effective_delay(*samples, period=0.025)
    now = effective_delay(*samples_at(0.0, 8.0), period=0.025)
    assert late["phi_swg"]["d_eff_ms"] > now["phi_swg"]["d_eff_ms"] + 7.0
    assert now["phi_swg"]["d_eff_ms"] > 2.0             # the servo lags even without a latency (R7)
    # L22: a window that starts when the servo answers holds less of the previous command's motion
    at_latency, at_answer = window_fit(logs, 15.0), window_fit(logs, 15.0 + now["phi_swg"]["d_eff_ms"])
    assert at_latency["steps"] == at_answer["steps"] > 50
    assert abs(at_answer["phi_swg"]["coef_previous"]) < 0.5 * abs(at_latency["phi_swg"]["coef_previous"])
