"""The live view of a learning run (``eed learn --view``): the MBRL loop of Fig. 4 pushes one record
per 40 Hz step, the viewer shows the walker, the energy-state of Eq. (18) against E* of Eq. (19) and
the model's predicted energy (Fig. 6).

The control loop calls :meth:`LiveView.push` from its own thread. It never blocks (a bounded queue
that drops the oldest frame) and never raises: a record it cannot convert is counted in
``bad_records`` and its first errors are kept in ``errors``.

The page's E-STOP button (:mod:`viz.estop`) engages ``self.estop``: for a robot the safety layer's
switch, for the replica a :class:`viz.estop.SimEStop` that :meth:`LiveView.hold` honours -- the
control loop calls ``hold()`` once per step and halts there while the e-stop is engaged.

``push`` takes a :class:`viz.sources.ViewFrame` or the learning loop's step record (a dict, see
:func:`frame_from_record`).
"""

from __future__ import annotations

import sys
import threading
import traceback
from collections.abc import Callable, Mapping

import numpy as np

from viz.sources import DT, PHASES, QueueSource, ViewFrame, energies_dict
from viz.steps import record_fields


def _optional(record: Mapping, key: str, shape: tuple[int, ...]) -> np.ndarray | None:
    value = record.get(key)
    if value is None:
        return None
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        return None  # the loop logs NaN when it made no prediction
    return arr


def frame_from_record(record: Mapping, *, samples_s: float = 0.0) -> ViewFrame:
    """A :class:`ViewFrame` from a learning-loop step record with keys

    ``t`` (s), ``E`` (4: Eq. 18), ``E_star`` (J), ``phase`` (0 = DS, 1 = SS, or the string),
    ``trial``, ``distance`` (m), optional ``qpos``, optional ``samples_s`` (s; else the caller's
    count), and optional ``pred_E_mean`` / ``pred_E_std`` (4: the model's prediction of *this*
    record's ``E``, made one step earlier; NaN = none), and the teaching keys of :mod:`viz.steps`
    (``support``, ``source``, ``u``, ``u_star``, ``box_lo/hi``, ``swing_ref``, ``plan_means/vars``,
    ``evaluation``) where present."""
    phase = record.get("phase", 0)
    phase = phase if isinstance(phase, str) else PHASES[int(phase)]
    qpos = record.get("qpos")
    return ViewFrame(
        t=float(record["t"]), energies=energies_dict(record["E"], float(record["E_star"])),
        phase=phase, trial=int(record.get("trial", 0)), distance=float(record.get("distance", 0.0)),
        samples_s=float(record.get("samples_s", samples_s)), qpos=None if qpos is None else np.asarray(qpos, dtype=float),
        E_pred_mean=_optional(record, "pred_E_mean", (4,)),
        E_pred_std=_optional(record, "pred_E_std", (4,)), **record_fields(record),
    )


def view_setup(env, estop=None):
    """``(env, estop, model)`` for a live view: a default replica :class:`eed.sim.WalkerEnv` if
    ``env`` is None, the e-stop :func:`viz.estop.estop_for` gives it, and the model to draw (the
    replica's for a robot without a MuJoCo model)."""
    from viz.estop import estop_for

    if env is None:
        from eed.sim import WalkerEnv
        env = WalkerEnv()
    model = getattr(env, "model", None)
    if model is None:  # a robot without a MuJoCo model (hardware): draw the replica's
        from eed.sim import WalkerEnv
        model = WalkerEnv().model
    return env, (estop if estop is not None else estop_for(env)), model


def hold_if_estopped(estop, expired: Callable[[], bool], verbose: bool) -> bool:
    """The control loop's per-step e-stop check: while a *simulation* e-stop is engaged, block
    until Re-arm or ``expired()``; a robot's e-stop is the safety layer's and never blocks here.
    True if it held."""
    if not (estop.halts_loop and estop.engaged):
        return False
    if verbose:
        print(f"eed viewer: e-stop engaged ({estop.reason}): the run is halted, its samples are "
              "kept; Re-arm on the page continues, Ctrl-C ends it (then eed learn --resume DIR)",
              file=sys.stderr, flush=True)
    return estop.hold(give_up=expired)


class LiveView:
    """A :class:`viz.app.ViewerApp` fed from the control loop. ``env`` is the robot the loop steps
    (its ``model`` is drawn); without one, a default replica :class:`eed.sim.WalkerEnv` is created
    and exposed as ``self.env`` (pass your own to get your terrain and parameters)."""

    def __init__(self, env=None, *, host: str = "127.0.0.1", port: int = 8080,
                 max_seconds: float | None = None,
                 on_gait_speed: Callable[[float], None] | None = None, dt: float = DT,
                 maxlen: int = 256, verbose: bool = True, estop=None) -> None:
        from viz.app import ViewerApp

        self.env, self.estop, model = view_setup(env, estop)
        self.verbose = verbose
        self.dt = dt
        self.source = QueueSource("live learning", maxlen=maxlen)
        self.app = ViewerApp(model, self.source, host=host, port=port, on_gait_speed=on_gait_speed,
                             verbose=verbose, estop=self.estop).start()
        self.pushed = 0
        self.bad_records = 0
        self.errors: list[str] = []
        self.expired = False
        self._timer = None
        if max_seconds is not None:
            self._timer = threading.Timer(max_seconds, self._expire)
            self._timer.daemon = True
            self._timer.start()

    @property
    def url(self) -> str:
        return self.app.url

    def _expire(self) -> None:
        self.expired = True
        self.app.stop()

    def push(self, record) -> None:
        """Hand one step to the viewer; never blocks, never raises."""
        if self.expired:
            return
        try:
            frame = record if isinstance(record, ViewFrame) else frame_from_record(
                record, samples_s=self.pushed * self.dt)
            self.source.push(frame)
            self.pushed += 1
        except Exception:
            self.bad_records += 1
            if len(self.errors) < 5:
                self.errors.append(traceback.format_exc())

    def client_count(self) -> int:
        return len(self.app.server.get_clients())

    def stats(self) -> dict:
        """The viewer's counters (:meth:`viz.app.ViewerApp.stats`)."""
        return {**self.app.stats(), "pushed": self.pushed, "bad_records": self.bad_records}

    def hold(self) -> bool:
        """Called by the control loop once per step: while a simulation e-stop is engaged, block
        (until Re-arm, or until ``--max-seconds`` runs out); a robot's e-stop is the safety layer's
        business and never blocks here. True if it held."""
        return hold_if_estopped(self.estop, lambda: self.expired, self.verbose)

    def stop(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
        self.app.stop()


def start_live_view(host: str = "127.0.0.1", port: int = 8080, max_seconds: float | None = None,
                    env=None, process: bool = True, **kwargs):
    """Start the live view (the entry point ``eed learn --view`` uses): by default in its own
    process (:class:`viz.process.ProcessLiveView`, so the viewer never holds the control loop's
    GIL); ``process=False`` runs it as threads of this process (:class:`LiveView`)."""
    if process:
        from viz.process import ProcessLiveView
        return ProcessLiveView(env, host=host, port=port, max_seconds=max_seconds, **kwargs)
    return LiveView(env, host=host, port=port, max_seconds=max_seconds, **kwargs)
