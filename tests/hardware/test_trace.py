"""The stack sampler finds the function a thread is busy in, and writes only the windows asked for."""

import threading
import time

import pytest

from hardware.trace import StackSampler, read_trace


def _busy_in_a_known_place(seconds):
    t_end = time.monotonic() + seconds
    x = 0
    while time.monotonic() < t_end:
        x += 1
    return x


def test_the_sampler_records_the_target_threads_stack_in_the_kept_window(tmp_path):
    out = tmp_path / "trace.jsonl"
    ready, result = threading.Event(), {}

    def target():
        result["ident"] = threading.get_ident()
        ready.set()
        time.sleep(0.05)
        t0 = time.monotonic()
        _busy_in_a_known_place(0.15)
        result["window"] = (t0, time.monotonic())

    worker = threading.Thread(target=target)
    worker.start()
    ready.wait()
    sampler = StackSampler(out, target=result["ident"], interval=0.001, keep_s=2.0).start()
    worker.join()
    sampler.keep(7, *result["window"])
    time.sleep(0.05)
    sampler.close()
    rows = read_trace(out)
    assert len(rows) == 1 and rows[0]["seq"] == 7 and sampler.windows_written == 1
    samples = rows[0]["samples"]
    assert len(samples) >= 10  # ~1 kHz over 150 ms, even on a loaded machine
    # sample times are rounded to 0.1 ms (StackSampler._write): allow half a step at the window's end
    assert all(0.0 <= t <= result["window"][1] - result["window"][0] + 5e-5 + 1e-9 for t, _ in samples)
    inside = sum(any("_busy_in_a_known_place" in f for f in stack) for _, stack in samples)
    assert inside >= 0.8 * len(samples)
    with pytest.raises(ValueError):
        StackSampler(out, interval=0.0)
