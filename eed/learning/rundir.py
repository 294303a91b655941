"""A learning run on disk: config, every trial's samples and log, models, metrics.

Layout of ``--out DIR``::

    DIR/config.json             the LearnConfig (a resumed run must match it)
    DIR/trials/trial_0000.npz   one file per finished trial: transition samples per phase
                                (ds_X, ds_U, ds_Xn, ds_crossed, ds_trial, ss_...) and the per-step
                                log (log_* arrays: t, qpos, energies, predictions, phase ...;
                                log_frame is the raw sensor frame, eed.observation.FRAME_FIELDS;
                                log_pred_x_mean / log_pred_x_var the model's prediction of x_t
                                made at t-1, NaN where no plan was used)
    DIR/trials/partial.npz      the trial in progress, rewritten every few seconds of samples, so
                                a crash (even kill -9) loses at most that much; on resume it is
                                taken in as an interrupted trial. It is written by a background
                                thread (:meth:`RunDir.save_partial_async`), so its build, write and
                                fsync stay out of the 40 Hz control step
    DIR/models/ds.npz, ss.npz   the latest models (after every trial)
    DIR/models/trial_0000_ds.npz ... the models fitted after each trial (for success-vs-samples curves)
    DIR/metrics.jsonl           one JSON line per finished trial (samples_s, distance_m, success,
                                reason, wall_s, ...)

Every file is written to a temporary name and renamed into place (atomic on POSIX), so a crash never
leaves a half-written file under the final name.
"""

from __future__ import annotations

import json
import os
import sys
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np

from eed.learning.config import LearnConfig
from eed.learning.dataset import Dataset
from eed.params import RobotParams


def _atomic_savez(path: Path, arrays: dict[str, np.ndarray]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        np.savez(fh, **arrays)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


class RunDir:
    """The files of one run (see the module docstring)."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.trials = self.path / "trials"
        self.models = self.path / "models"
        self._writer: threading.Thread | None = None

    # --- creation and resume ---------------------------------------------------------------------

    def create(self, config: LearnConfig, *, exist_ok: bool = False) -> None:
        """Start a new run. Refuses a directory that already holds a run unless ``exist_ok``."""
        if (self.path / "config.json").exists() and not exist_ok:
            raise FileExistsError(f"{self.path} already holds a run: use --resume {self.path} to "
                                  "continue it, or choose another --out")
        self.trials.mkdir(parents=True, exist_ok=True)
        self.models.mkdir(parents=True, exist_ok=True)
        (self.path / "config.json").write_text(config.to_json())

    def config(self) -> LearnConfig:
        f = self.path / "config.json"
        if not f.exists():
            raise FileNotFoundError(f"{self.path} holds no run (no config.json)")
        return LearnConfig.from_json(f.read_text())

    def trial_files(self) -> list[Path]:
        return sorted(self.trials.glob("trial_[0-9][0-9][0-9][0-9].npz"))

    def adopt_partial(self) -> bool:
        """Turn a left-over ``partial.npz`` (a crashed trial) into the next finished trial file.
        Returns whether there was one."""
        partial = self.trials / "partial.npz"
        if not partial.exists():
            return False
        index = len(self.trial_files())
        os.replace(partial, self.trials / f"trial_{index:04d}.npz")
        with np.load(self.trials / f"trial_{index:04d}.npz") as data:
            samples = float(data["log_t"].size) * RobotParams().dt if "log_t" in data else 0.0
        self.append_metrics({"trial": index, "samples_s": samples, "distance_m": float("nan"),
                             "success": False, "reason": "interrupted"})
        return True

    def load_dataset(self, D: int, in_flight: bool = False) -> Dataset:
        """All samples of the finished trials, in order (``in_flight``: deviation L21's samples)."""
        ds = Dataset(D, in_flight=in_flight)
        for f in self.trial_files():
            with np.load(f) as data:
                ds.ds.extend_from(data, "ds")
                ds.ss.extend_from(data, "ss")
        return ds

    def metrics(self) -> list[dict]:
        f = self.path / "metrics.jsonl"
        if not f.exists():
            return []
        rows = []
        for line in f.read_text().splitlines():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                break  # a torn last line from a crash: ignore it
        return rows

    # --- writing ---------------------------------------------------------------------------------

    def save_partial(self, arrays: dict[str, np.ndarray]) -> None:
        _atomic_savez(self.trials / "partial.npz", arrays)

    def save_partial_async(self, build: Callable[[], dict[str, np.ndarray]]) -> bool:
        """Build and write ``partial.npz`` in a background thread, so that neither the arrays' build
        nor the write and fsync (up to ~100 ms on a shared VM, deviation H6) delays the caller's
        control step. If the previous partial write is still running, this one is skipped (returns
        False): the next flush writes a newer partial anyway. :meth:`save_trial` waits for it."""
        if self._writer is not None and self._writer.is_alive():
            return False

        def write() -> None:
            try:
                self.save_partial(build())
            except Exception as exc:  # noqa: BLE001 - crash safety must never crash the run
                print(f"eed: could not write {self.trials / 'partial.npz'}: {exc}", file=sys.stderr)

        self._writer = threading.Thread(target=write, name="eed-partial-writer", daemon=True)
        self._writer.start()
        return True

    def wait_writes(self) -> None:
        """Block until the background partial write (if any) has finished."""
        if self._writer is not None:
            self._writer.join()
            self._writer = None

    def save_trial(self, index: int, arrays: dict[str, np.ndarray], metrics: dict) -> Path:
        # a partial write still running would recreate partial.npz after the trial is saved (and a
        # resume would then take the finished trial in twice)
        self.wait_writes()
        path = self.trials / f"trial_{index:04d}.npz"
        _atomic_savez(path, arrays)
        partial = self.trials / "partial.npz"
        if partial.exists():
            partial.unlink()
        self.append_metrics({"trial": index, **metrics})
        return path

    def append_metrics(self, row: dict) -> None:
        with open(self.path / "metrics.jsonl", "a") as fh:
            fh.write(json.dumps(row) + "\n")
            fh.flush()
            os.fsync(fh.fileno())

    def save_models(self, models: dict[str, dict[str, np.ndarray]], trial: int | None = None) -> None:
        """``models = {"ds": arrays, "ss": arrays, ...}`` (each from the model's ``to_dict()``; other
        keys: a control source's own models), as the latest models and, with ``trial``, also as the
        models fitted after that trial."""
        self.models.mkdir(parents=True, exist_ok=True)
        for phase, arrays in models.items():
            _atomic_savez(self.models / f"{phase}.npz", arrays)
            if trial is not None:
                _atomic_savez(self.models / f"trial_{trial:04d}_{phase}.npz", arrays)

    def load_models(self, trial: int | None = None) -> dict[str, dict[str, np.ndarray]]:
        """The latest models, or those fitted after ``trial``: ``{key: arrays}``."""
        out = {}
        prefix = "" if trial is None else f"trial_{trial:04d}_"
        for f in sorted(self.models.glob(f"{prefix}*.npz")):
            key = f.stem[len(prefix):]
            if trial is None and key.startswith("trial_"):
                continue  # a per-trial file, not one of the latest models
            with np.load(f, allow_pickle=False) as data:
                out[key] = {k: data[k] for k in data.files}
        return out
