"""Where the viewer's frames come from: live learning, a replay of a saved run, or the hardware.

Shows the energy-state of Eq. (18), ``E = [E_g, E_R, sign(P_T_dot) E_T, E_S]``, against the target
``E* = m |g| L_stan + 0.5 m v_p**2`` of Eq. (19), and the pMPC's predicted energy (mean and standard
deviation of the moment-matched rollout, Eq. (1)) as in the paper's Fig. 6. Nothing here computes
those quantities: producers (the learning loop, the hardware driver) compute them and hand them over
in a :class:`ViewFrame`.

The viewer *pulls*: a producer never waits for it. The app's thread calls :meth:`Source.poll`
up to 20 times a second (:data:`viz.app.SCENE_HZ`) and gets every frame that arrived since the
last call.

Sources
-------
* :class:`QueueSource` -- a producer thread (``eed learn --view``) calls ``push(frame)``, which never
  blocks: the queue is bounded and drops the *oldest* frame when full.
* :class:`ReplaySource` -- plays a saved run back, with play / pause / seek (scrub).
* :class:`HardwareSource` -- the same queue, fed by the hardware driver (``hardware`` package).

Replay format (``eed-replay-1``), written by :class:`ReplayWriter`
--------------------------------------------------------------------
A run directory ``DIR`` holds

* ``DIR/run.json`` -- ``{"format": "eed-replay-1", "dt": 0.025, "model": "model.xml" | null,
  "prediction": "<free-text label of what produced pred_mean/pred_std>"}``.
  ``model`` names an MJCF file inside ``DIR`` (written with the run, so a replay shows the model the
  run used); ``null`` means the viewer's default model.
* ``DIR/trial_0000.npz``, ``DIR/trial_0001.npz``, ... -- one file per trial, N control steps each,
  loadable with ``np.load(path, allow_pickle=False)``:

  ============== =========== ====================================================================
  key            shape/dtype meaning
  ============== =========== ====================================================================
  ``trial``      () int      trial number (as in ``eed learn``'s log)
  ``t``          (N,) float  time since the trial started, s (increasing)
  ``qpos``       (N, nq)     MuJoCo ``qpos`` of the model in ``run.json`` (rad, m), or absent
  ``E``          (N, 4)      energy-state Eq. (18): ``E_g, E_R, E_T_signed, E_S``, J
  ``E_star``     (N,)        target energy Eq. (19) in force at that step, J
  ``phase``      (N,) <U2    ``"DS"`` or ``"SS"``
  ``distance``   (N,)        distance walked in x since the trial started, m
  ``samples_s``  (N,)        training samples collected so far in the whole run, s
  ``pred_mean``  (N, H, 4)   optional: pMPC rollout mean of E issued at that step, J
  ``pred_std``   (N, H, 4)   optional: its standard deviation, J
  ``pred_dt``    () float    optional: time between rollout points, s (default ``dt``)
  ``E_pred_mean`` (N, 4)     optional: the model's prediction of this step's E made one step
                             earlier (Fig. 6), J; NaN rows where there was none
  ``E_pred_std`` (N, 4)      optional: its standard deviation, J
  ``F_foot``     (N, 2)      optional: ground reaction force per foot (left, right), N
  ``mocap_pos``  (N, k, 3)   optional: MuJoCo ``mocap_pos`` (e.g. the replica's terrain tiles), m
  ``support`` .. (N, ...)    optional: the teaching keys of :mod:`viz.steps` (control space, swing
                             reference, plan), one row per step
  ============== =========== ====================================================================

  Rollout point ``k`` (0-based) of step ``i`` predicts time ``t[i] + (k + 1) * pred_dt``.
"""

from __future__ import annotations

import json
import math
import queue
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from eed.params import RobotParams
from viz.steps import MATRIX_KEYS, VECTOR_KEYS, row_fields, stack_fields, step_arrays

DT = RobotParams().dt
"""s: the control period (Sec. IV-A1: 40 Hz), the default step of a replay."""

STEP_ARRAYS = (*VECTOR_KEYS, *MATRIX_KEYS)
ENERGY_KEYS = ("E_g", "E_R", "E_T_signed", "E_S")
"""The energy-state entries of Eq. (18), in order."""
PHASES = ("DS", "SS")
REPLAY_FORMAT = "eed-replay-1"


@dataclass(frozen=True)
class ViewFrame:
    """One control step as the viewer shows it. Producers build it; it is never mutated.

    Exactly one of ``qpos`` (MuJoCo generalised positions of the viewer's model) or
    ``body_xpos``/``body_xquat`` (world poses of every body, MuJoCo order, quaternions wxyz) should be
    given; with neither, only the plots and the status update. Use :meth:`from_mjdata` to copy
    what is needed out of a live ``MjData`` (the frame never holds the simulator's own arrays).
    """

    t: float
    """Time since the trial started, s."""
    energies: Mapping[str, float]
    """``E_g, E_R, E_T_signed, E_S`` (Eq. 18) and ``E_star`` (Eq. 19), J."""
    phase: str = "DS"
    """``"DS"`` (double support) or ``"SS"`` (single support)."""
    trial: int = 0
    distance: float = 0.0
    """Distance walked in x since the trial started, m."""
    samples_s: float = 0.0
    """Training samples collected so far, s."""
    qpos: np.ndarray | None = None
    body_xpos: np.ndarray | None = None
    body_xquat: np.ndarray | None = None
    pred_mean: np.ndarray | None = None
    """pMPC rollout mean of the energy-state, (H, 4) J; point k predicts ``t + (k+1) pred_dt``."""
    pred_std: np.ndarray | None = None
    """Its standard deviation, (H, 4) J."""
    pred_dt: float = DT
    E_pred_mean: np.ndarray | None = None
    """The model's prediction of *this* step's E (4,), made one step earlier (Fig. 6), J. Give it
    when the producer has it aligned; otherwise the viewer aligns ``pred_mean[0]`` of the previous
    frame itself."""
    E_pred_std: np.ndarray | None = None
    """Its standard deviation (4,), J."""
    F_foot: np.ndarray | None = None
    """Ground reaction force per foot (left, right), N (optional)."""
    mocap_pos: np.ndarray | None = None
    """MuJoCo ``mocap_pos`` (nmocap, 3), m: bodies moved outside qpos, e.g. the replica's terrain
    tiles (optional; with ``qpos`` only)."""
    support: int | None = None
    """Support leg, 0 left / 1 right (:mod:`viz.steps`, like every field below; None: not logged)."""
    source: int | None = None
    """Where the applied control came from: index into ``eed.learning.controls.SOURCES``."""
    evaluation: bool | None = None
    """An evaluation trial (final models, no learning)."""
    u: np.ndarray | None = None
    """Applied task-space control (2,), rad/s: DS ``[phi_sup_dot, pad]`` (Eq. 20), SS
    ``[phi_swg_dot, psi_swg_dot]`` (Eq. 22)."""
    u_star: np.ndarray | None = None
    """The theoretical control u* (2,): Eq. (25)-(26) in DS, (27)-(28) in SS; NaN-padded."""
    box_lo: np.ndarray | None = None
    """Lower bounds (2,) the control was clipped into (Eq. 24, 29-30; see :mod:`viz.steps`)."""
    box_hi: np.ndarray | None = None
    swing_ref: np.ndarray | None = None
    """SS: the swing leg's reference ``(phi*_swg, psi*^w_swg)`` (Eq. 12-13), rad; None in DS."""
    plan_means: np.ndarray | None = None
    """Predicted state means (H+1, D) of the plan behind this step's control (Eq. 1-2)."""
    plan_vars: np.ndarray | None = None
    """Their variances (H+1, D)."""
    extras: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not math.isfinite(self.t):
            raise ValueError(f"ViewFrame.t must be finite, got {self.t!r}")
        missing = [k for k in (*ENERGY_KEYS, "E_star") if k not in self.energies]
        if missing:
            raise ValueError(f"ViewFrame.energies lacks {missing}; needs {(*ENERGY_KEYS, 'E_star')}")
        if self.phase not in PHASES:
            raise ValueError(f"ViewFrame.phase must be one of {PHASES}, got {self.phase!r}")
        for name in ("qpos", "body_xpos", "body_xquat", "pred_mean", "pred_std", "E_pred_mean",
                     "E_pred_std", "F_foot", "mocap_pos", *STEP_ARRAYS):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, np.array(value, dtype=float))  # a private copy
        if (self.body_xpos is None) != (self.body_xquat is None):
            raise ValueError("give body_xpos and body_xquat together")
        if self.body_xpos is not None and (self.body_xpos.ndim != 2 or self.body_xpos.shape[1] != 3
                                           or self.body_xquat.shape != (len(self.body_xpos), 4)):
            raise ValueError(f"body_xpos must be (nbody, 3) and body_xquat (nbody, 4), got "
                             f"{self.body_xpos.shape} and {self.body_xquat.shape}")
        if self.pred_mean is not None:
            std = self.pred_std if self.pred_std is not None else np.zeros_like(self.pred_mean)
            if self.pred_mean.ndim != 2 or self.pred_mean.shape[1] != 4 or std.shape != self.pred_mean.shape:
                raise ValueError(f"pred_mean and pred_std must both be (H, 4), got "
                                 f"{self.pred_mean.shape} and {std.shape}")
            object.__setattr__(self, "pred_std", std)
        if self.E_pred_mean is not None:
            std = self.E_pred_std if self.E_pred_std is not None else np.zeros(4)
            if self.E_pred_mean.shape != (4,) or std.shape != (4,):
                raise ValueError(f"E_pred_mean and E_pred_std must be (4,), got "
                                 f"{self.E_pred_mean.shape} and {std.shape}")
            object.__setattr__(self, "E_pred_std", std)
        if not self.pred_dt > 0:
            raise ValueError(f"pred_dt must be positive, got {self.pred_dt!r}")

    @property
    def E(self) -> np.ndarray:
        """The energy-state vector Eq. (18) ``[E_g, E_R, E_T_signed, E_S]``, (4,) J."""
        return np.array([self.energies[k] for k in ENERGY_KEYS], dtype=float)

    @property
    def E_star(self) -> float:
        return float(self.energies["E_star"])

    @classmethod
    def from_mjdata(cls, data, *, E: Iterable[float], E_star: float, **kwargs) -> "ViewFrame":
        """A frame from a live ``mujoco.MjData``: copies ``qpos`` (so the simulator may step on at
        once) and uses ``data.time`` unless ``t`` is given. ``E`` is the Eq. (18) 4-vector."""
        kwargs.setdefault("t", float(data.time))
        if data.mocap_pos.size:
            kwargs.setdefault("mocap_pos", np.array(data.mocap_pos))
        return cls(energies=energies_dict(E, E_star), qpos=np.array(data.qpos), **kwargs)


def energies_dict(E: Iterable[float], E_star: float) -> dict[str, float]:
    """``{E_g, E_R, E_T_signed, E_S, E_star}`` from the Eq. (18) 4-vector and E* (Eq. 19)."""
    E = np.asarray(list(E) if not isinstance(E, np.ndarray) else E, dtype=float).reshape(-1)
    if E.shape != (4,):
        raise ValueError(f"E must be the 4-vector of Eq. (18), got shape {E.shape}")
    return {**dict(zip(ENERGY_KEYS, map(float, E))), "E_star": float(E_star)}


@runtime_checkable
class Source(Protocol):
    """What :class:`viz.app.ViewerApp` pulls from.

    ``poll()`` returns every frame that became due since the previous call (oldest first, possibly
    none) and must return quickly. ``start/pause/reset`` come from the GUI buttons; a source may
    ignore them (a live producer is never paused by the viewer unless it chose to be).
    """

    name: str

    def poll(self) -> list[ViewFrame]: ...
    def start(self) -> None: ...
    def pause(self) -> None: ...
    def reset(self) -> None: ...
    @property
    def paused(self) -> bool: ...


class QueueSource:
    """A bounded, never-blocking hand-over from a producer thread to the viewer.

    ``push`` is called by the producer (the learning loop's control thread); when ``maxlen`` frames
    wait, the oldest is dropped (counted in ``dropped``) so the producer never waits. While paused,
    ``poll`` still drains the queue (keeping it from filling) but returns nothing: the display
    freezes, the producer runs on. ``on_start / on_pause / on_reset`` let a producer react to the
    buttons if it wants to (called on viser's thread; keep them short).
    """

    def __init__(self, name: str = "live", maxlen: int = 256, *,
                 on_start: Callable[[], None] | None = None,
                 on_pause: Callable[[], None] | None = None,
                 on_reset: Callable[[], None] | None = None) -> None:
        if maxlen < 1:
            raise ValueError(f"maxlen must be >= 1, got {maxlen}")
        self.name = name
        self.maxlen = maxlen
        self._q: queue.Queue[ViewFrame] = queue.Queue(maxsize=maxlen)
        self._lock = threading.Lock()  # makes "drop oldest, then put" atomic against other pushers
        self._paused = False
        self.dropped = 0
        self.pushed = 0
        self._hooks = {"start": on_start, "pause": on_pause, "reset": on_reset}

    def push(self, frame: ViewFrame) -> None:
        """Hand a frame over; never blocks. Drops the oldest waiting frame when full."""
        if not isinstance(frame, ViewFrame):
            raise TypeError(f"push expects a ViewFrame, got {type(frame).__name__}")
        with self._lock:
            while True:
                try:
                    self._q.put_nowait(frame)
                    break
                except queue.Full:
                    try:
                        self._q.get_nowait()
                        self.dropped += 1
                    except queue.Empty:
                        pass
            self.pushed += 1

    def poll(self) -> list[ViewFrame]:
        frames = []
        while True:
            try:
                frames.append(self._q.get_nowait())
            except queue.Empty:
                break
        return [] if self._paused else frames

    @property
    def paused(self) -> bool:
        return self._paused

    def _hook(self, name: str) -> None:
        hook = self._hooks[name]
        if hook is not None:
            hook()

    def start(self) -> None:
        self._paused = False
        self._hook("start")

    def pause(self) -> None:
        self._paused = True
        self._hook("pause")

    def reset(self) -> None:
        self.poll()
        self._hook("reset")


class HardwareSource(QueueSource):
    """The hardware stream: the ``hardware`` package's driver thread builds a :class:`ViewFrame` per
    40 Hz control step (from its ``SensorFrame``, its kinematics and ``eed.energy``) and calls
    :meth:`push`, exactly as the learning loop does with :class:`QueueSource`. Nothing here talks to
    the robot; :meth:`feed_from` runs a driver's frame iterator in a daemon thread."""

    def __init__(self, name: str = "hardware", maxlen: int = 256, **hooks) -> None:
        super().__init__(name, maxlen, **hooks)
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None

    def feed_from(self, frames: Iterable[ViewFrame]) -> threading.Thread:
        """Push every frame of ``frames`` from a background thread (the iterator may block on I/O).
        An exception in the iterator ends the thread and is kept in ``self.error``."""
        def pump() -> None:
            try:
                for frame in frames:
                    self.push(frame)
            except BaseException as exc:  # kept for the app to report
                self.error = exc
        self._thread = threading.Thread(target=pump, name=f"{self.name}-feed", daemon=True)
        self._thread.start()
        return self._thread


# ----------------------------------------------------------------------------------------------
# Replay
# ----------------------------------------------------------------------------------------------

_REQUIRED = ("t", "E", "E_star", "phase", "distance", "samples_s")


@dataclass(frozen=True)
class Trial:
    """One trial of a replay, arrays as in the module docstring."""

    trial: int
    t: np.ndarray
    E: np.ndarray
    E_star: np.ndarray
    phase: np.ndarray
    distance: np.ndarray
    samples_s: np.ndarray
    qpos: np.ndarray | None = None
    pred_mean: np.ndarray | None = None
    pred_std: np.ndarray | None = None
    pred_dt: float = DT
    F_foot: np.ndarray | None = None
    mocap_pos: np.ndarray | None = None
    E_pred_mean: np.ndarray | None = None
    E_pred_std: np.ndarray | None = None
    steps: Mapping[str, np.ndarray] = field(default_factory=dict)
    """Per-step teaching keys of :mod:`viz.steps` (``support``, ``u``, ``plan_means`` ...), those
    the file has."""

    def __len__(self) -> int:
        return len(self.t)

    def frame(self, i: int) -> ViewFrame:
        return ViewFrame(
            t=float(self.t[i]), energies=energies_dict(self.E[i], self.E_star[i]),
            phase=str(self.phase[i]), trial=int(self.trial), distance=float(self.distance[i]),
            samples_s=float(self.samples_s[i]),
            qpos=None if self.qpos is None else self.qpos[i],
            pred_mean=None if self.pred_mean is None else self.pred_mean[i],
            pred_std=None if self.pred_std is None else self.pred_std[i],
            pred_dt=self.pred_dt, F_foot=None if self.F_foot is None else self.F_foot[i],
            mocap_pos=None if self.mocap_pos is None else self.mocap_pos[i],
            E_pred_mean=_finite_row(self.E_pred_mean, i), E_pred_std=_finite_row(self.E_pred_std, i),
            **row_fields(self.steps, i),
        )


def _finite_row(arr: np.ndarray | None, i: int) -> np.ndarray | None:
    """Row i of an optional per-step array, None where it is absent or NaN (no prediction)."""
    if arr is None or not np.all(np.isfinite(arr[i])):
        return None
    return arr[i]


def load_trial(path: str | Path, dt: float = DT) -> Trial:
    """Read and check one ``trial_NNNN.npz`` (format in the module docstring)."""
    path = Path(path)
    with np.load(path, allow_pickle=False) as z:
        missing = [k for k in (*_REQUIRED, "trial") if k not in z.files]
        if missing:
            raise ValueError(f"{path}: not an {REPLAY_FORMAT} trial, lacks {missing}")
        arrays = {k: z[k] for k in z.files}
    n = len(arrays["t"])
    expected = {"E": (n, 4), "E_star": (n,), "phase": (n,), "distance": (n,), "samples_s": (n,)}
    for key, shape in expected.items():
        if arrays[key].shape != shape:
            raise ValueError(f"{path}: {key} has shape {arrays[key].shape}, expected {shape}")
    if n > 1 and not np.all(np.diff(arrays["t"]) > 0):
        raise ValueError(f"{path}: t must increase")
    bad = set(np.unique(arrays["phase"]).tolist()) - set(PHASES)
    if bad:
        raise ValueError(f"{path}: phase values {sorted(bad)} are not in {PHASES}")
    for key in ("qpos", "F_foot", "pred_mean", "pred_std", "mocap_pos", "E_pred_mean", "E_pred_std"):
        if key in arrays and len(arrays[key]) != n:
            raise ValueError(f"{path}: {key} has {len(arrays[key])} rows, t has {n}")
    return Trial(
        trial=int(arrays["trial"]), t=arrays["t"].astype(float), E=arrays["E"].astype(float),
        E_star=arrays["E_star"].astype(float), phase=arrays["phase"].astype(str),
        distance=arrays["distance"].astype(float), samples_s=arrays["samples_s"].astype(float),
        qpos=arrays.get("qpos"), pred_mean=arrays.get("pred_mean"), pred_std=arrays.get("pred_std"),
        pred_dt=float(arrays.get("pred_dt", dt)), F_foot=arrays.get("F_foot"),
        mocap_pos=arrays.get("mocap_pos"), E_pred_mean=arrays.get("E_pred_mean"),
        E_pred_std=arrays.get("E_pred_std"), steps=step_arrays(arrays, n, path),
    )


def read_run_meta(run_dir: str | Path) -> dict:
    """``run.json`` of a replay directory (defaults if it is absent)."""
    path = Path(run_dir) / "run.json"
    meta = {"format": REPLAY_FORMAT, "dt": DT, "model": None, "prediction": ""}
    if path.exists():
        meta.update(json.loads(path.read_text()))
        if meta["format"] != REPLAY_FORMAT:
            raise ValueError(f"{path}: format {meta['format']!r}, this viewer reads {REPLAY_FORMAT!r}")
    return meta


class ReplayWriter:
    """Writes a run in the ``eed-replay-1`` format: ``add(frame)`` per control step, ``end_trial()``
    after each trial (writes ``trial_NNNN.npz``). The learning loop can push the same
    :class:`ViewFrame` to a :class:`QueueSource` and to this writer."""

    def __init__(self, run_dir: str | Path, *, dt: float = DT, model_xml: str | None = None,
                 prediction: str = "") -> None:
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        meta = {"format": REPLAY_FORMAT, "dt": dt, "model": None, "prediction": prediction}
        if model_xml is not None:
            (self.run_dir / "model.xml").write_text(model_xml)
            meta["model"] = "model.xml"
        (self.run_dir / "run.json").write_text(json.dumps(meta, indent=1))
        self.dt = dt
        self._frames: list[ViewFrame] = []

    def add(self, frame: ViewFrame) -> None:
        if self._frames and frame.trial != self._frames[0].trial:
            raise ValueError(f"frame of trial {frame.trial} added to trial {self._frames[0].trial}: "
                             "call end_trial() first")
        self._frames.append(frame)

    def end_trial(self) -> Path | None:
        """Write the buffered trial; returns its path (None if no frame was added)."""
        frames, self._frames = self._frames, []
        if not frames:
            return None
        out: dict[str, np.ndarray] = {
            "trial": np.array(frames[0].trial),
            "t": np.array([f.t for f in frames]),
            "E": np.stack([f.E for f in frames]),
            "E_star": np.array([f.E_star for f in frames]),
            "phase": np.array([f.phase for f in frames], dtype="<U2"),
            "distance": np.array([f.distance for f in frames]),
            "samples_s": np.array([f.samples_s for f in frames]),
        }
        for key in ("qpos", "F_foot", "pred_mean", "pred_std", "mocap_pos"):
            values = [getattr(f, key) for f in frames]
            if all(v is not None for v in values):
                out[key] = np.stack(values)
        if "pred_mean" in out:
            out["pred_dt"] = np.array(frames[0].pred_dt)
        for key in ("E_pred_mean", "E_pred_std"):  # sparse: NaN rows where a step had none
            if any(getattr(f, key) is not None for f in frames):
                out[key] = np.stack([np.full(4, np.nan) if getattr(f, key) is None
                                     else getattr(f, key) for f in frames])
        out.update(stack_fields(frames))
        path = self.run_dir / f"trial_{frames[0].trial:04d}.npz"
        np.savez_compressed(path, **out)
        return path


LEARN_RUN_FORMAT = "eed-learn-run"


def is_learning_run(run_dir: str | Path) -> bool:
    """An ``eed learn --out DIR`` directory (:mod:`eed.learning.rundir`): config.json + trials/."""
    run_dir = Path(run_dir)
    return (run_dir / "config.json").exists() and (run_dir / "trials").is_dir()


def learning_run_trials(run_dir: str | Path, dt: float = DT) -> list[Trial]:
    """The finished trials of an ``eed learn`` run, read from their per-step ``log_*`` arrays
    (``log_t, log_E, log_E_star, log_phase`` 0/1, ``log_distance``, optional ``log_qpos``,
    ``log_pred_E_mean/std``); ``samples_s`` counts the steps of the run so far."""
    paths = sorted((Path(run_dir) / "trials").glob("trial_[0-9][0-9][0-9][0-9].npz"))
    trials, samples = [], 0
    for path in paths:
        with np.load(path, allow_pickle=False) as z:
            if "log_t" not in z.files:
                raise ValueError(f"{path}: no log_t: not a trial of eed learn")
            log = {k[4:]: z[k] for k in z.files if k.startswith("log_")}
        n = len(log["t"])
        trials.append(Trial(
            trial=int(path.stem.split("_")[1]), t=log["t"].astype(float),
            E=log["E"].astype(float), E_star=log["E_star"].astype(float),
            phase=np.asarray(PHASES)[log["phase"].astype(int)], distance=log["distance"].astype(float),
            samples_s=(samples + np.arange(n)) * dt, qpos=log.get("qpos"),
            E_pred_mean=log.get("pred_E_mean"), E_pred_std=log.get("pred_E_std"),
            steps=step_arrays(log, n, path)))
        samples += n
    return trials


class ReplaySource:
    """Plays a saved run (all its trials, in order) at ``speed`` times real time.

    Reads the ``eed-replay-1`` format of this module, or an ``eed learn --out DIR`` run directory
    directly (:func:`learning_run_trials`).

    The playback position is a global step index over the concatenated trials. ``poll`` returns the
    frames between the previous position and the one the clock has reached (at most ``max_batch``,
    so a stalled viewer skips ahead instead of flooding the plots). ``seek(step)`` scrubs.
    ``clock`` is injectable for tests.
    """

    def __init__(self, run_dir: str | Path, *, speed: float = 1.0, loop: bool = False,
                 clock: Callable[[], float] = time.monotonic, max_batch: int = 64,
                 name: str | None = None) -> None:
        self.run_dir = Path(run_dir)
        if is_learning_run(self.run_dir) and not (self.run_dir / "run.json").exists():
            self.meta = {"format": LEARN_RUN_FORMAT, "dt": DT, "model": None,
                         "prediction": "LGM-FF one step ahead (eed learn)"}
            self.trials = learning_run_trials(self.run_dir, self.meta["dt"])
        else:
            self.meta = read_run_meta(self.run_dir)
            self.trials = [load_trial(p, self.meta["dt"])
                           for p in sorted(self.run_dir.glob("trial_*.npz"))]
        if not self.trials:
            raise FileNotFoundError(f"{self.run_dir}: no trial_*.npz files (format {REPLAY_FORMAT}, "
                                    f"or an eed learn run with finished trials)")
        self.name = name or f"replay {self.run_dir.name}"
        self._starts = np.cumsum([0] + [len(tr) for tr in self.trials])
        self.n_steps = int(self._starts[-1])
        self.dt = float(self.meta["dt"])
        self.speed = float(speed)
        self.loop = loop
        self.max_batch = max_batch
        self._clock = clock
        self._lock = threading.Lock()
        self._pos = 0          # next step to emit
        self._paused = False
        self._t_anchor = clock()
        self._pos_anchor = 0

    @property
    def model_xml_path(self) -> Path | None:
        return None if not self.meta.get("model") else self.run_dir / self.meta["model"]

    @property
    def position(self) -> int:
        """Index of the next step to emit, in [0, n_steps]."""
        return self._pos

    @property
    def paused(self) -> bool:
        return self._paused

    def locate(self, step: int) -> tuple[int, int]:
        """(trial index, step within that trial) of a global step index."""
        if not 0 <= step < self.n_steps:
            raise IndexError(f"step {step} outside [0, {self.n_steps})")
        k = int(np.searchsorted(self._starts, step, side="right") - 1)
        return k, int(step - self._starts[k])

    def frame_at(self, step: int) -> ViewFrame:
        k, i = self.locate(step)
        return self.trials[k].frame(i)

    def _target(self) -> int:
        if self._paused:
            return self._pos
        elapsed = (self._clock() - self._t_anchor) * self.speed
        # step anchor + i is due when elapsed reaches i dt: the anchor itself at once
        return self._pos_anchor + int(math.floor(elapsed / self.dt + 1e-9)) + 1

    def poll(self) -> list[ViewFrame]:
        with self._lock:
            target = self._target()
            if target >= self.n_steps:
                if self.loop:
                    self._rebase(0)
                    target = self._target()
                target = min(target, self.n_steps)
            if target - self._pos > self.max_batch:  # the viewer fell behind: skip ahead
                self._pos = target - self.max_batch
            frames = [self.frame_at(s) for s in range(self._pos, target)]
            self._pos = max(self._pos, target)
            return frames

    def _rebase(self, step: int) -> None:
        self._pos = self._pos_anchor = step
        self._t_anchor = self._clock()

    def seek(self, step: int) -> None:
        """Scrub to global step ``step`` (clipped); the next poll emits that step if playing, and
        :meth:`peek` shows it while paused."""
        with self._lock:
            self._rebase(int(min(max(step, 0), self.n_steps)))

    def seek_time(self, seconds: float) -> None:
        """Scrub to ``seconds`` of run time (trials back to back, dt apart)."""
        self.seek(int(round(seconds / self.dt)))

    def peek(self) -> ViewFrame | None:
        """The frame at the current position without advancing (for showing a scrubbed pose)."""
        step = min(self._pos, self.n_steps - 1)
        return self.frame_at(step) if self.n_steps else None

    def start(self) -> None:
        with self._lock:
            if self._pos >= self.n_steps:
                self._pos = 0
            self._paused = False
            self._rebase(self._pos)

    def pause(self) -> None:
        with self._lock:  # frames due but not yet polled are emitted after start()
            self._paused = True

    def reset(self) -> None:
        self.seek(0)
