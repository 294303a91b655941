"""Command latency of the control loop: the command computed from frame t acts from t + d.

The replica steps one control period (N physics steps of h) per command. With a latency of
``n_d = d / h`` physics steps, the command issued at the start of period t takes over at physics step
``t N + n_d``; until then the commands issued before it go on acting. For ``d < T`` that is: the
previous command for the first d ms of each period, then the new one. For ``d >= T`` the commands
queue. ``d = T`` is the paper's ahead scheme read literally: "the first control ... will be applied to
the system at time step t+1" (Sec. III-D).
"""

from __future__ import annotations

from collections import deque

import numpy as np


class CommandLatency:
    """The commands in flight, and what acts over each part of the next period."""

    def __init__(self, n_latency: int, n_period: int):
        if n_latency < 0 or n_period < 1:
            raise ValueError(f"need n_latency >= 0 and n_period >= 1, got {n_latency}, {n_period}")
        self.n_latency, self.n_period = int(n_latency), int(n_period)
        self.reset()

    def reset(self, acting=None) -> None:
        """No command in flight; ``acting`` (default zeros) acts until the first one arrives."""
        self.acting = np.zeros(4) if acting is None else np.array(acting, dtype=float)
        self._queue: deque[tuple[int, np.ndarray]] = deque()
        self._k = 0

    def segments(self, u) -> list[tuple[int, np.ndarray]]:
        """Issue ``u`` now, at the start of a period: ``[(physics steps, command acting), ...]`` over
        the period, in order (their steps add up to one period)."""
        self._queue.append((self._k + self.n_latency, np.array(u, dtype=float)))
        end, out = self._k + self.n_period, []
        while self._k < end:
            while self._queue and self._queue[0][0] <= self._k:
                self.acting = self._queue.popleft()[1]
            until = min(end, self._queue[0][0]) if self._queue else end
            out.append((until - self._k, self.acting))
            self._k = until
        return out
