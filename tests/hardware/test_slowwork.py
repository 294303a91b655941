"""The slow-window probe: the window grouping against a twin, the calibration, and a short probe."""

import json
import time

import numpy as np
import pytest
from hypothesis import given, strategies as st

from hardware import slowwork as W


def _twin_windows(t, cpu, factor, gap):
    """Twin of slow_windows(): split the slow blocks' times where consecutive ones are >= gap apart."""
    cut = factor * np.median(cpu)
    ts = [(ti, ci) for ti, ci in zip(t, cpu) if ci > cut]
    groups = []
    for ti, ci in ts:
        if groups and ti - groups[-1][-1][0] < gap:
            groups[-1].append((ti, ci))
        else:
            groups.append([(ti, ci)])
    return [(g[0][0], g[-1][0], len(g), max(c for _, c in g)) for g in groups]


@given(st.lists(st.tuples(st.floats(0.001, 2.0), st.floats(0.1, 50.0)), min_size=1, max_size=60),
       st.floats(1.5, 10.0), st.floats(0.05, 3.0))
def test_slow_windows_match_a_twin(raw, factor, gap):
    t = np.cumsum([d for d, _ in raw])
    cpu = np.array([c for _, c in raw])
    got = [(w["t0"], w["t1"], w["blocks"], w["max_cpu_ms"]) for w in W.slow_windows(t, cpu, factor, gap)]
    assert got == _twin_windows(t, cpu, factor, gap)
    assert sum(g[2] for g in got) == int(np.sum(cpu > factor * np.median(cpu)))


def test_a_steady_machine_has_no_slow_window_and_a_burst_is_one():
    t = np.arange(200) * 0.025
    cpu = np.full(200, 2.0)
    assert W.slow_windows(t, cpu) == []
    cpu[100:140:3] = 30.0
    (w,) = W.slow_windows(t, cpu)
    assert w["blocks"] == 14 and w["max_cpu_ms"] == 30.0 and w["t0"] == pytest.approx(2.5)
    with pytest.raises(ValueError):
        W.slow_windows(t, cpu[:-1])


def test_the_calibrated_block_takes_about_the_asked_cpu_time():
    n = W.calibrate(1.0)
    times = []
    for _ in range(9):
        c0 = time.thread_time()
        W._block(n)
        times.append((time.thread_time() - c0) * 1e3)
    assert 0.25 < float(np.median(times)) < 4.0  # 1 ms asked; a calibration off by 4x fails
    with pytest.raises(ValueError):
        W.calibrate(0.0)


def test_a_short_probe_reports_its_blocks():
    out = W.probe(0.3, priority=None)
    assert out["policy"] == "normal" and 8 <= out["blocks"] <= 13  # one per 25 ms period
    assert out["cpu_ms"]["median"] <= out["cpu_ms"]["p99"] <= out["cpu_ms"]["max"]
    assert out["slow_blocks"] >= out["slow_windows"] >= 0
    json.dumps(out)
    with pytest.raises(ValueError):
        W.probe(0.0)


def test_the_bench_refuses_a_bad_duration(capsys):
    from eed.cli import main

    with pytest.raises(SystemExit, match="--seconds must be positive"):
        main(["bench", "work", "--seconds", "0"])
