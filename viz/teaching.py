"""The live view as a teaching instrument: the learning panel (Fig. 7 growing, :mod:`viz.learning_panel`),
the control-space panel (u*, the box of Eq. 24-30 and the applied control, :mod:`viz.control_panel`)
and the gait on the walker (support leg and phase, swing reference Eq. 12-13, the plan of Eq. 1-2,
:mod:`viz.gait_view`), fed frame by frame by :class:`viz.app.ViewerApp`'s thread.

Rates: frames are pushed into numpy histories as they arrive (no message is sent); the control
plots are sent at the app's plot rate (:data:`viz.app.PLOT_HZ`), their notes at its text rate
(:data:`viz.app.TEXT_HZ`), the learning panel at :data:`LEARNING_HZ` (its points change once a
trial; only the trial in progress moves), and the gait with each scene update.
"""

from __future__ import annotations

from viz.control_panel import ControlHistory, ControlPanel
from viz.gait_view import GaitOverlay
from viz.learning_panel import LearningHistory, LearningPanel, run_outcomes
from viz.sources import ViewFrame

LEARNING_HZ = 2.0
"""Refreshes per second of the learning panel."""


class TeachingPanels:
    """The three views of issue 25 on one app: ``learning_gui`` and ``control_gui`` are the GUI
    containers (viser panels or tabs) they are added to."""

    def __init__(self, gui, scene, learning_gui, control_gui) -> None:
        self.learning = LearningHistory()
        self.controls = ControlHistory()
        with learning_gui:
            self.learning_panel = LearningPanel(gui, self.learning)
        with control_gui:
            self.control_panel = ControlPanel(gui, self.controls)
        self.gait = GaitOverlay(scene)
        self._last_learning = -float("inf")

    def use_source(self, source) -> None:
        """A new source: a replayed run's own outcomes preloaded into the learning panel, or an empty
        one for a live source."""
        outcomes = run_outcomes(source)
        if outcomes is None:
            self.learning.clear()
        else:
            self.learning.preload(outcomes)
        self.controls.clear()
        self.gait.clear()

    def push(self, frame: ViewFrame) -> None:
        self.learning.push(frame)
        self.controls.push(frame)

    def show(self, frame: ViewFrame) -> None:
        """With the scene's update of ``frame``'s pose."""
        self.gait.show(frame)

    def refresh(self, now: float, plots: bool = True, text: bool = True) -> None:
        """At the app's plot and text rates (``now``: ``time.monotonic()``): the control plots if
        ``plots``, their notes if ``text``; the learning panel at :data:`LEARNING_HZ`."""
        self.control_panel.refresh(plots=plots, notes=text)
        if now - self._last_learning >= 1.0 / LEARNING_HZ:
            self.learning_panel.refresh()
            self._last_learning = now

    def clear(self) -> None:
        """Reset / scrub: the windows start afresh; the run's learning history stays."""
        self.controls.clear()
        self.gait.clear()
