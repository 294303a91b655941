"""Where a late 40 Hz step spent its time: a stack sampler for the loop thread (diagnostics).

A late step (:mod:`hardware.safety`) is one of three things, told apart per step by the timing
record's ``cpu`` and ``runq`` (:class:`hardware.realtime.ThreadSchedClock`): the loop's own work,
other tasks on its CPU, or blocking. When it is the loop's own work, the question is *which* code:
:class:`StackSampler` records the loop thread's Python stack every ``interval`` seconds into a ring
buffer, and :meth:`StackSampler.keep` writes the samples of one time window (a late step's) to a
JSON-lines file, one line per window::

    {"seq": 1234, "t0": ..., "t1": ..., "samples": [[t, ["file:line func", ...]], ...]}

``EED_HW_TRACE=PATH eed learn --robot ...`` turns it on (:func:`hardware.learning.robot_env`); the
sampler thread runs at SCHED_FIFO above the loop on the loop's CPU when the loop is real-time, so it
samples the loop while it runs. Off by default: sampling at 1 kHz costs the loop a few per cent.
"""

from __future__ import annotations

import collections
import json
import os
import sys
import threading
import time


class StackSampler:
    """Sample thread ``target`` (its ``threading.get_ident()``) every ``interval`` s, keeping the
    last ``keep_s`` seconds; :meth:`keep` (any thread) queues a window for writing to ``path``."""

    def __init__(self, path: str | os.PathLike, target: int | None = None, interval: float = 0.001,
                 keep_s: float = 2.0, depth: int = 8) -> None:
        if not interval > 0 or not keep_s > interval:
            raise ValueError(f"need 0 < interval < keep_s, got {interval}, {keep_s}")
        self.path = os.fspath(path)
        self.target = threading.get_ident() if target is None else target
        self.interval, self.depth = float(interval), int(depth)
        self._ring: collections.deque = collections.deque(maxlen=int(keep_s / interval) + 1)
        self._windows: collections.deque = collections.deque()
        self._stop = threading.Event()
        self.windows_written = 0
        self._thread = threading.Thread(target=self._run, name="eed-stack-sampler", daemon=True)

    def start(self, priority: int | None = None, cpus: tuple[int, ...] | None = None) -> "StackSampler":
        """Start sampling; with ``priority``, the sampler thread asks for SCHED_FIFO ``priority``
        (and ``cpus``) for itself (refusal leaves it as it is)."""
        self._setup = (priority, cpus)
        self._thread.start()
        return self

    def _stack(self) -> list[str] | None:
        frame = sys._current_frames().get(self.target)
        out = []
        while frame is not None and len(out) < self.depth:
            code = frame.f_code
            out.append(f"{os.path.basename(code.co_filename)}:{frame.f_lineno} {code.co_name}")
            frame = frame.f_back
        return out or None

    def _run(self) -> None:
        priority, cpus = self._setup
        if priority is not None:
            from hardware.realtime import _set_thread

            _set_thread(0, priority, cpus)
        with open(self.path, "a") as fh:
            while not self._stop.is_set():
                stack = self._stack()
                if stack is not None:
                    self._ring.append((time.monotonic(), stack))
                while self._windows:
                    self._write(fh, *self._windows.popleft())
                time.sleep(self.interval)
            while self._windows:
                self._write(fh, *self._windows.popleft())

    def _write(self, fh, seq: int, t0: float, t1: float) -> None:
        samples = [[round(t - t0, 4), s] for t, s in list(self._ring) if t0 <= t <= t1]
        fh.write(json.dumps({"seq": seq, "t0": t0, "t1": t1, "samples": samples}) + "\n")
        fh.flush()
        self.windows_written += 1

    def keep(self, seq: int, t0: float, t1: float) -> None:
        """Write the samples taken between ``t0`` and ``t1`` (``time.monotonic``) soon."""
        self._windows.append((int(seq), float(t0), float(t1)))

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)


def read_trace(path: str | os.PathLike) -> list[dict]:
    """The windows of a trace file (a torn last line is skipped)."""
    rows = []
    with open(path) as fh:
        for line in fh:
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                break
    return rows
