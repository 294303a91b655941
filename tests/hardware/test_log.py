"""Trial logs: exact round trip, truncated files read up to the last complete record, kill -9."""

import json
import math
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from hypothesis import given, strategies as st

from hardware.log import MAGIC, TrialLog, encode_record, read_log, read_log_bytes
from tests.hardware.hw_strategies import make_frame


def write_sample(path, n=20):
    with TrialLog(path, meta={"run": "test", "seed": 3}) as log:
        log.trial_start(1, seed=3)
        for i in range(n):
            f = make_frame(seq=i + 1, stamp=0.025 * i, cmd_age=0.01 if i else math.inf)
            log.sensor(f)
            log.command(i + 1, [7.0, 0, 0, 0], [6.0, 0, 0, 0], deadline_miss=False)
            log.planner(i + 1, u_plan=np.arange(12.0).reshape(3, 4), cost=np.float64(1.5),
                        iters=np.int64(4), mask=np.array([True, False]))
            log.timing(i + 1, read=1e-4, plan=2e-3)
        log.trial_end(1, "joint_limit", steps=n)
    return path


def test_round_trip_keeps_arrays_frames_and_infinities(tmp_path):
    p = write_sample(tmp_path / "a.eedlog")
    c = read_log(p)
    assert not c.truncated and c.problem is None
    kinds = [r["kind"] for r in c.records]
    assert kinds[:2] == ["meta", "trial_start"] and kinds[-1] == "trial_end"
    assert len(c.of_kind("sensor")) == len(c.of_kind("planner")) == 20
    plan = c.of_kind("planner")[3]
    assert plan["u_plan"].shape == (3, 4) and plan["u_plan"][2, 3] == 11.0 and plan["iters"] == 4
    assert plan["mask"].dtype == bool and plan["mask"].tolist() == [True, False]
    frames = c.frames()
    assert math.isinf(frames[0].cmd_age) and frames[1].cmd_age == 0.01
    orig = make_frame(seq=5, stamp=0.1, cmd_age=0.01)
    np.testing.assert_array_equal(frames[4].sensor.theta_act, orig.sensor.theta_act)
    np.testing.assert_array_equal(frames[4].u_applied, orig.u_applied)
    assert c.of_kind("command")[0]["u_sent"].tolist() == [6.0, 0, 0, 0]


def test_every_truncation_point_reads_up_to_the_last_complete_record(tmp_path):
    p = write_sample(tmp_path / "a.eedlog", n=1)
    data = p.read_bytes()
    full = read_log(p).records
    ends, off = [], len(MAGIC)
    for r in full:
        off += len(encode_record(r))
        ends.append(off)
    assert ends[-1] == len(data)
    for cut in range(len(MAGIC), len(data) + 1):
        c = read_log_bytes(data[:cut])
        complete = sum(e <= cut for e in ends)
        assert len(c.records) == complete
        assert c.truncated == (cut not in [len(MAGIC)] + ends)
        assert c.valid_bytes == ([len(MAGIC)] + ends)[complete]
    q = tmp_path / "cut.eedlog"
    q.write_bytes(data[:3])
    assert read_log(q).records == [] and read_log(q).truncated


@given(pos=st.integers(0, 10_000), bit=st.integers(0, 7))
def test_a_corrupt_byte_stops_reading_there_and_never_raises(pos, bit, tmp_path_factory):
    p = tmp_path_factory.mktemp("c") / "a.eedlog"
    data = bytearray(write_sample(p, n=2).read_bytes())
    full = len(read_log(p).records)
    pos = len(MAGIC) + pos % (len(data) - len(MAGIC))
    data[pos] ^= 1 << bit
    p.write_bytes(bytes(data))
    c = read_log(p)
    assert c.truncated and len(c.records) < full
    assert c.valid_bytes <= pos


def test_appending_to_a_torn_log_cuts_the_tail_first(tmp_path):
    p = write_sample(tmp_path / "a.eedlog", n=2)
    n = len(read_log(p).records)
    p.write_bytes(p.read_bytes()[:-5])
    with TrialLog(p) as log:
        log.event("resumed")
    c = read_log(p)
    assert not c.truncated and len(c.records) == n and c.records[-1]["name"] == "resumed"


def test_not_a_log_is_an_error(tmp_path):
    p = tmp_path / "x"
    p.write_bytes(b"hello world")
    with pytest.raises(ValueError):
        read_log(p)
    with pytest.raises(ValueError):
        encode_record({"no": "kind"})


WRITER = textwrap.dedent("""
    import sys, time
    import numpy as np
    from hardware.log import TrialLog
    log = TrialLog(sys.argv[1], meta={"writer": "kill test"})
    print("ready", flush=True)
    i = 0
    while True:  # 400 records/s, each with its wall-clock time, until killed
        log.append({"kind": "tick", "i": i, "wall": time.time(), "x": np.arange(8.0) * i})
        i += 1
        time.sleep(0.0025)
""")


def test_sigkill_loses_at_most_the_last_second(tmp_path):
    p = tmp_path / "killed.eedlog"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(p)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(1.5)
        t_kill = time.time()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    c = read_log(p)
    ticks = c.of_kind("tick")
    assert c.records[0]["kind"] == "meta"
    assert len(ticks) > 100                                   # it really ran (~400/s for 1.5 s)
    assert [r["i"] for r in ticks] == list(range(len(ticks)))  # nothing missing in the middle
    lost = t_kill - ticks[-1]["wall"]
    assert lost < 1.0, f"lost {lost:.3f} s of records"
    assert ticks[-1]["x"].tolist() == (np.arange(8.0) * ticks[-1]["i"]).tolist()
    print(json.dumps({"records": len(ticks), "lost_s": lost, "truncated_tail": c.truncated}))


def test_fsync_runs_in_the_background_not_in_append(tmp_path, monkeypatch):
    import threading

    import hardware.log as L

    threads = []
    real_fsync = L.os.fsync

    def slow_fsync(fd):
        threads.append(threading.current_thread() is threading.main_thread())
        time.sleep(0.1)                      # a slow disk (100 ms was measured here)
        real_fsync(fd)

    monkeypatch.setattr(L.os, "fsync", slow_fsync)
    log = TrialLog(tmp_path / "bg.eedlog", fsync_interval=0.1)
    t_end = time.monotonic() + 0.8
    while time.monotonic() < t_end:
        log.append({"kind": "tick", "x": np.arange(16.0)})
        time.sleep(0.005)
    log.close()
    assert threads.count(False) >= 3         # the background thread synced, about every 0.2 s
    assert threads.count(True) == 1          # the caller's thread only in close(), never in append
    assert len(read_log(tmp_path / "bg.eedlog").of_kind("tick")) == log.records


class _ProxyFile:
    """A log file whose write() notes the calling thread (and can fail like a full disk)."""

    def __init__(self, f, fail=False):
        self.f, self.fail, self.threads = f, fail, []

    def write(self, data):
        import threading

        self.threads.append(threading.current_thread() is threading.main_thread())
        if self.fail:
            raise OSError(28, "No space left on device")
        return self.f.write(data)

    def fileno(self):
        return self.f.fileno()

    @property
    def closed(self):
        return self.f.closed

    def close(self):
        self.f.close()


def test_writes_happen_in_the_writer_thread_in_order(tmp_path):
    log = TrialLog(tmp_path / "w.eedlog", fsync_interval=0.05)
    proxy = log._f = _ProxyFile(log._f)
    for i in range(200):
        log.append({"kind": "tick", "i": i})
        if i % 50 == 0:
            time.sleep(0.02)  # let the writer run now and then
    log.close()
    assert proxy.threads and not any(proxy.threads)  # never the caller's thread
    assert [r["i"] for r in read_log(tmp_path / "w.eedlog").of_kind("tick")] == list(range(200))


def test_a_failing_writer_is_reported_not_silent(tmp_path):
    log = TrialLog(tmp_path / "full.eedlog")
    log._f = _ProxyFile(log._f, fail=True)
    log.append({"kind": "tick", "i": 0})
    deadline = time.monotonic() + 5.0
    while log._error is None and time.monotonic() < deadline:
        time.sleep(0.01)
    with pytest.raises(OSError, match="writer failed"):
        log.append({"kind": "tick", "i": 1})
    with pytest.raises(OSError):
        log.close()


def test_deferred_records_are_snapshots_encoded_later_in_order(tmp_path):
    log = TrialLog(tmp_path / "d.eedlog")
    u = np.array([1.0, 2.0])
    log.append({"kind": "tick", "i": 0})
    log.append({"kind": "tick", "i": 1, "u": u}, defer=True)
    log.timing(2, defer=True, compute=1e-3)
    u[:] = -9.0  # changed after the deferral: the record keeps the values it was given
    assert log.records == 1  # nothing encoded yet
    log.encode_deferred()
    assert log.records == 3
    log.planner(3, defer=True, cost=1.0)
    log.append({"kind": "tick", "i": 4})  # an immediate record encodes the deferred ones first
    log.sensor(make_frame(seq=5), defer=True)
    log.close()  # and close encodes what is still deferred
    recs = read_log(tmp_path / "d.eedlog").records
    assert [r["kind"] for r in recs] == ["tick", "tick", "timing", "planner", "tick", "sensor"]
    assert recs[1]["u"].tolist() == [1.0, 2.0] and recs[5]["seq"] == 5


def test_command_arrival_is_frame_sampling_to_the_answering_commands_arrival():
    from hardware.log import command_arrival, latency_regime

    dt = 0.025
    records = []
    for k in range(6):                 # commands arrive 4 ms after their frame, the next frame reports
        stamp = k * dt                 # the last command's age: dt - 4 ms
        records.append({"trial": 0, "stamp": stamp, "cmd_age": (dt - 0.004) if k else float("inf")})
    records.append({"trial": 1, "stamp": 10.0, "cmd_age": 0.021})   # a new trial: no pair across it
    records.append({"trial": 1, "stamp": 10.025, "cmd_age": 0.2})    # stale: answered no frame of the pair
    got = command_arrival(records)
    np.testing.assert_allclose(got, np.full(5, 0.004), atol=1e-12)
    assert latency_regime(4.0).startswith("u* alone") and latency_regime(15.0).startswith("u* needs")
    assert latency_regime(25.0).startswith("beyond")


def test_the_emulators_replica_carries_the_servo_latency():
    from hardware.emulator import make_replica

    replica = make_replica(command_latency=10.0)
    if replica.is_stand_in:
        pytest.skip("eed.sim is not importable here")
    assert replica.env.latency.n_latency == 10 and replica._get("rough10").latency.n_latency == 10
