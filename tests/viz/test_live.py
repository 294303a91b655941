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


def test_replay_reads_the_learning_log_layout(tmp_path):
    # the layout eed.learning.rundir writes (config.json, trials/trial_NNNN.npz with log_* arrays)
    (tmp_path / "config.json").write_text("{}")
    (tmp_path / "trials").mkdir()
    for k, n in ((0, 5), (1, 3)):
        pred = np.full((n, 4), np.nan)
        pred[1:] = 7.0
        np.savez(tmp_path / "trials" / f"trial_{k:04d}.npz", ds_X=np.zeros((2, 9)),
                 log_t=0.025 * np.arange(1, n + 1), log_E=np.tile([50.0, 1, 2, 3], (n, 1)),
                 log_E_star=np.full(n, 54.44), log_phase=np.arange(n) % 2,
                 log_distance=0.01 * np.arange(n), log_qpos=np.zeros((n, 11)),
                 log_pred_E_mean=pred, log_pred_E_std=pred * 0 + 0.1)
    (tmp_path / "trials" / "partial.npz").write_bytes(b"not read")
    src = ReplaySource(tmp_path)
    assert src.meta["format"] == "eed-learn-run" and src.n_steps == 8
    assert src.locate(6) == (1, 1)
    f0, f6 = src.frame_at(0), src.frame_at(6)
    assert f0.E_pred_mean is None and f0.phase == "DS" and f0.samples_s == 0.0
    assert f6.trial == 1 and f6.phase == "SS" and f6.samples_s == pytest.approx(6 * 0.025)
    np.testing.assert_allclose(f6.E_pred_mean, 7.0)


@pytest.mark.slow
def test_replay_reads_an_eed_learn_run_directory(tmp_path, capsys):
    # a real run (slow: the first trial compiles the planner's numba path, ~15 s)
    from eed.cli import main as eed_main
    from eed.learning.config import LearnConfig
    from eed.learning.mbrl import Learner
    from eed.learning.rundir import RunDir

    run = tmp_path / "run"
    learner = Learner(LearnConfig(samples_s=1.0), RunDir(run), progress=False)
    learner.run_one()                                   # one trial of 40 steps, no evaluation
    src = ReplaySource(run)
    assert src.meta["format"] == "eed-learn-run" and src.n_steps == 40
    f = src.frame_at(39)
    assert f.trial == 0 and f.t == pytest.approx(1.0) and f.samples_s == pytest.approx(39 * 0.025)
    assert f.qpos.shape == (learner.env.model.nq,) and f.phase in ("DS", "SS")
    with np.load(run / "trials" / "trial_0000.npz") as z:
        np.testing.assert_allclose(f.E, z["log_E"][39])
    assert eed_main(["view", "--replay", str(run), "--port", "0", "--max-seconds", "0.5"]) == 0
    assert "http://127.0.0.1:" in capsys.readouterr().out
