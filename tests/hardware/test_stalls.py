"""Machine stalls: the watch, the overlap arithmetic against a sampled twin, and the miss attribution."""

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import given, strategies as st

from hardware import stalls as S
from hardware.log import TrialLog, read_log, summary


def _sampled_overlap(gaps, t0, t1, n=20001):
    """Twin of stalled(): the fraction of [t0, t1] covered by a gap, on a fine grid."""
    t = np.linspace(t0, t1, n)
    covered = np.zeros(n, bool)
    for a, b in gaps:
        covered |= (t >= a) & (t <= b)
    return covered.mean() * (t1 - t0)


@given(st.lists(st.tuples(st.floats(0, 1), st.floats(0, 0.2)), max_size=5),
       st.floats(0, 1), st.floats(0.01, 1))
def test_stalled_time_is_the_overlap_of_the_gaps_with_the_window(raw, t0, width):
    # non-overlapping gaps, as the watch writes them (each starts after the previous one ended)
    gaps, t = [], 0.0
    for start, length in sorted(raw):
        a = max(start, t)
        gaps.append((a, a + length))
        t = a + length
    g = np.array(gaps).reshape(-1, 2)
    got = S.stalled(g, t0, t0 + width)
    assert 0.0 <= got <= width + 1e-12
    assert got == pytest.approx(_sampled_overlap(g, t0, t0 + width), abs=2e-4 * max(1.0, width) + 1e-3 * width)


def test_stalled_of_nothing_is_zero():
    assert S.stalled(np.zeros((0, 2)), 0.0, 1.0) == 0.0
    assert S.stalled(np.array([[0.0, 1.0]]), 0.5, 0.5) == 0.0


def test_a_late_step_is_explained_only_by_a_stall_that_brings_it_within_the_deadline():
    gaps = np.array([[10.000, 10.030], [20.000, 20.010]])
    steps = [
        {"t_sent": 10.040, "latency": 0.045},   # 30 ms of its 45 ms stalled: 15 ms left -> explained
        {"t_sent": 20.040, "latency": 0.045},   # 10 ms stalled: 35 ms left -> not explained
        {"t_sent": 30.040, "latency": 0.003},   # on time
        {"t_sent": 10.045, "latency": 0.004, "skipped": 1},  # a skipped frame just after the 30 ms stall
        {"t_sent": 40.100, "latency": 0.004, "skipped": 2},  # skipped with no stall before it
        {"t_sent": 50.100, "latency": 0.004, "skipped": 2, "wait": 0.060},  # the loop waited 60 ms for them
        {"t_sent": 60.100, "latency": 0.004, "skipped": 2, "wait": 0.030},  # ... only 30 ms: not the robot's
    ]
    got = S.attribute(steps, gaps)
    assert got == {"late_steps": 2, "late_explained": 1, "frames_skipped": 7, "skipped_robot_late": 2,
                   "skipped_explained": 1, "misses_unexplained": 1 + 2 + 2}


def test_the_watch_reports_a_late_wake_up_and_not_its_own_write(monkeypatch):
    sleeps = iter([0.001] * 5 + [0.030] + [0.001] * 1000)
    real_sleep = time.sleep
    monkeypatch.setattr(S.time, "sleep", lambda dt: real_sleep(next(sleeps)))
    found = []

    def slow_emit(a, b):
        found.append((a, b))
        real_sleep(0.030)  # a write that stalls must not be reported as the next gap

    S.watch(0.08, slow_emit)
    # the 30 ms sleep is reported once and the 30 ms write not at all (on a loaded machine a few
    # shorter real wake-up delays may be reported beside it: this watch runs at the normal priority)
    assert len([f for f in found if f[1] - f[0] >= 0.029]) == 1
    with pytest.raises(ValueError):
        S.watch(1.0, print, interval=0.01, threshold=0.005)
    monkeypatch.setattr(S.time, "sleep", lambda dt: None)
    t0 = time.monotonic()
    assert S.watch(60.0, print, orphaned=lambda: True) == 1000  # an orphaned watch ends by itself
    assert time.monotonic() - t0 < 5.0


def test_stall_files_are_read_up_to_a_torn_line(tmp_path):
    f = tmp_path / "s.jsonl"
    f.write_text("[1.0, 1.02]\n[2.0, 2.5]\n[3.0, 3.")
    np.testing.assert_array_equal(S.read_stalls(f), [[1.0, 1.02], [2.0, 2.5]])
    assert S.read_stalls(tmp_path / "missing.jsonl").shape == (0, 2)


def test_the_log_summary_attributes_misses_with_a_stall_file(tmp_path):
    path = tmp_path / "run.eedlog"
    with TrialLog(path) as log:
        log.trial_start(0)
        for seq, (t_sent, lat) in enumerate([(1.0, 0.003), (1.025, 0.040), (1.050, 0.003), (1.100, 0.030)], 1):
            log.timing(seq, compute=0.002, latency=lat, t_sent=t_sent, steal=0.0)
    gaps = np.array([[0.990, 1.022]])  # covers most of the second step's 40 ms
    out = summary(read_log(path), stalls=gaps)
    assert out["late_steps"] == 2 and out["deadline_misses"] == 2
    att = out["stall_attribution"]
    assert att["late_explained"] == 1 and att["misses_unexplained"] == 1 and att["stalls"] == 1
    assert "stall_attribution" not in summary(read_log(path))


def test_the_watch_process_writes_gaps_and_the_machine_check_reports_every_cpu(tmp_path):
    out = tmp_path / "w.jsonl"
    subprocess.run([sys.executable, "-m", "hardware.stalls", "--out", str(out), "--seconds", "0.3"],
                   check=True, timeout=30)
    assert out.exists() and S.read_stalls(out).shape[1] == 2
    check = S.machine_check(0.2, priority=None)
    assert {c["cpu"] for c in check["cpus"]} == set(os.sched_getaffinity(0))
    for c in check["cpus"]:
        assert c["policy"] == "normal" and c["stalls_over_4ms"] >= c["over_10ms"] >= c["over_25ms"] >= 0
    json.dumps(check)
