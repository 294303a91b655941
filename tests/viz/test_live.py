"""The live view's entry point for ``eed learn --view``: records -> frames, never blocking or raising."""

import time

import numpy as np
import pytest

from viz.headless import wait_for
from viz.live import LiveView, frame_from_record
from viz.plots import EnergyHistory
from viz.sources import ReplaySource, ReplayWriter, ViewFrame, energies_dict
from viz.toy import ToyWalker

NAN4 = np.full(4, np.nan)


def record(i, pred=None, **kw):
    rec = {"t": 0.025 * i, "E": np.array([50.0, 0.1, 0.2 * i, 1.0]), "E_star": 54.44,
           "phase": i % 2, "trial": 3, "distance": 0.01 * i, "x": np.zeros(9), "u": np.zeros(2),
           "pred_E_mean": NAN4 if pred is None else pred, "pred_E_std": NAN4 if pred is None else pred * 0 + 0.5}
    rec.update(kw)
    return rec


def test_frame_from_record():
    f = frame_from_record(record(3), samples_s=1.5)
    assert (f.t, f.phase, f.trial, f.distance, f.samples_s) == (pytest.approx(0.075), "SS", 3,
                                                               pytest.approx(0.03), 1.5)
    np.testing.assert_allclose(f.E, [50.0, 0.1, 0.6, 1.0])
    assert f.E_pred_mean is None and f.qpos is None        # NaN means "no prediction"
    g = frame_from_record(record(2, pred=np.array([49.0, 0.0, 0.3, 1.2]), qpos=np.arange(3.0)),
                          samples_s=0.0)
    np.testing.assert_allclose(g.E_pred_mean, [49.0, 0.0, 0.3, 1.2])
    np.testing.assert_allclose(g.E_pred_std, 0.5)
    assert g.phase == "DS" and g.qpos.tolist() == [0, 1, 2]


def test_aligned_predictions_are_plotted_at_their_own_step():
    h = EnergyHistory()
    h.push(frame_from_record(record(0), samples_s=0))
    h.push(frame_from_record(record(1, pred=np.array([48.0, 0, 0, 0])), samples_s=0))
    t, actual_g, mean_g, up_g, lo_g = h.prediction_data()[:5]
    np.testing.assert_allclose(t, [0.025])
    np.testing.assert_allclose([actual_g[0], mean_g[0], up_g[0], lo_g[0]], [50, 48, 49, 47])


def test_live_view_push_never_raises_and_expires():
    walker = ToyWalker()
    view = LiveView(walker, port=0, max_seconds=1.0, verbose=False)
    try:
        t0 = time.perf_counter()
        for i in range(20):
            view.push(record(i, qpos=walker.data.qpos))
        view.push({"t": 1.0})                              # no E: counted, not raised
        view.push(ViewFrame(t=0.6, energies=energies_dict([1, 2, 3, 4], 5.0), trial=3))
        push_ms = (time.perf_counter() - t0) / 22 * 1e3
        assert view.pushed == 21 and view.bad_records == 1 and "KeyError" in view.errors[0]
        assert push_ms < 5.0
        assert wait_for(lambda: view.app.frames_received == 21, timeout=5)
        assert view.app.last_frame.samples_s == 0.0       # the ViewFrame pushed as is
        assert wait_for(lambda: view.expired, timeout=5)
        view.push(record(30))                              # after expiry: ignored
        assert view.pushed == 21
    finally:
        view.stop()


def test_replay_keeps_sparse_aligned_predictions(tmp_path):
    writer = ReplayWriter(tmp_path)
    writer.add(frame_from_record(record(0), samples_s=0))
    writer.add(frame_from_record(record(1, pred=np.array([48.0, 0, 0, 0])), samples_s=0))
    writer.end_trial()
    src = ReplaySource(tmp_path)
    assert src.frame_at(0).E_pred_mean is None
    np.testing.assert_allclose(src.frame_at(1).E_pred_mean, [48, 0, 0, 0])
    np.testing.assert_allclose(src.frame_at(1).E_pred_std, 0.5)


def test_record_samples_override_the_count():
    assert frame_from_record(record(1, samples_s=12.5), samples_s=3.0).samples_s == 12.5
    assert frame_from_record(record(1)).samples_s == 0.0
