"""Sources: the ViewFrame contract, the never-blocking queue, the replay format and its scrubbing."""

import json
import threading

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from viz.sources import (ENERGY_KEYS, HardwareSource, QueueSource, ReplaySource, ReplayWriter,
                         Source, ViewFrame, energies_dict, load_trial)

DT = 0.025


def frame(t=0.0, trial=0, E=(50.0, 1.0, -0.5, 2.0), **kw):
    return ViewFrame(t=t, energies=energies_dict(E, 54.44), trial=trial, **kw)


class FakeClock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


# -- ViewFrame --------------------------------------------------------------------------------

def test_view_frame_energy_vector_and_validation():
    f = frame(E=(50.0, 1.0, -0.5, 2.0))
    np.testing.assert_array_equal(f.E, [50.0, 1.0, -0.5, 2.0])
    assert f.E_star == 54.44
    assert set(f.energies) == {*ENERGY_KEYS, "E_star"}
    with pytest.raises(ValueError, match="lacks"):
        ViewFrame(t=0.0, energies={"E_g": 1.0})
    with pytest.raises(ValueError, match="phase"):
        frame(phase="flight")
    with pytest.raises(ValueError, match="finite"):
        frame(t=float("nan"))
    with pytest.raises(ValueError, match=r"\(H, 4\)"):
        frame(pred_mean=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="together"):
        frame(body_xpos=np.zeros((2, 3)))
    with pytest.raises(ValueError, match="4-vector"):
        energies_dict([1.0, 2.0], 3.0)


def test_view_frame_missing_std_means_zero_and_arrays_are_copies():
    mean = np.ones((3, 4))
    f = frame(pred_mean=mean)
    np.testing.assert_array_equal(f.pred_std, np.zeros((3, 4)))
    mean[0, 0] = 99.0
    assert f.pred_mean[0, 0] == 1.0


def test_from_mjdata_copies_qpos_and_time():
    model = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><joint type='slide'/><geom size='0.1'/></body></worldbody></mujoco>")
    data = mujoco.MjData(model)
    data.qpos[0], data.time = 0.3, 1.25
    f = ViewFrame.from_mjdata(data, E=[1, 2, 3, 4], E_star=5.0, phase="SS")
    data.qpos[0] = -7.0  # the simulator steps on; the frame must not change
    assert f.qpos.tolist() == [0.3] and f.t == 1.25 and f.phase == "SS"
    np.testing.assert_array_equal(f.E, [1, 2, 3, 4])


# -- QueueSource ------------------------------------------------------------------------------

def test_queue_drops_oldest_and_counts():
    q = QueueSource(maxlen=3)
    for i in range(5):
        q.push(frame(t=i * DT))
    got = q.poll()
    assert [round(f.t / DT) for f in got] == [2, 3, 4]
    assert q.dropped == 2 and q.pushed == 5
    assert q.poll() == []
    with pytest.raises(TypeError):
        q.push({"t": 0})
    with pytest.raises(ValueError):
        QueueSource(maxlen=0)


def test_queue_pause_drains_without_returning_and_calls_hooks():
    calls = []
    q = QueueSource(maxlen=4, on_pause=lambda: calls.append("pause"),
                    on_start=lambda: calls.append("start"), on_reset=lambda: calls.append("reset"))
    q.pause()
    for i in range(3):
        q.push(frame(t=i * DT))
    assert q.paused and q.poll() == []
    q.start()
    assert q.poll() == []          # drained while paused: nothing stale shows up later
    q.push(frame(t=1.0))
    assert [f.t for f in q.poll()] == [1.0]
    q.reset()
    assert calls == ["pause", "start", "reset"]
    assert isinstance(q, Source)


def test_queue_never_blocks_a_fast_producer():
    q = QueueSource(maxlen=8)
    n = 5000
    received = []
    done = threading.Event()

    def consume():
        while not done.is_set():
            received.extend(q.poll())
        received.extend(q.poll())

    consumer = threading.Thread(target=consume)
    consumer.start()
    frames = [frame(t=i * DT) for i in range(n)]
    for f in frames:
        q.push(f)
    done.set()
    consumer.join(5)
    assert q.pushed == n
    assert len(received) + q.dropped == n
    ts = [f.t for f in received]
    assert ts == sorted(ts)        # order kept, only drops


def test_hardware_source_feeds_from_an_iterator_and_keeps_errors():
    hw = HardwareSource()

    def frames():
        yield frame(t=0.0)
        yield frame(t=DT)
        raise RuntimeError("link lost")

    hw.feed_from(frames()).join(2)
    assert [f.t for f in hw.poll()] == [0.0, DT]
    assert isinstance(hw.error, RuntimeError) and hw.name == "hardware"


# -- replay -----------------------------------------------------------------------------------

def write_run(tmp_path, lengths=(10, 6), nq=3, with_pred=True):
    writer = ReplayWriter(tmp_path, dt=DT, model_xml="<mujoco/>", prediction="test")
    for trial, n in enumerate(lengths):
        for i in range(n):
            kw = dict(qpos=np.full(nq, trial + i / 100), F_foot=[i, 2 * i])
            if with_pred:
                kw.update(pred_mean=np.full((3, 4), float(i)), pred_std=np.full((3, 4), 0.5))
            writer.add(frame(t=i * DT, trial=trial, E=(50 + i, i, -i, 2 * i),
                             phase="DS" if i % 2 else "SS", distance=0.01 * i,
                             samples_s=(sum(lengths[:trial]) + i) * DT, **kw))
        writer.end_trial()
    return writer


def test_replay_round_trip(tmp_path):
    write_run(tmp_path)
    meta = json.loads((tmp_path / "run.json").read_text())
    assert meta == {"format": "eed-replay-1", "dt": DT, "model": "model.xml", "prediction": "test"}
    tr = load_trial(tmp_path / "trial_0001.npz")
    assert tr.trial == 1 and len(tr) == 6
    np.testing.assert_allclose(tr.E[4], [54, 4, -4, 8])
    assert tr.phase.tolist() == ["SS", "DS"] * 3
    assert tr.pred_mean.shape == (6, 3, 4) and tr.pred_dt == DT
    f = tr.frame(3)
    assert f.trial == 1 and f.t == pytest.approx(3 * DT) and f.samples_s == pytest.approx(13 * DT)
    np.testing.assert_allclose(f.qpos, [1.03] * 3)
    np.testing.assert_allclose(f.F_foot, [3, 6])


def test_replay_writer_refuses_mixed_trials(tmp_path):
    w = ReplayWriter(tmp_path)
    w.add(frame(trial=0))
    with pytest.raises(ValueError, match="end_trial"):
        w.add(frame(trial=1))
    assert w.end_trial().name == "trial_0000.npz"
    assert w.end_trial() is None


def test_replay_plays_in_real_time_pauses_and_scrubs(tmp_path):
    write_run(tmp_path)
    clock = FakeClock()
    src = ReplaySource(tmp_path, clock=clock)
    assert src.n_steps == 16 and src.model_xml_path == tmp_path / "model.xml"
    assert [f.t for f in src.poll()] == [0.0]                    # step 0 is due at once
    clock.now += 4 * DT
    assert [round(f.t / DT) for f in src.poll()] == [1, 2, 3, 4]
    src.pause()
    clock.now += 1.0
    assert src.poll() == [] and src.position == 5
    src.start()
    got = src.poll()
    assert [(f.trial, round(f.t / DT)) for f in got] == [(0, 5)]
    src.seek(12)                                                  # trial 1, step 2
    assert src.locate(12) == (1, 2)
    got = src.poll()
    assert [(f.trial, round(f.t / DT)) for f in got] == [(1, 2)]
    clock.now += 100.0                                            # past the end: stops there
    got = src.poll()
    assert [(f.trial, round(f.t / DT)) for f in got] == [(1, 3), (1, 4), (1, 5)]
    assert src.poll() == [] and src.position == 16
    src.pause()
    src.seek_time(2 * DT)
    assert src.peek().t == pytest.approx(2 * DT) and src.poll() == []
    src.reset()
    assert src.position == 0


def test_replay_skips_ahead_when_the_viewer_stalls_and_loops(tmp_path):
    write_run(tmp_path, lengths=(40,))
    clock = FakeClock()
    src = ReplaySource(tmp_path, clock=clock, max_batch=5, loop=True)
    clock.now += 20 * DT
    got = src.poll()
    assert [round(f.t / DT) for f in got] == [16, 17, 18, 19, 20]
    clock.now += 30 * DT                                          # beyond the end: start over
    got = src.poll()
    assert [round(f.t / DT) for f in got] == [0]


def test_replay_rejects_bad_files(tmp_path):
    with pytest.raises(FileNotFoundError):
        ReplaySource(tmp_path)
    np.savez(tmp_path / "trial_0000.npz", t=np.arange(3.0), trial=0)
    with pytest.raises(ValueError, match="lacks"):
        load_trial(tmp_path / "trial_0000.npz")
    good = dict(trial=0, t=np.array([0.0, 0.1, 0.1]), E=np.zeros((3, 4)), E_star=np.zeros(3),
                phase=np.array(["DS"] * 3), distance=np.zeros(3), samples_s=np.zeros(3))
    np.savez(tmp_path / "trial_0000.npz", **good)
    with pytest.raises(ValueError, match="increase"):
        load_trial(tmp_path / "trial_0000.npz")
    good.update(t=np.array([0.0, 0.1, 0.2]), phase=np.array(["DS", "XX", "SS"]))
    np.savez(tmp_path / "trial_0000.npz", **good)
    with pytest.raises(ValueError, match="XX"):
        load_trial(tmp_path / "trial_0000.npz")
    (tmp_path / "run.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(ValueError, match="format"):
        ReplaySource(tmp_path)


@pytest.fixture(scope="module")
def run40(tmp_path_factory):
    path = tmp_path_factory.mktemp("run40")
    write_run(path, lengths=(25, 15), with_pred=False)
    return path


@settings(max_examples=40)
@given(advances=st.lists(st.floats(0.0, 0.3), min_size=1, max_size=30),
       pause_at=st.integers(0, 30), speed=st.sampled_from([0.5, 1.0, 3.0]))
def test_replay_emits_each_step_once_in_order(run40, advances, pause_at, speed):
    clock = FakeClock()
    src = ReplaySource(run40, clock=clock, speed=speed, max_batch=10_000)
    emitted = []
    for i, dt in enumerate(advances):
        if i == pause_at:
            src.pause()
        if i == pause_at + 2:
            src.start()
        clock.now += dt
        emitted += [(f.trial, round(f.t / DT)) for f in src.poll()]
    steps = [k * 25 + i for k, i in emitted]        # global step indices
    assert steps == list(range(len(steps)))         # consecutive from 0: no gap, no repeat
    assert len(steps) <= src.n_steps
