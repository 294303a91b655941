"""The control-space panel: per control, over the last seconds of the trial, the theoretical control
u*, the bounds of the control space the method searched, and the control applied, coloured by where
it came from (the pMPC's plan, u* itself, or an exploration draw); and how often it sat on a bound.

* DS (Eq. 20): ``phi_sup_dot``, with u* of Eq. (25)-(26) (the kick that supplies the missing energy);
* SS (Eq. 22): ``phi_swg_dot`` and ``psi_swg_dot``, with u* of Eq. (27)-(28) (the step towards the
  swing reference of Eq. 12-13).

The bounds are the ones the applied control was clipped into, as the learning loop logs them
(:mod:`viz.steps`): for "ours" the state-aware box ``[u* - delta, u* + delta]`` of Eq. (24), (29),
(30); for standard pMPC the actuators' full range; for No pMPC ``lo = hi = u*`` (no box: u* is
applied). So each method is shown in its own control space.

:class:`ControlHistory` (no viser) holds the rows; :class:`ControlPanel` draws one uPlot per control.
Every series is drawn as points (a DS control has no value on SS steps, and a source none on the
others' steps: NaN there): a step is one column of dots -- bounds (grey), u* (black), applied
(coloured). NaN breaks uPlot's own ranging, so each plot's y range is set here
(:class:`viz.plots.SteadyRange`).

The x axis is the time before the latest step, on a range pinned to ``[-window, 0]``: viser's uPlot
component (1.1.1) keeps an auto x scale where it was *relative to the data's extent* across data
pushes, re-read from the chart after each push; when a push lands before the chart has applied the
previous one (a busy page, or a chart rebuilt for a new y range) it reads a stale or empty scale and
from then on shows a window beside the data (a plot that stays blank while its note updates). A
pinned x range (``auto: false``) is applied once per chart and never re-read.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from viz.plots import RingBuffer, SteadyRange
from viz.sources import DT, ViewFrame
from viz.steps import SOURCES


@dataclass(frozen=True)
class Control:
    """One control of Eq. (20) / (22): its phase, its index in the record's (2,) vectors."""

    key: str
    phase: str
    index: int
    label: str
    equation: str


CONTROLS = (
    Control("phi_sup_dot", "DS", 0, "DS: phi_sup_dot (rad/s)", "u* Eq. 25-26"),
    Control("phi_swg_dot", "SS", 0, "SS: phi_swg_dot (rad/s)", "u* Eq. 27"),
    Control("psi_swg_dot", "SS", 1, "SS: psi_swg_dot (rad/s)", "u* Eq. 28"),
)
SOURCE_COLORS = {"plan": "#1f77b4", "u*": "#111111", "explore": "#ff7f0e"}
BOUND_COLOR = "#9a9a9a"
ON_BOUND_TOL = 1e-4
"""rad/s: an applied control this close to a bound counts as on it (the logged control is the
commanded one mapped back to task space, equal to the clipped value up to round-off)."""


def on_bound(u, lo, hi, tol: float = ON_BOUND_TOL) -> np.ndarray:
    """Steps whose applied control ``u`` sits on ``lo`` or ``hi`` of a box wider than ``tol``."""
    u, lo, hi = (np.asarray(v, dtype=float) for v in (u, lo, hi))
    wide = (hi - lo) > tol
    return wide & ((np.abs(u - lo) <= tol) | (np.abs(u - hi) <= tol))


class ControlHistory:
    """Rows ``[t, phase (0 DS / 1 SS), source, u(2), u*(2), lo(2), hi(2)]`` of the current trial's
    last ``window`` steps, and per control the run's count of steps and of steps on a bound."""

    T, PHASE, SOURCE, U, U_STAR, LO, HI = 0, 1, 2, slice(3, 5), slice(5, 7), slice(7, 9), slice(9, 11)
    WIDTH = 11

    def __init__(self, window: int = 160) -> None:
        self.rows = RingBuffer(window, self.WIDTH)
        self.totals = {c.key: [0, 0] for c in CONTROLS}  # steps with a box, of them on a bound
        self.has_box = False
        self.has_u = False
        self._last: tuple[int, float] | None = None
        self.version = 0

    def clear(self) -> None:
        self.rows.clear()
        self._last = None
        self.version += 1

    def push(self, frame: ViewFrame) -> None:
        """Add one step; a trial change or time going backwards starts a fresh window."""
        if self._last is not None and (frame.trial != self._last[0] or frame.t < self._last[1]):
            self.rows.clear()
        self._last = (frame.trial, frame.t)
        row = np.full(self.WIDTH, np.nan)
        row[self.T] = frame.t
        row[self.PHASE] = 0.0 if frame.phase == "DS" else 1.0
        if frame.source is not None:
            row[self.SOURCE] = frame.source
        for sl, value in ((self.U, frame.u), (self.U_STAR, frame.u_star), (self.LO, frame.box_lo),
                          (self.HI, frame.box_hi)):
            if value is not None:
                row[sl] = value
        if frame.phase == "DS":
            row[self.U.start + 1] = np.nan  # the record pads the single DS control
        self.has_u |= frame.u is not None
        self.has_box |= frame.box_lo is not None and frame.box_hi is not None
        for c in CONTROLS:
            if c.phase == frame.phase:
                u, lo, hi = (row[s.start + c.index] for s in (self.U, self.LO, self.HI))
                if np.isfinite(u) and np.isfinite(lo) and np.isfinite(hi):
                    self.totals[c.key][0] += 1
                    self.totals[c.key][1] += int(on_bound(u, lo, hi))
        self.rows.push(row)
        self.version += 1

    def control_data(self, control: Control) -> tuple[np.ndarray, ...]:
        """uPlot data of one control: ``(t, lo, hi, u*, u from the plan, u = u*, u explored)``,
        NaN on steps of the other phase (or of another source)."""
        rows = self.rows.view()
        mine = rows[:, self.PHASE] == (0.0 if control.phase == "DS" else 1.0)
        i = control.index

        def col(sl, mask=mine):
            return np.where(mask, rows[:, sl.start + i], np.nan)

        source = rows[:, self.SOURCE]
        applied = [col(self.U, mine & (source == k)) for k in range(len(SOURCES))]
        if not np.isfinite(source).any():  # a log without sources: every applied control as "plan"
            applied[0] = col(self.U)
        return (rows[:, self.T], col(self.LO), col(self.HI), col(self.U_STAR), *applied)

    def window_stats(self, control: Control) -> dict:
        """In the window: steps of this control, fraction on a bound, median box width (rad/s),
        fraction from each source."""
        _, lo, hi, _, *applied = self.control_data(control)
        u = np.full(len(lo), np.nan)
        for a in applied:  # one source per step: the applied control, whichever it was
            u = np.where(np.isfinite(a), a, u)
        ok = np.isfinite(u) & np.isfinite(lo) & np.isfinite(hi)
        n = int(np.count_nonzero(np.isfinite(u)))
        out = {"steps": n, "on_bound": None, "box_width": None,
               "sources": {s: (int(np.count_nonzero(np.isfinite(a))) / n if n else 0.0)
                           for s, a in zip(SOURCES, applied)}}
        if np.any(ok):
            out["on_bound"] = float(np.mean(on_bound(u[ok], lo[ok], hi[ok])))
            out["box_width"] = float(np.median(hi[ok] - lo[ok]))
        return out

    def run_fraction(self, control: Control) -> float | None:
        steps, bound = self.totals[control.key]
        return bound / steps if steps else None


def stats_markdown(history: ControlHistory, control: Control) -> str:
    """One line under a control's plot: steps on a bound (window, run), box width, sources."""
    s = history.window_stats(control)
    if not s["steps"]:
        return f"*{control.key}: no {control.phase} step in the window*"
    srcs = ", ".join(f"{name} {100 * f:.0f} %" for name, f in s["sources"].items() if f > 0)
    if s["box_width"] is None:
        return f"{control.key}: {srcs}; *box bounds not in this log*"
    run = history.run_fraction(control)
    if s["box_width"] <= ON_BOUND_TOL:
        box = "no box: u = u* (No pMPC)"
    else:
        box = (f"on a bound **{100 * s['on_bound']:.0f} %** (run {100 * run:.0f} %), "
               f"box width {s['box_width']:.2f}")
    return f"{control.key}: {box}; {srcs}"


def relative_window(data: tuple[np.ndarray, ...], window_s: float) -> tuple[np.ndarray, ...]:
    """``data`` (``t`` first) with ``t`` made the time before the last step, s, and cut to the steps
    of the last ``window_s`` s (the plot's pinned x range ``[-window_s, 0]``)."""
    t = data[0]
    if not len(t):
        return data
    x = t - t[-1]
    keep = x >= -window_s - 1e-9
    return (x[keep], *(col[keep] for col in data[1:]))


class ControlPanel:
    """Three point plots (one per control) and a line of numbers under each, added to the current
    viser GUI container; :meth:`refresh` sends the window (the app calls it at its plot rate,
    :data:`viz.app.PLOT_HZ`, the notes at its text rate)."""

    def __init__(self, gui, history: ControlHistory, height: int = 130, dt: float = DT) -> None:
        from viser import uplot

        self.history = history
        self.window_s = history.rows.capacity * dt
        """s: the x range of every plot, ``[-window_s, 0]`` before the latest step."""
        no_line = "rgba(0,0,0,0)"

        def dots(label, color, size):
            return uplot.Series(label=label, stroke=no_line, width=0,
                                points={"show": True, "size": size, "stroke": color, "fill": color})

        series = (uplot.Series(label="t"), dots("lo", BOUND_COLOR, 3), dots("hi", BOUND_COLOR, 3),
                  dots("u*", "#111111", 3),
                  *(dots(f"u ({name})", SOURCE_COLORS[name], 6) for name in SOURCES))
        self.legend = gui.add_markdown(
            "dots per step: <span style='color:#1f77b4'>&#9679; plan</span> "
            "<span style='color:#111'>&#9679; u*</span> "
            "<span style='color:#ff7f0e'>&#9679; explore</span> = control applied; "
            "small black = u*, grey = bounds of the control space (ours: u* +- delta, Eq. 24-30)")
        self.plots, self.notes = {}, {}
        self.ranges = {c.key: SteadyRange(step=0.5) for c in CONTROLS}
        placeholder = tuple(np.zeros(1) for _ in series)
        for c in CONTROLS:
            self.ranges[c.key].update(np.array([-1.0, 1.0]))
            self.plots[c.key] = gui.add_uplot(
                data=placeholder, series=series, visible=False, height=height, aspect=2.4,
                title=f"{c.label}, {c.equation}", scales=self._scales(c),
                axes=(uplot.Axis(label="s before the latest step"), uplot.Axis(label="rad/s")),
                legend=uplot.Legend(show=False))
            self.notes[c.key] = gui.add_markdown(f"*{c.key}: waiting for steps*")
        self._drawn_version = self._noted_version = -1
        self.refreshes = 0

    def _scales(self, control: Control) -> dict:
        from viser import uplot

        return {"x": uplot.Scale(time=False, auto=False, range=(-self.window_s, 0.0)),
                "y": uplot.Scale(auto=False, range=self.ranges[control.key].range)}

    def refresh(self, plots: bool = True, notes: bool = True) -> None:
        """Send each plot's window (if ``plots``) and the line under it (if ``notes``), each only
        if a step came since it was last sent."""
        version = self.history.version
        if plots and version != self._drawn_version:
            for c in CONTROLS:
                data = relative_window(self.history.control_data(c), self.window_s)
                values = np.stack(data[1:]) if len(data[0]) else np.zeros((0, 0))
                if len(data[0]) >= 2 and np.isfinite(values).sum() >= 2:
                    if self.ranges[c.key].update(values):
                        self.plots[c.key].scales = self._scales(c)
                    self.plots[c.key].data = data
                    self.plots[c.key].visible = True
            self._drawn_version = version  # only once every plot of it is sent (readers wait on it)
            self.refreshes += 1
        if notes and version != self._noted_version:
            self._noted_version = version
            for c in CONTROLS:
                note = (stats_markdown(self.history, c) if self.history.has_u
                        else f"*{c.key}: the applied control is not in this log*")
                if self.notes[c.key].content != note:
                    self.notes[c.key].content = note
