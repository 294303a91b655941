"""Ring buffers and the numbers behind the energy plots."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from viz.plots import EnergyHistory, RingBuffer
from viz.sources import ViewFrame, energies_dict

DT = 0.025


def frame(i, trial=0, E=None, pred=None, std=0.5):
    E = np.array([50.0 + i, 0.1 * i, -0.2 * i, 1.0 + i]) if E is None else E
    kw = {}
    if pred is not None:
        kw = dict(pred_mean=pred, pred_std=np.full(pred.shape, std), pred_dt=DT)
    return ViewFrame(t=i * DT, energies=energies_dict(E, 54.44), trial=trial, **kw)


def test_ring_buffer_keeps_the_newest_rows_in_order():
    rb = RingBuffer(3, 2)
    assert len(rb) == 0 and rb.view().shape == (0, 2)
    with pytest.raises(IndexError):
        rb.last()
    for i in range(5):
        rb.push([i, 10 * i])
    np.testing.assert_array_equal(rb.view(), [[2, 20], [3, 30], [4, 40]])
    np.testing.assert_array_equal(rb.last(), [4, 40])
    view = rb.view()
    view[0, 0] = -1                     # a copy: the buffer is untouched
    assert rb.view()[0, 0] == 2
    rb.clear()
    assert len(rb) == 0
    with pytest.raises(ValueError):
        RingBuffer(0)


@given(capacity=st.integers(1, 20), n=st.integers(0, 60))
def test_ring_buffer_matches_a_list_tail(capacity, n):
    rb = RingBuffer(capacity, 1)
    for i in range(n):
        rb.push(i)
    assert rb.view()[:, 0].tolist() == list(range(n))[-capacity:]


def test_exchange_data_is_the_energy_state_its_sum_and_e_star():
    h = EnergyHistory(window=4)
    for i in range(6):
        h.push(frame(i))
    t, E_g, E_R, E_T, E_S, total, E_star = h.exchange_data()
    np.testing.assert_allclose(t, np.arange(2, 6) * DT)
    np.testing.assert_allclose(E_g, 50 + np.arange(2, 6))
    np.testing.assert_allclose(E_T, -0.2 * np.arange(2, 6))
    np.testing.assert_allclose(total, E_g + E_R + E_T + E_S)
    np.testing.assert_allclose(E_star, 54.44)


def test_prediction_is_aligned_with_the_step_it_predicts():
    h = EnergyHistory(window=10, lead=1)
    for i in range(5):
        # at step i the rollout predicts E_g = 100 + i for step i+1, E_g = 200 + i for i+2, ...
        pred = np.array([[100.0 + i, 1, 2, 3], [200.0 + i, 1, 2, 3], [300.0 + i, 1, 2, 3]])
        h.push(frame(i, pred=pred))
    data = h.prediction_data()
    t, actual_g, mean_g, up_g, lo_g = data[:5]
    np.testing.assert_allclose(t, np.arange(1, 5) * DT)        # step 0 had no prediction for it
    np.testing.assert_allclose(actual_g, 50 + np.arange(1, 5))
    np.testing.assert_allclose(mean_g, 100 + np.arange(0, 4))  # issued one step earlier
    np.testing.assert_allclose(up_g - mean_g, 1.0)             # +2 sd with sd = 0.5
    np.testing.assert_allclose(mean_g - lo_g, 1.0)
    assert len(data) == 1 + 4 * 4 and all(np.isfinite(a).all() for a in data)
    np.testing.assert_allclose(h.prediction_data(last=2)[0], [3 * DT, 4 * DT])

    h3 = EnergyHistory(window=10, lead=3)
    for i in range(5):
        pred = np.array([[100.0 + i, 0, 0, 0], [200.0 + i, 0, 0, 0], [300.0 + i, 0, 0, 0]])
        h3.push(frame(i, pred=pred))
    t, _, mean_g = h3.prediction_data()[:3]
    np.testing.assert_allclose(t, [3 * DT, 4 * DT])
    np.testing.assert_allclose(mean_g, [300.0, 301.0])


def test_prediction_needs_matching_times_and_a_new_trial_clears():
    h = EnergyHistory(window=10)
    pred = np.zeros((3, 4))
    h.push(frame(0, pred=pred))
    h.push(ViewFrame(t=5.0, energies=energies_dict([1, 1, 1, 1], 1.0), pred_mean=pred))  # a gap
    assert len(h.prediction_data()[0]) == 0
    h.push(frame(1, trial=1, pred=pred))
    assert len(h.rows) == 1 and h.exchange_data()[0].tolist() == [DT]
    h.push(frame(0, trial=1))          # time went backwards: a fresh window
    assert len(h.rows) == 1
    with pytest.raises(ValueError):
        EnergyHistory(lead=0)
