"""The live view in its own process (viz.process): records reach the child's viewer, push never
blocks, the page's e-stop reaches the parent's e-stop and back, and it ends by itself."""

import time
from types import SimpleNamespace

import numpy as np
import pytest

from hardware.safety import EStopSwitch
from viz.estop import SimEStop, SwitchEStop
from viz.headless import wait_for
from viz.process import RECORD_KEYS, ProcessLiveView, _SharedEStopView
from viz.wire import Packer, unpack
from viz.toy import toy_model


def record(i, model):
    return {"t": i * 0.025, "E": np.array([50.0, 1.0, 0.5, 2.0]), "E_star": 54.4, "phase": i % 2,
            "trial": 0, "distance": 0.01 * i, "qpos": np.zeros(model.nq) + 1e-3 * i,
            "plan_ms": 3.0, "u": np.zeros(4)}


def test_records_cross_the_wire_as_one_array_and_come_back_equal():
    model = toy_model()
    packer = Packer(RECORD_KEYS)
    recs = [{**record(i, model), "plan_means": np.full((4, 9), float(i)), "support": i % 2}
            for i in range(3)]
    assert all(packer.add(r) for r in recs)
    assert not packer.add(record(3, model))        # another layout (no plan): a new batch
    layout, rows = packer.take()
    assert rows.shape[0] == 3 and rows.dtype == np.float64 and len(packer) == 0
    assert "plan_ms" not in dict(layout)           # not a viewer key: not sent
    back = unpack(layout, rows)
    for r, b in zip(recs, back):
        assert set(b) == {"t", "E", "E_star", "phase", "trial", "distance", "qpos", "u",
                          "plan_means", "support"}
        for key in b:
            np.testing.assert_array_equal(b[key], np.asarray(r[key], dtype=float))


@pytest.fixture(scope="module")
def proc_view():
    model = toy_model()
    env = SimpleNamespace(model=model)
    view = ProcessLiveView(env, port=0, verbose=False)
    yield view, model
    view.stop()


def test_records_reach_the_viewer_process(proc_view):
    view, model = proc_view
    assert view.url.startswith("http://127.0.0.1:") and isinstance(view.estop, SimEStop)
    t0 = time.perf_counter()
    for i in range(200):
        view.push(record(i, model))
    push_ms = (time.perf_counter() - t0) / 200 * 1e3
    # batched: the last records go when the batch is due or the listener finds it stale
    assert wait_for(lambda: view.pushed == 200, timeout=5)
    assert view.dropped == 0 and view.errors == []
    assert push_ms < 5.0, f"push took {push_ms:.2f} ms"  # a queue hand-over, not a draw


def test_page_estop_reaches_the_parent_and_its_state_comes_back(proc_view):
    view, _ = proc_view
    estop = view.estop
    # what the child's button runs: a request to the parent over the event queue
    child_side = _SharedEStopView(view._engaged, view._reason, view._events, True)
    child_side.trigger("viser page")
    assert wait_for(lambda: estop.engaged, timeout=5) and estop.reason == "viser page"
    assert wait_for(lambda: child_side.engaged and child_side.reason == "viser page", timeout=5)
    child_side.rearm()
    assert wait_for(lambda: not estop.engaged, timeout=5)
    assert wait_for(lambda: not child_side.engaged, timeout=5)
    estop.trigger("keyboard")                      # engaged in the parent: the page shows it
    assert wait_for(lambda: child_side.reason == "keyboard", timeout=5)
    estop.rearm()
    assert wait_for(lambda: not child_side.engaged, timeout=5)


def test_push_never_blocks_when_the_viewer_is_gone():
    model = toy_model()
    view = ProcessLiveView(SimpleNamespace(model=model), port=0, verbose=False,
                           batch_period=0.0)          # every record is its own batch
    view._proc.kill()                              # the viewer died: nobody drains the queue
    view._proc.join(5)
    t0 = time.perf_counter()
    for i in range(100):
        view.push(record(i, model))
    assert time.perf_counter() - t0 < 2.0
    assert view.dropped >= 90 and view.pushed <= 10
    view.stop()


def test_max_seconds_ends_it_and_final_counters_arrive():
    model = toy_model()
    switch = EStopSwitch()
    view = ProcessLiveView(SimpleNamespace(model=model, robot=SimpleNamespace(switch=switch)),
                           port=0, verbose=False, max_seconds=3.0)
    assert isinstance(view.estop, SwitchEStop)
    for i in range(50):
        view.push(record(i, model))
    assert wait_for(lambda: view.expired, timeout=10)
    assert wait_for(lambda: view.stats() is not None, timeout=10)
    stats = view.stats()
    assert stats["pushed"] == 50 and stats["frames_received"] == 50 and stats["errors"] == []
    assert stats["scene_updates"] >= 1
    view.push(record(51, model))                   # after expiry: ignored, no error
    assert view.pushed == 50
