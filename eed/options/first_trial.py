"""Option L20: the first trial explores near u*, not over the whole box.

Before a phase has a model the paper's loop draws the control uniformly from the state-aware box
(interpretation L4). This option shrinks each draw toward u* by the factor ``w``:
``u = u* + w (u_drawn - u*)``, a uniform draw over ``[u* - w (u* - lo), u* + w (hi - u*)]``. With a
command latency, u* from the extrapolated frame walks where draws over the whole box fall within a
few metres, and a first trial that falls gives the models no walking data (deviations.md row L20).
"""

from __future__ import annotations

from eed.learning.controls import Choice
from eed.options import Wrapper


class ExploreNear(Wrapper):
    """The inner source's exploration draws, shrunk toward u* by ``width`` (0 < width <= 1)."""

    def __init__(self, inner, width: float):
        super().__init__(inner)
        self.width = float(width)

    def choose(self, s, ctx):
        c = self.inner.choose(s, ctx)
        if c.source != "explore":
            return c
        # Deviation: L20 (option): the first trial's draws shrunk toward u*
        return Choice(s.u_star + self.width * (c.u - s.u_star), c.source, c.lo, c.hi)
