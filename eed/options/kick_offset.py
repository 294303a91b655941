"""Ablation L16: "No pMPC" with a fixed DS kick offset, ``u* + c_k delta``, nothing learned.

The kick is clipped into the state-aware box, widened to ``u* +- |c_k| delta`` when ``|c_k| > 1``
(intersected with the actuator range); SS applies u*. It asks whether a learned kick does more
than a fixed bias (deviations.md row L16).
"""

from __future__ import annotations

import numpy as np

from eed.gait.phases import DS
from eed.learning.controls import Choice
from eed.options import Wrapper


class KickOffset(Wrapper):
    """u* + c_k delta as the DS kick; the inner source ("No pMPC") elsewhere."""

    def __init__(self, inner, c: float):
        super().__init__(inner)
        self.c = float(c)

    def choose(self, s, ctx):
        if s.phase != DS:
            return self.inner.choose(s, ctx)
        lo, hi = s.lo, s.hi
        if abs(self.c) > 1.0:
            wide = ctx.box(s, abs(self.c))
            lo, hi = wide.lo[0], wide.hi[0]
        return Choice(np.clip(s.u_star + self.c * ctx.delta, lo, hi), "u*", lo, hi)
