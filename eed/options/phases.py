"""Option L8: plan in one phase only, and apply u* (Eq. 26 / 27-28) in the other.

The paper plans in both phases (Sec. III-D). ``plan_phases="ds"`` plans only the DS kick and leaves SS
to u*; ``"ss"`` the other way round (deviations.md row L8).
"""

from __future__ import annotations

from eed.learning.controls import theoretical
from eed.options import Wrapper


class PlannedPhases(Wrapper):
    """The inner source in ``phases``; u* and no plan in the other phase."""

    def __init__(self, inner, phases: tuple[str, ...]):
        super().__init__(inner)
        self.phases = tuple(phases)

    def choose(self, s, ctx):
        return self.inner.choose(s, ctx) if s.phase in self.phases else theoretical(s)

    def plans(self, s) -> bool:
        return s.phase in self.phases and self.inner.plans(s)
