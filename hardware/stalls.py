"""Machine stalls: stretches in which a machine ran none of our threads, not even the highest-priority one.

On this project's shared VM a 40 Hz step can be late although its own code took 2 ms: the whole
virtual machine stops now and then (the host deschedules its vCPUs; the guest's ``steal`` counter
barely moves). A **stall watch** shows it: a thread at SCHED_FIFO *above* the control loop, on the
loop's CPU, that only sleeps ``interval`` (1 ms) in a loop and records every wake-up gap longer than
``threshold`` (4 ms). Nothing the loop does can delay it, except holding the CPU (impossible: it is
below the watch) or the interpreter lock, which is why the watch is a **separate process**
(:func:`spawn`), not a thread of the controller.

* ``python -m hardware.stalls --out FILE --cpus 0 --priority 25 --seconds T``: the watch, writing one
  JSON line ``[t_start, t_end]`` (``time.monotonic``, the same clock in every process of the
  machine) per gap; ``eed learn --robot`` starts it beside the loop (:func:`spawn`; off with
  ``EED_HW_STALLWATCH=0``) and writes ``<log>.stalls.jsonl`` next to the trial log;
* :func:`attribute`: which of a log's deadline misses a stall explains -- a late step whose latency
  minus the stalled time inside its window (frame arrival -> command) is within the deadline, or a
  skipped frame with a stall of at least one period (25 ms) before the frame that superseded it;
* ``eed bench stalls --seconds 30 --json``: the watch on every CPU of an otherwise idle machine
  (:func:`machine_check`): how often and how long the machine itself stops.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from eed.params import RobotParams

INTERVAL = 0.001
"""s: the watch's sleep."""
THRESHOLD = 0.004
"""s: a wake-up later than this after the previous one is a stall (the sleep itself takes ~1.1 ms)."""


def watch(seconds: float, emit, interval: float = INTERVAL, threshold: float = THRESHOLD,
          stop: threading.Event | None = None, orphaned=None) -> int:
    """Sleep ``interval`` in a loop for ``seconds`` (or until ``stop``, or until ``orphaned()``,
    asked about once a second, is true), calling ``emit(t0, t1)`` for every gap longer than
    ``threshold``; returns the number of wake-ups."""
    if not (interval > 0 and threshold > interval and seconds > 0):
        raise ValueError(f"need seconds > 0 and 0 < interval < threshold, got {seconds}, {interval}, {threshold}")
    t_end = time.monotonic() + seconds
    last = time.monotonic()
    n = 0
    while last < t_end and not (stop is not None and stop.is_set()):
        time.sleep(interval)
        now = time.monotonic()
        if now - last > threshold:
            emit(last, now)
            now = time.monotonic()  # the emit's own time (a write) is never taken for a stall
        last = now
        n += 1
        if orphaned is not None and n % 1000 == 0 and orphaned():
            break
    return n


def read_stalls(path: str | os.PathLike) -> np.ndarray:
    """``(K, 2)`` gaps ``[t_start, t_end]`` of a stall file (a torn last line is skipped)."""
    rows = []
    try:
        with open(path) as fh:
            for line in fh:
                try:
                    t0, t1 = json.loads(line)
                except (json.JSONDecodeError, ValueError, TypeError):
                    break
                rows.append((float(t0), float(t1)))
    except FileNotFoundError:
        pass
    return np.array(rows, dtype=float).reshape(-1, 2)


def stalled(gaps: np.ndarray, t0: float, t1: float) -> float:
    """Seconds of the gaps (K, 2) that fall inside [t0, t1]."""
    if gaps.size == 0 or not t1 > t0:
        return 0.0
    overlap = np.minimum(gaps[:, 1], t1) - np.maximum(gaps[:, 0], t0)
    return float(np.sum(np.clip(overlap, 0.0, None)))


def attribute(steps: list[dict], gaps: np.ndarray, deadline: float = RobotParams().dt, period: float = RobotParams().dt) -> dict:
    """Which deadline misses of ``steps`` the ``gaps`` explain. Each step: ``t_sent`` (monotonic s),
    ``latency`` (s), ``skipped`` (frames never answered just before this one) and ``wait`` (s the
    loop was blocked reading this frame). A late step is explained when ``latency -
    stalled(arrival, sent) <= deadline``. The frames skipped before a step were **delivered late by
    the robot** when the loop had been waiting for them at least ``skipped`` periods (``wait``): they
    came in one burst with this frame, which superseded them (the robot side, or the link, was late;
    an emulator on a stalled CPU is); otherwise they are explained when the stall in the ``skipped +
    1`` periods before this frame's arrival is >= one period. Returns counts: ``late_steps``,
    ``late_explained``, ``frames_skipped``, ``skipped_robot_late``, ``skipped_explained``,
    ``misses_unexplained``."""
    late = late_ok = skipped = robot_late = skipped_ok = 0
    for s in steps:
        t1, lat, k = float(s["t_sent"]), float(s["latency"]), int(s.get("skipped", 0))
        if not np.isfinite(lat):
            continue
        arrival = t1 - lat
        if lat > deadline:
            late += 1
            late_ok += (lat - stalled(gaps, arrival, t1)) <= deadline
        if k > 0:
            skipped += k
            if float(s.get("wait", 0.0)) >= k * period:
                robot_late += k
            else:
                skipped_ok += k * (stalled(gaps, arrival - (k + 1) * period, arrival) >= period)
    return {"late_steps": late, "late_explained": late_ok, "frames_skipped": skipped,
            "skipped_robot_late": robot_late, "skipped_explained": skipped_ok,
            "misses_unexplained": (late - late_ok) + (skipped - robot_late - skipped_ok)}


def _set_fifo(priority: int | None, cpus) -> str:
    """Pin the calling thread to ``cpus`` (if given) and give it SCHED_FIFO ``priority`` (if given)."""
    from hardware.realtime import _set_thread

    if priority is None:
        if cpus:
            try:
                os.sched_setaffinity(0, cpus)
            except OSError:
                pass
        return "normal"
    return f"SCHED_FIFO {priority}" if _set_thread(0, priority, cpus) else "normal (SCHED_FIFO refused)"


def machine_check(seconds: float, cpus: tuple[int, ...] | None = None, priority: int = 50) -> dict:
    """The watch on each CPU (one thread each, SCHED_FIFO ``priority`` where permitted) for
    ``seconds``: per CPU the number of stalls over 4 / 10 / 25 ms and the longest; and how many of
    CPU 0's stalls over 10 ms overlap a stall of another CPU (the whole machine stopped)."""
    cpus = tuple(sorted(os.sched_getaffinity(0))) if cpus is None else tuple(cpus)
    found: dict[int, list] = {c: [] for c in cpus}
    policy: dict[int, str] = {}

    def run(cpu: int) -> None:
        policy[cpu] = _set_fifo(priority, (cpu,))
        watch(seconds, lambda a, b: found[cpu].append((a, b)))

    threads = [threading.Thread(target=run, args=(c,), daemon=True) for c in cpus]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    out = {"seconds": seconds, "cpus": []}
    for c in cpus:
        g = np.array(found[c]).reshape(-1, 2)
        d = (g[:, 1] - g[:, 0]) * 1e3
        out["cpus"].append({"cpu": c, "policy": policy.get(c), "stalls_over_4ms": int(d.size),
                            "over_10ms": int(np.sum(d > 10)), "over_25ms": int(np.sum(d > 25)),
                            "max_ms": float(d.max()) if d.size else 0.0,
                            "stalled_s": float(np.sum(d) / 1e3)})
    if len(cpus) >= 2:
        g0 = np.array(found[cpus[0]]).reshape(-1, 2)
        others = np.vstack([np.array(found[c]).reshape(-1, 2) for c in cpus[1:]])
        long0 = g0[(g0[:, 1] - g0[:, 0]) > 0.010]
        out["cpu0_stalls_over_10ms"] = int(len(long0))
        out["cpu0_over_10ms_shared_with_another_cpu"] = int(sum(stalled(others, a, b) > 0.5 * (b - a)
                                                                 for a, b in long0))
    return out


def spawn(out: str | os.PathLike, cpus: tuple[int, ...] | None, priority: int | None) -> subprocess.Popen:
    """Start the watch process (``python -m hardware.stalls``) writing to ``out``, until killed. It
    starts at the normal policy (:func:`hardware.realtime.normal_policy`), not at its caller's
    SCHED_FIFO, and raises itself to ``priority`` once its imports are done."""
    Path(out).touch()  # the file exists (empty: no stall seen) even if the watch is stopped at once
    cmd = [sys.executable, "-m", "hardware.stalls", "--out", os.fspath(out), "--seconds", "1e9"]
    if cpus:
        cmd += ["--cpus", ",".join(str(c) for c in cpus)]
    if priority is not None:
        cmd += ["--priority", str(int(priority))]
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parent.parent)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    from hardware.realtime import normal_policy

    with normal_policy():  # its start-up must not run at the loop's priority (it raises its own)
        return subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hardware.stalls", description=__doc__.split("\n")[0])
    parser.add_argument("--out", required=True, help="JSON lines [t_start, t_end], appended")
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--cpus", default=None, help="pin to these CPUs (e.g. 0)")
    parser.add_argument("--priority", type=int, default=None, help="SCHED_FIFO priority (default: normal)")
    args = parser.parse_args(argv)
    from hardware.realtime import parse_cpus

    cpus = parse_cpus(args.cpus)
    parent = os.getppid()
    print(f"stall watch: {_set_fifo(args.priority, cpus)}", file=sys.stderr, flush=True)
    with open(args.out, "a", buffering=1) as fh:
        def emit(t0, t1):
            fh.write(json.dumps([round(t0, 6), round(t1, 6)]) + "\n")
        try:
            watch(args.seconds, emit, orphaned=lambda: os.getppid() != parent)  # ends with its controller
        except KeyboardInterrupt:
            pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
