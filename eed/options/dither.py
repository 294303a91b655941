"""Option L11: dither the learning trials' controls, so that u is not a function of x in the data.

In a learning trial, a control that did not come from the first trial's exploration gets
``U(-sigma delta, +sigma delta)`` per dimension, clipped into its box; evaluation trials never
dither (deviations.md row L11).
"""

from __future__ import annotations

import numpy as np

from eed.learning.controls import Choice
from eed.options import Wrapper


class Dither(Wrapper):
    """The inner source's control plus a uniform dither of half-width ``sigma`` delta."""

    def __init__(self, inner, sigma: float):
        super().__init__(inner)
        self.sigma = float(sigma)

    def choose(self, s, ctx):
        c = self.inner.choose(s, ctx)
        if not ctx.explore or c.source == "explore":
            return c
        half = self.sigma * ctx.delta
        u = np.clip(c.u + ctx.rng.uniform(-half, half, size=c.u.shape), c.lo, c.hi)
        return Choice(u, c.source, c.lo, c.hi)
