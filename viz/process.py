"""The live view in its own process: the learning loop of Fig. 4 hands each 40 Hz step record to a
viewer *process* (viser server, scene, plots), so the viewer's Python never competes with the control
loop for the interpreter lock. No equation of the paper is implemented here; what is shown is the
energy-state of Eq. (18) against E* of Eq. (19) and the model's prediction (Fig. 6), as in
:mod:`viz.live`.

Why a process: measured with ``eed bench view`` (viz/README.md), the in-process viewer thread's
ticks took ~1.3 ms of CPU but ~8 ms of wall time on the loaded 2-core machine (waiting for the GIL or
a core), and the learning loop's mean step time rose with it; in a separate process the loop only
pays for pickling a small batch of records into a socket.

Parent (the control loop's process)                     Child (``_viewer_main``)
----------------------------------------------------    ----------------------------------------
``push(record)``: the record's viewer keys into a       the main thread turns records into
batch (:mod:`viz.wire`: one float row per record);     :class:`viz.sources.ViewFrame` s for a
every ``batch_period`` s (or when the listener finds    :class:`viz.app.ViewerApp` (its own thread
it stale) the batch is pickled and sent as one
datagram on a non-blocking Unix socket pair (a full     poses the scene <= 20/s, plots 5/s)
socket drops the batch, counted in ``dropped``; no
feeder thread: a ``multiprocessing.Queue``'s feeder
thread needed this process's GIL at every hand-over
and made ``push`` cost ~1 ms under load)
a listener thread applies the page's E-STOP / Re-arm    the page's buttons send ``("estop", why)``
to the real e-stop (:mod:`viz.estop`: the robot's       / ``("rearm",)``; the shown state is the
safety-layer switch, or the simulation's halt) and      parent's, mirrored in a shared flag
mirrors its state back                                   (so a keyboard e-stop shows too)

``hold()``, ``expired``, ``stop()`` and ``url`` behave as in :class:`viz.live.LiveView`.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
import queue
import socket
import threading
import time
import traceback

from viz.sources import DT
from viz.steps import STEP_KEYS
from viz.wire import Packer, unpack

RECORD_KEYS = ("t", "E", "E_star", "phase", "trial", "distance", "samples_s", "qpos",
               "pred_E_mean", "pred_E_std", *STEP_KEYS)
"""The keys of a learning-loop step record the viewer uses (:func:`viz.live.frame_from_record`)."""


class _SharedEStopView:
    """The child's e-stop: shows the parent's state (shared flag + reason), asks the parent to act."""

    def __init__(self, engaged, reason, events, halts_loop: bool) -> None:
        self._engaged, self._reason, self._events = engaged, reason, events
        self.halts_loop = halts_loop

    def trigger(self, reason: str = "operator") -> None:
        self._events.put(("estop", reason))

    def rearm(self) -> None:
        self._events.put(("rearm",))

    @property
    def engaged(self) -> bool:
        return self._engaged.is_set()

    @property
    def reason(self) -> str | None:
        value = self._reason.value.decode(errors="replace")
        return value or None


MAX_DATAGRAM = 1 << 20
VIEWER_NICENESS = 10
"""Added to the viewer process's niceness: when the CPU is short, the page's frames wait, not the
control loop's steps (``eed bench view``: on the 2-core machine the viewer process at the loop's
priority cost it more than the browser did; viz/README.md)."""


def _viewer_main(model_bytes, host, port, verbose, dt, frames, events, engaged, reason,
                 halts_loop) -> None:
    """The viewer process: serve the page until a ``None`` batch (or EOF) arrives on the ``frames``
    socket. It runs at :data:`VIEWER_NICENESS`: the control loop comes first."""
    try:
        os.nice(VIEWER_NICENESS)
        from viz.app import ViewerApp
        from viz.live import frame_from_record
        from viz.sources import QueueSource

        model = pickle.loads(model_bytes)
        source = QueueSource("live learning", maxlen=256)
        estop = _SharedEStopView(engaged, reason, events, halts_loop)
        app = ViewerApp(model, source, host=host, port=port, verbose=verbose, estop=estop).start()
        app.server.on_client_connect(lambda c: events.put(("clients", len(app.server.get_clients()))))
        app.server.on_client_disconnect(
            lambda c: events.put(("clients", len(app.server.get_clients()))))
        events.put(("ready", app.url))
    except Exception:
        events.put(("failed", traceback.format_exc()))
        return
    pushed = bad = 0
    try:
        while True:
            data = frames.recv(MAX_DATAGRAM)
            batch = pickle.loads(data) if data else None
            if batch is None:
                break
            for record in unpack(*batch):
                try:
                    source.push(frame_from_record(record, samples_s=pushed * dt))
                    pushed += 1
                except Exception:
                    bad += 1
                    if bad <= 5:
                        events.put(("error", traceback.format_exc()))
    finally:
        stats = app.stats()
        app.stop()
        stats.update(pushed=pushed, bad_records=bad, dropped_in_viewer=source.dropped)
        events.put(("stats", stats))


class ProcessLiveView:
    """:class:`viz.live.LiveView`'s interface with the viewer in a child process (see module doc).

    ``env`` is drawn (its ``model`` is pickled to the child; a robot without one gets the replica's)
    and gives the e-stop (:func:`viz.estop.estop_for`). Records are sent in batches every
    ``batch_period`` s; at most ~1 MB of them wait for the child (the socket's buffer)."""

    def __init__(self, env=None, *, host: str = "127.0.0.1", port: int = 8080,
                 max_seconds: float | None = None, dt: float = DT,
                 batch_period: float = 1.0 / 60.0, verbose: bool = True, estop=None,
                 start_timeout: float = 60.0) -> None:
        from viz.live import view_setup

        self.env, self.estop, model = view_setup(env, estop)
        self.verbose = verbose
        ctx = mp.get_context("spawn")  # the control loop's process has threads: never fork it
        self._frames, child_end = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
        self._frames.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        self._frames.setblocking(False)  # a full socket drops the batch, never waits
        self._events = ctx.Queue()
        self._engaged = ctx.Event()
        self._reason = ctx.Array("c", 96)
        self.pushed = 0
        self.dropped = 0
        self.batch_period = float(batch_period)
        self._batch = Packer(RECORD_KEYS)
        self._batch_t0 = 0.0
        self._batch_lock = threading.Lock()
        self.bad_records = 0
        self.errors: list[str] = []
        self.clients = 0
        self.final_stats: dict | None = None
        self.expired = False
        self._stopped = False
        self._stop_lock = threading.Lock()
        self._proc = ctx.Process(
            target=_viewer_main, name="eed-viewer",
            args=(pickle.dumps(model), host, port, verbose, dt, child_end, self._events,
                  self._engaged, self._reason, bool(self.estop.halts_loop)), daemon=True)
        self._proc.start()
        child_end.close()
        kind, *rest = self._next_event(start_timeout)
        if kind != "ready":
            self._proc.kill()
            raise RuntimeError(f"the viewer process did not start: {rest[0] if rest else kind}")
        self.url = rest[0]
        self._listener = threading.Thread(target=self._listen, name="eed-viewer-events", daemon=True)
        self._listener.start()
        self._timer = None
        if max_seconds is not None:
            self._timer = threading.Timer(max_seconds, self._expire)
            self._timer.daemon = True
            self._timer.start()

    def _next_event(self, timeout: float):
        try:
            return self._events.get(timeout=timeout)
        except queue.Empty:
            return ("timeout",)

    def _handle(self, event) -> None:
        kind = event[0]
        if kind == "estop":
            self.estop.trigger(event[1])
        elif kind == "rearm":
            self.estop.rearm()
        elif kind == "clients":
            self.clients = int(event[1])
        elif kind == "error":
            self.bad_records += 1
            if len(self.errors) < 5:
                self.errors.append(event[1])
        elif kind == "stats":
            self.final_stats = event[1]

    def _mirror(self) -> None:
        """Copy the real e-stop's state into the flag the page shows."""
        engaged = bool(self.estop.engaged)
        if engaged:
            self._reason.value = (self.estop.reason or "operator").encode()[:95]
            self._engaged.set()
        elif self._engaged.is_set():
            self._engaged.clear()
            self._reason.value = b""

    def _listen(self) -> None:
        while self.final_stats is None:
            kind = self._next_event(0.05)
            if kind[0] != "timeout":
                try:
                    self._handle(kind)
                except Exception:
                    self.errors.append(traceback.format_exc())
            self._mirror()
            if self._batch and time.perf_counter() - self._batch_t0 > 2 * self.batch_period:
                self._send_batch()  # the loop went quiet (e.g. fitting between trials): show the last steps
            if not self._proc.is_alive() and self._events.empty():
                break

    def _expire(self) -> None:
        self.expired = True
        self.stop()

    def client_count(self) -> int:
        return self.clients

    def push(self, record) -> None:
        """Hand one step record to the viewer process; never blocks, never raises."""
        if self.expired or self._stopped:
            return
        try:
            with self._batch_lock:
                if not self._batch:
                    self._batch_t0 = time.perf_counter()
                fitted = self._batch.add(record)
            if not fitted:  # another layout (a key came or went): send what waits, start anew
                self._send_batch()
                self.push(record)
                return
        except Exception:
            self.bad_records += 1
            if len(self.errors) < 5:
                self.errors.append(traceback.format_exc())
            return
        if time.perf_counter() - self._batch_t0 >= self.batch_period:
            self._send_batch()

    def _send_batch(self) -> None:
        with self._batch_lock:
            batch = self._batch.take()
        if batch is None:
            return
        try:
            self._frames.send(pickle.dumps(batch, protocol=pickle.HIGHEST_PROTOCOL))
            self.pushed += len(batch[1])
        except OSError:  # full (BlockingIOError), too big, or the viewer is gone
            self.dropped += len(batch[1])

    def hold(self) -> bool:
        """As :meth:`viz.live.LiveView.hold`: a simulation e-stop halts the caller (the control
        loop) here until Re-arm or ``--max-seconds``; a robot's never blocks here."""
        from viz.live import hold_if_estopped

        return hold_if_estopped(self.estop, lambda: self.expired, self.verbose)

    def stats(self) -> dict | None:
        """The viewer's counters (:meth:`viz.app.ViewerApp.stats`), available after :meth:`stop`."""
        return self.final_stats

    def stop(self, timeout: float = 10.0) -> None:
        """End the viewer process (idempotent); its final counters land in :meth:`stats`."""
        with self._stop_lock:
            if self._stopped:
                return
            self._stopped = True
        if self._timer is not None:
            self._timer.cancel()
        if self._proc.is_alive():
            self._send_batch()
        end = time.monotonic() + timeout
        while self._proc.is_alive() and time.monotonic() < end:
            try:
                self._frames.send(pickle.dumps(None))
                break
            except BlockingIOError:
                time.sleep(0.05)
            except OSError:
                break
        self._proc.join(max(end - time.monotonic(), 0.1))
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(1.0)
        if threading.current_thread() is not self._listener:
            self._listener.join(2.0)
        self._frames.close()
