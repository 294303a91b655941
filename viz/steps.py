"""The teaching keys of a learning-loop step record: what the viewer needs, beyond the energy of
Eq. (18)-(19), to show the control space (Eq. 24-30), the swing reference (Eq. 12-14) and the pMPC's
plan (Eq. 1-2, Sec. III-D).

One table for the three places the keys arrive from: a live step record (``on_step(record)``), the
``log_<key>`` arrays of an ``eed learn`` trial file, and the ``eed-replay-1`` trial files
(:mod:`viz.sources`). Any key may be absent (older logs): its :class:`viz.sources.ViewFrame` field
is then None and the panel that draws it says so.

=============== ============ =========================================================================
key             shape        meaning
=============== ============ =========================================================================
``support``     () int       support leg: 0 left, 1 right
``source``      () int       where the applied control came from: 0 the plan, 1 u*, 2 exploration
``evaluation``  () bool      an evaluation trial (final models, no learning)
``u``           (2,)         applied task-space control, rad/s: DS ``[phi_sup_dot, pad]`` (Eq. 20),
                             SS ``[phi_swg_dot, psi_swg_dot]`` (Eq. 22)
``u_star``      (2,)         theoretical control u*: Eq. (25)-(26) in DS, (27)-(28) in SS; NaN-padded
``box_lo/hi``   (2,)         bounds the applied control was clipped into: the state-aware box
                             ``[u* - delta, u* + delta]`` (Eq. 24, 29-30), the actuator range
                             (standard pMPC) or ``lo = hi = u*`` (No pMPC); NaN-padded
``swing_ref``   (2,)         SS: the swing leg's reference ``(phi*_swg, psi*^w_swg)`` (Eq. 12-13); NaN
                             in DS
``plan_means``  (H+1, D)     predicted state means of the plan behind this step's control: row 0
                             this step's predicted state, rows 1..H the next H steps; NaN if none
``plan_vars``   (H+1, D)     their variances (covariance diagonals)
=============== ============ =========================================================================
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

from eed.learning.controls import SOURCES  # noqa: F401  (the record's source codes, by index)

SCALAR_KEYS: dict[str, type] = {"support": int, "source": int, "evaluation": bool}
VECTOR_KEYS = ("u", "u_star", "box_lo", "box_hi", "swing_ref")
"""(2,) per step; NaN entries are part of the value (a DS step has one control)."""
MATRIX_KEYS = ("plan_means", "plan_vars")
"""(H+1, D) per step; all NaN means "no plan", and becomes None."""
STEP_KEYS = (*SCALAR_KEYS, *VECTOR_KEYS, *MATRIX_KEYS)
EVALUATION_FROM = 10_000
"""Trial numbers from which a record *without* the ``evaluation`` key is taken for an evaluation
trial (``eed.learning.mbrl.Learner.evaluate``'s ``seed_offset``); records with the key use it."""
MISSING = -1
"""What an integer key holds in a stacked replay array on a step that lacked it."""


def _scalar(kind: type, value):
    if value is None:
        return None
    value = np.asarray(value).reshape(())
    if kind is bool:
        return bool(value) if value.dtype == bool else (None if int(value) == MISSING else bool(value))
    return None if int(value) == MISSING else int(value)


def step_fields(get: Callable[[str], object]) -> dict:
    """The :class:`viz.sources.ViewFrame` keyword arguments of the teaching keys, read with
    ``get(key)`` (None where absent): ``record.get`` for a live record, a row getter for a log."""
    out: dict = {}
    for key, kind in SCALAR_KEYS.items():
        value = _scalar(kind, get(key))
        if value is not None:
            out[key] = value
    for key in VECTOR_KEYS:
        value = get(key)
        if value is not None:
            arr = np.asarray(value, dtype=float).reshape(-1)
            if arr.size and np.isfinite(arr).any():
                out[key] = np.pad(arr[:2], (0, max(0, 2 - arr.size)), constant_values=np.nan)
    for key in MATRIX_KEYS:
        value = get(key)
        if value is not None:
            arr = np.asarray(value, dtype=float)
            if arr.ndim == 2 and np.isfinite(arr).any():
                out[key] = arr
    return out


def record_fields(record: Mapping) -> dict:
    """:func:`step_fields` of a live step record (a dict)."""
    return step_fields(record.get)


def row_fields(arrays: Mapping[str, np.ndarray], i: int) -> dict:
    """:func:`step_fields` of step ``i`` of per-step arrays ``{key: (N, ...)}``."""
    return step_fields(lambda key: arrays[key][i] if key in arrays else None)


def step_arrays(arrays: Mapping[str, np.ndarray], n: int, where="") -> dict[str, np.ndarray]:
    """The teaching keys among per-step ``arrays`` (a trial file's), each checked to have ``n``
    rows (ValueError naming ``where`` if not)."""
    out = {}
    for key in STEP_KEYS:
        if key in arrays:
            arr = np.asarray(arrays[key])
            if arr.ndim == 0 or len(arr) != n:
                raise ValueError(f"{where}: {key} has shape {arr.shape}, the trial has {n} steps")
            out[key] = arr
    return out


def stack_fields(frames) -> dict[str, np.ndarray]:
    """Per-step arrays of the teaching keys of ``frames`` (ViewFrames) for a replay file: a key is
    written if any frame has it; steps without it get NaN (arrays) or :data:`MISSING` (integers)."""
    out: dict[str, np.ndarray] = {}
    for key in STEP_KEYS:
        values = [getattr(f, key) for f in frames]
        present = [v for v in values if v is not None]
        if not present:
            continue
        if key in SCALAR_KEYS:
            out[key] = np.array([MISSING if v is None else int(v) for v in values], dtype=np.int64)
        else:
            shape = np.shape(present[0])
            if any(np.shape(v) != shape for v in present):  # the plan's length changed: pad
                shape = tuple(max(s) for s in zip(*(np.shape(v) for v in present)))
            stacked = np.full((len(values), *shape), np.nan)
            for i, v in enumerate(values):
                if v is not None:
                    stacked[(i, *(slice(0, s) for s in np.shape(v)))] = v
            out[key] = stacked
    return out


def is_evaluation(frame) -> bool:
    """The frame's ``evaluation`` key; without one (older logs), ``trial >= EVALUATION_FROM``."""
    return bool(frame.evaluation) if frame.evaluation is not None else frame.trial >= EVALUATION_FROM


def trial_label(frame) -> str:
    """"evaluation" or "trial N": what the page calls the frame's trial (never "trial 10000")."""
    return "evaluation" if is_evaluation(frame) else f"trial {frame.trial}"
