"""Slow windows: stretches in which the *same fixed work* takes many times its usual CPU time.

The stall watch (:mod:`hardware.stalls`) sees a machine that runs nothing for > 4 ms. On this
project's shared VM the 40 Hz loop also has slow *windows* that the watch does not see: for a second
or two a step whose work takes ~2 ms of its own CPU time takes 12-45 ms of it, with no page fault and
no stall (hardware/README.md, the slow-window measurements). Is that the loop's code, or the machine? This probe
answers it without any of eed's code: on each CPU one process (pinned, SCHED_FIFO where permitted)
wakes every ``period`` (25 ms), runs a fixed block of pure-interpreter arithmetic calibrated to
``work_ms`` (2 ms) at the start, and records the block's own CPU time (``time.thread_time``) and wall
time. A block whose CPU time is ``factor`` (5) times the median is a slow block; slow blocks less
than 1 s apart form one window. On a machine whose vCPU keeps its speed there are none.

* :func:`probe` -- one CPU, in the calling process;
* :func:`work_check` -- every CPU at once, one process each (``eed bench work --seconds 180``);
* :func:`slow_windows` -- the grouping, a pure function over the block times.
"""

from __future__ import annotations

import multiprocessing
import os
import time

import numpy as np

from eed.params import RobotParams

PERIOD = RobotParams().dt
"""s: one block per 40 Hz period, as the loop's work."""
WORK_MS = 2.0
"""ms: the block's calibrated CPU time, about the loop's work between a frame and its command."""
FACTOR = 5.0
"""A block whose CPU time exceeds ``FACTOR`` x the median is slow."""
GAP = 1.0
"""s: slow blocks closer than this belong to one window."""


def _block(n: int) -> int:
    acc = 0
    for i in range(n):
        acc += (i * i) % 7
    return acc


def calibrate(work_ms: float = WORK_MS, trials: int = 15) -> int:
    """Iterations of :func:`_block` whose median CPU time is ``work_ms``."""
    if not work_ms > 0:
        raise ValueError(f"work_ms must be positive, got {work_ms}")
    n0 = 20_000
    times = []
    for _ in range(trials):
        c0 = time.thread_time()
        _block(n0)
        times.append(time.thread_time() - c0)
    per = max(float(np.median(times)), 1e-7) / n0
    return max(1, int(round(work_ms * 1e-3 / per)))


def slow_windows(t: np.ndarray, cpu_ms: np.ndarray, factor: float = FACTOR, gap: float = GAP) -> list[dict]:
    """Group the blocks (start times ``t`` in s, CPU times ``cpu_ms``) whose CPU time exceeds
    ``factor`` x the median into windows: consecutive slow blocks less than ``gap`` s apart. Each
    window: ``{"t0", "t1", "blocks", "max_cpu_ms"}`` (t1 = the start of its last slow block)."""
    t = np.asarray(t, float)
    cpu_ms = np.asarray(cpu_ms, float)
    if t.shape != cpu_ms.shape:
        raise ValueError(f"t and cpu_ms differ in shape: {t.shape} vs {cpu_ms.shape}")
    if t.size == 0:
        return []
    slow = np.flatnonzero(cpu_ms > factor * np.median(cpu_ms))
    out: list[dict] = []
    for i in slow:
        if out and t[i] - out[-1]["t1"] < gap:
            w = out[-1]
            w["t1"] = float(t[i])
            w["blocks"] += 1
            w["max_cpu_ms"] = max(w["max_cpu_ms"], float(cpu_ms[i]))
        else:
            out.append({"t0": float(t[i]), "t1": float(t[i]), "blocks": 1, "max_cpu_ms": float(cpu_ms[i])})
    return out


def probe(seconds: float, cpu: int | None = None, priority: int | None = 50, period: float = PERIOD,
          work_ms: float = WORK_MS, factor: float = FACTOR) -> dict:
    """Run the fixed block once per ``period`` for ``seconds`` on ``cpu`` (pinned if given, at
    SCHED_FIFO ``priority`` where permitted); return the CPU and wall times' summary and the slow
    windows."""
    if not (seconds > 0 and period > 0):
        raise ValueError(f"need seconds > 0 and period > 0, got {seconds}, {period}")
    from hardware.stalls import _set_fifo

    policy = _set_fifo(priority, (cpu,) if cpu is not None else None)
    n = calibrate(work_ms)
    t0 = time.monotonic()
    starts, cpus, walls = [], [], []
    k = 0
    while True:
        due = t0 + k * period
        if due - t0 >= seconds:
            break
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        w0, c0 = time.perf_counter(), time.thread_time()
        _block(n)
        c1, w1 = time.thread_time(), time.perf_counter()
        starts.append(w0)
        cpus.append((c1 - c0) * 1e3)
        walls.append((w1 - w0) * 1e3)
        k = max(k + 1, int((time.monotonic() - t0) / period) + 1)  # a late block skips its periods
    t = np.asarray(starts) - (starts[0] if starts else 0.0)
    c, w = np.asarray(cpus), np.asarray(walls)
    windows = slow_windows(t, c, factor)

    def summary(a):
        return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)), "max": float(a.max())}

    return {"cpu": cpu, "policy": policy, "seconds": seconds, "iterations": n, "blocks": int(c.size),
            "cpu_ms": summary(c), "wall_ms": summary(w),
            "slow_blocks": int(sum(x["blocks"] for x in windows)),
            "slow_windows": len(windows),
            "longest_window_s": max((x["t1"] - x["t0"] for x in windows), default=0.0),
            "blocks_over_25ms_wall": int(np.sum(w > 25.0)),
            "windows": windows[:20]}


def _probe_kw(kw: dict) -> dict:
    return probe(**kw)


def work_check(seconds: float, cpus: tuple[int, ...] | None = None, priority: int | None = 50,
               work_ms: float = WORK_MS) -> dict:
    """:func:`probe` on every CPU at once (one process per CPU, so that they share no interpreter
    lock)."""
    cpus = tuple(sorted(os.sched_getaffinity(0))) if cpus is None else tuple(cpus)
    jobs = [dict(seconds=seconds, cpu=c, priority=priority, work_ms=work_ms) for c in cpus]
    with multiprocessing.get_context("spawn").Pool(len(jobs)) as pool:
        results = pool.map(_probe_kw, jobs)
    return {"seconds": seconds, "work_ms": work_ms, "factor": FACTOR, "period_s": PERIOD, "cpus": results}
