"""Transition samples of the MBRL loop (Sec. II-A, III-D): one buffer per phase.

A sample is ``(x_t, u_t, x_{t+1})`` with ``x_{t+1}`` built with the *same* leg roles as ``x_t``
(the support leg of step t), so that the role swap at DS -> SS does not appear to the model as a
jump of the state. The DS and SS models are "independently trained with samples collected in that
phase" (Sec. IV-B): a sample belongs to the phase of step t. Samples whose step ended in a phase
switch are flagged (``crossed``) so that experiments can include or exclude them.

With the command in flight as a model input (deviation L21, ``Dataset(D, in_flight=True)``) a
sample's control is ``[u_{t-1}, u_t]``: the command acting over the first d ms of the period and the
new one, each in the phase's task-space controls; the buffers are then 2 and 4 controls wide.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class PhaseBuffer:
    """Growing arrays of one phase's transitions."""

    D: int
    U: int
    X: list = field(default_factory=list)
    Uc: list = field(default_factory=list)
    X_next: list = field(default_factory=list)
    crossed: list = field(default_factory=list)
    trial: list = field(default_factory=list)

    def add(self, x, u, x_next, crossed: bool, trial: int) -> None:
        x, u, x_next = (np.asarray(a, dtype=float) for a in (x, u, x_next))
        if x.shape != (self.D,) or x_next.shape != (self.D,) or u.shape != (self.U,):
            raise ValueError(f"sample shapes {x.shape}, {u.shape}, {x_next.shape} do not match "
                             f"D = {self.D}, U = {self.U}")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u)) and np.all(np.isfinite(x_next))):
            raise ValueError("a transition sample holds a NaN or infinite value")
        self.X.append(x)
        self.Uc.append(u)
        self.X_next.append(x_next)
        self.crossed.append(bool(crossed))
        self.trial.append(int(trial))

    def __len__(self) -> int:
        return len(self.X)

    def arrays(self, include_crossed: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(X (N, D), U (N, U), X_next (N, D))``, optionally without the phase-crossing samples."""
        if not self.X:
            return np.zeros((0, self.D)), np.zeros((0, self.U)), np.zeros((0, self.D))
        keep = np.ones(len(self.X), bool) if include_crossed else ~np.array(self.crossed)
        X, U, Xn = np.array(self.X), np.array(self.Uc), np.array(self.X_next)
        return X[keep], U[keep], Xn[keep]

    def to_arrays(self, prefix: str) -> dict[str, np.ndarray]:
        X, U, Xn = self.arrays()
        return {f"{prefix}_X": X, f"{prefix}_U": U, f"{prefix}_Xn": Xn,
                f"{prefix}_crossed": np.array(self.crossed, bool).reshape(-1),
                f"{prefix}_trial": np.array(self.trial, int).reshape(-1)}

    def extend_from(self, data, prefix: str) -> None:
        for x, u, xn, c, t in zip(data[f"{prefix}_X"], data[f"{prefix}_U"], data[f"{prefix}_Xn"],
                                  data[f"{prefix}_crossed"], data[f"{prefix}_trial"]):
            self.add(x, u, xn, bool(c), int(t))


@dataclass
class Dataset:
    """All samples so far: a DS buffer (U = 1, Eq. 20) and an SS buffer (U = 2, Eq. 22)."""

    D: int
    ds: PhaseBuffer = None  # type: ignore[assignment]
    ss: PhaseBuffer = None  # type: ignore[assignment]
    in_flight: bool = False
    """A sample's control is ``[u_{t-1}, u_t]`` (deviation L21)."""

    def __post_init__(self) -> None:
        k = 2 if self.in_flight else 1
        self.ds = self.ds or PhaseBuffer(self.D, k)
        self.ss = self.ss or PhaseBuffer(self.D, 2 * k)

    def ends(self) -> tuple[int, int]:
        """The buffers' lengths (DS, SS): where the samples added next will start."""
        return len(self.ds), len(self.ss)

    def part(self, starts: tuple[int, int], ends: tuple[int, int] | None = None) -> "Dataset":
        """The samples from ``starts`` to ``ends`` (default: the end) of each buffer, as a new Dataset."""
        out = Dataset(self.D, in_flight=self.in_flight)
        for buf, src, n0, n1 in ((out.ds, self.ds, starts[0], (ends or self.ends())[0]),
                                 (out.ss, self.ss, starts[1], (ends or self.ends())[1])):
            for i in range(n0, n1):
                buf.add(src.X[i], src.Uc[i], src.X_next[i], src.crossed[i], src.trial[i])
        return out

    def buffer(self, phase: str) -> PhaseBuffer:
        if phase == "DS":
            return self.ds
        if phase == "SS":
            return self.ss
        raise ValueError(f"phase must be 'DS' or 'SS', got {phase!r}")

    def __len__(self) -> int:
        return len(self.ds) + len(self.ss)
