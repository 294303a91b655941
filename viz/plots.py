"""Live energy-exchange plots (uPlot in viser): the energy-state of Eq. (18) against E* of Eq. (19),
and the pMPC's predicted energy beside the actual one, as in the paper's Fig. 6.

* Plot "energy exchange": ``E_g, E_R, sign(P_T_dot) E_T, E_S`` (Eq. 18), their sum ``1^T E`` and the
  target ``E* = m |g| L_stan + 0.5 m v_p**2`` (Eq. 19) that the immediate loss Eq. (21) compares it
  with, over a rolling window of the current trial.
* Plot "actual vs predicted" (Fig. 6): each entry of E as measured (solid) and as the pMPC's
  rollout predicted it ``lead`` steps earlier (dashed: mean; band: mean +- 2 standard deviations of
  Eq. 1's moment-matched Gaussian), along the rolling window.

Cost: :meth:`EnergyPlots.push` writes one row into numpy ring buffers (no allocation);
:meth:`EnergyPlots.refresh` builds the arrays and sends them (the app calls it at
:data:`viz.app.PLOT_HZ`).
``E_g`` (~50 J) sits on the left axis with the sum and E*; the small entries on the right axis.
"""

from __future__ import annotations

import numpy as np

from eed.observation import LEG_NAMES
from viz.sources import ENERGY_KEYS, ViewFrame
from viz.steps import SOURCES, trial_label

COLORS = {"E_g": "#1f77b4", "E_R": "#ff7f0e", "E_T_signed": "#2ca02c", "E_S": "#d62728",
          "sum": "#111111", "E_star": "#7f7f7f"}
BAND_FILL = {"E_g": "rgba(31,119,180,0.18)", "E_R": "rgba(255,127,14,0.18)",
             "E_T_signed": "rgba(44,160,44,0.18)", "E_S": "rgba(214,39,40,0.18)"}
LABELS = {"E_g": "E_g", "E_R": "E_R", "E_T_signed": "sign(P_T') E_T", "E_S": "E_S",
          "sum": "1^T E", "E_star": "E*"}
# E_g is an order of magnitude above the other entries: it gets the left axis ("y"), they the right.
SCALE = {"E_g": "y", "E_R": "y2", "E_T_signed": "y2", "E_S": "y2", "sum": "y", "E_star": "y"}


class RingBuffer:
    """A fixed-capacity FIFO of float rows in one preallocated numpy array."""

    def __init__(self, capacity: int, width: int = 1) -> None:
        if capacity < 1 or width < 1:
            raise ValueError(f"capacity and width must be >= 1, got {capacity}, {width}")
        self._data = np.full((capacity, width), np.nan)
        self._next = 0      # slot the next row goes into
        self._count = 0

    @property
    def capacity(self) -> int:
        return self._data.shape[0]

    def __len__(self) -> int:
        return self._count

    def push(self, row) -> None:
        self._data[self._next] = row
        self._next = (self._next + 1) % self.capacity
        self._count = min(self._count + 1, self.capacity)

    def clear(self) -> None:
        self._next = 0
        self._count = 0

    def view(self) -> np.ndarray:
        """The rows oldest first, (len, width); a new array."""
        if self._count < self.capacity:
            return self._data[: self._count].copy()
        return np.concatenate((self._data[self._next:], self._data[: self._next]))

    def last(self) -> np.ndarray:
        if not self._count:
            raise IndexError("empty RingBuffer")
        return self._data[self._next - 1].copy()


class EnergyHistory:
    """The plotted numbers, separate from viser so they can be tested: per step
    ``[t, E_g, E_R, E_T_signed, E_S, E_star, pred_mean(4), pred_std(4)]``, where ``pred_*`` is the
    prediction of *this* step: the frame's own ``E_pred_mean`` if it has one, else the rollout point
    of the frame ``lead`` steps earlier that lands on this step (NaN if none did).

    With the paper's ahead scheme (Sec. IV-C, H = 3) ``lead = 1`` is the predictive state
    ``x_hat_{t+1}`` of Eq. (1) that the pMPC plans from.
    """

    T, E, E_STAR, P_MEAN, P_STD = 0, slice(1, 5), 5, slice(6, 10), slice(10, 14)

    def __init__(self, window: int = 400, lead: int = 1) -> None:
        if lead < 1:
            raise ValueError(f"lead must be >= 1 step, got {lead}")
        self.rows = RingBuffer(window, 14)
        self.lead = lead
        self._recent: list[ViewFrame] = []  # the last `lead` frames, oldest first

    def clear(self) -> None:
        self.rows.clear()
        self._recent = []

    def push(self, frame: ViewFrame) -> None:
        """Add one step; a trial change or time going backwards starts a fresh window."""
        if self._recent and (frame.trial != self._recent[-1].trial or frame.t < self._recent[-1].t):
            self.clear()
        row = np.full(14, np.nan)
        row[self.T] = frame.t
        row[self.E] = frame.E
        row[self.E_STAR] = frame.E_star
        # Interpretation (V1): Fig. 6's "model-predicted trajectory" is drawn as the one-step-ahead
        # predicted mean along the actual trajectory (the ahead scheme's x_hat_{t+1}, H = 3), with a
        # +-2 sd band the paper does not draw.
        if frame.E_pred_mean is not None:  # the producer aligned it already
            row[self.P_MEAN] = frame.E_pred_mean
            row[self.P_STD] = frame.E_pred_std
        elif len(self._recent) == self.lead:
            old = self._recent[0]
            if (old.pred_mean is not None and len(old.pred_mean) >= self.lead
                    and abs(old.t + self.lead * old.pred_dt - frame.t) <= 0.5 * old.pred_dt):
                row[self.P_MEAN] = old.pred_mean[self.lead - 1]
                row[self.P_STD] = old.pred_std[self.lead - 1]
        self.rows.push(row)
        self._recent = (self._recent + [frame])[-self.lead:]

    def exchange_data(self) -> tuple[np.ndarray, ...]:
        """uPlot data of the "energy exchange" plot: ``(t, E_g, E_R, E_T_signed, E_S, sum, E*)``."""
        rows = self.rows.view()
        E = rows[:, self.E]
        return (rows[:, self.T], *E.T, E.sum(axis=1), rows[:, self.E_STAR])

    def prediction_data(self, last: int | None = None) -> tuple[np.ndarray, ...]:
        """uPlot data of the Fig. 6 plot over the steps that have a prediction: ``t`` then per
        entry of E: actual, predicted mean, mean + 2 std, mean - 2 std, over the ``last`` steps
        (all if None). (uPlot in viser draws
        nothing if any value is NaN, so steps without a prediction are left out, not blanked.)"""
        rows = self.rows.view()[-last:] if last else self.rows.view()
        rows = rows[np.isfinite(rows[:, self.P_MEAN]).all(axis=1)]
        mean, std = rows[:, self.P_MEAN], rows[:, self.P_STD]
        out = [rows[:, self.T]]
        for j in range(4):
            out += [rows[:, self.E][:, j], mean[:, j], mean[:, j] + 2 * std[:, j],
                    mean[:, j] - 2 * std[:, j]]
        return tuple(out)


def _scales_axes(x_label: str, left_label: str = "E_g, 1^T E, E* (J)"):
    from viser import uplot

    scales = {"x": uplot.Scale(time=False, auto=True), "y": uplot.Scale(auto=True),
              "y2": uplot.Scale(auto=True)}
    axes = (uplot.Axis(label=x_label), uplot.Axis(scale="y", label=left_label),
            uplot.Axis(scale="y2", side=1, label="E_R, E_T, E_S (J)", grid={"show": False}))
    return scales, axes


class EnergyPlots:
    """The two uPlot plots, added to the current viser GUI container (e.g. inside a panel's tab)."""

    def __init__(self, gui, window: int = 400, height: int = 250, lead: int = 1,
                 prediction_window: int = 100) -> None:
        from viser import uplot

        self.history = EnergyHistory(window, lead)
        self.prediction_window = prediction_window
        scales, axes = _scales_axes("t in trial (s)")
        ex_keys = (*ENERGY_KEYS, "sum", "E_star")
        ex_series = (uplot.Series(label="t"),) + tuple(
            uplot.Series(label=LABELS[k], stroke=COLORS[k], width=2 if k == "sum" else 1.5,
                         scale=SCALE[k], **({"dash": (6, 4)} if k == "E_star" else {}))
            for k in ex_keys)
        # viser's uPlot never draws again once given empty data (measured: viser 1.1.1), so the plots
        # start hidden with a placeholder point and only ever receive windows of >= 2 points.
        placeholder = tuple(np.zeros(1) for _ in range(1 + len(ex_keys)))
        self.exchange = gui.add_uplot(data=placeholder, series=ex_series, visible=False,
                                      title="Energy exchange (Eq. 18) vs E* (Eq. 19)",
                                      scales=scales, axes=axes, height=height, aspect=1.6)
        pr_series = [uplot.Series(label="t")]
        bands = []
        for j, k in enumerate(ENERGY_KEYS):
            base = 1 + 4 * j
            pr_series += [
                uplot.Series(label=f"{LABELS[k]}", stroke=COLORS[k], width=1.5, scale=SCALE[k]),
                uplot.Series(label=f"{LABELS[k]} pred", stroke=COLORS[k], width=1.5,
                             dash=(5, 4), scale=SCALE[k]),
                uplot.Series(label=f"+2sd", stroke=BAND_FILL[k], width=0.5, scale=SCALE[k],
                             show=True),
                uplot.Series(label=f"-2sd", stroke=BAND_FILL[k], width=0.5, scale=SCALE[k]),
            ]
            bands.append(uplot.Band(series=(base + 2, base + 3), fill=BAND_FILL[k]))
        scales, axes = _scales_axes("t in trial (s)", "E_g (J)")
        placeholder = tuple(np.zeros(1) for _ in range(len(pr_series)))
        self.prediction = gui.add_uplot(data=placeholder, series=tuple(pr_series), visible=False,
                                        bands=tuple(bands), title=f"Actual vs predicted {lead} step ahead, +-2 sd (Fig. 6)",
                                        scales=scales, axes=axes, height=height, aspect=1.6,
                                        legend=uplot.Legend(show=False))
        self.note = gui.add_markdown("*waiting for frames*")
        self.refreshes = 0

    def push(self, frame: ViewFrame) -> None:
        self.history.push(frame)

    def clear(self) -> None:
        self.history.clear()

    def refresh(self) -> None:
        """Send the current window to the browser (one message per plot); windows of fewer than
        2 points are not sent (the plot keeps its last picture)."""
        exchange = self.history.exchange_data()
        if len(exchange[0]) >= 2:
            self.exchange.data = exchange
            self.exchange.visible = True
        prediction = self.history.prediction_data(self.prediction_window)
        if len(prediction[0]) >= 2:
            self.prediction.data = prediction
            self.prediction.visible = True
        note = ("" if self.prediction.visible else
                "*no pMPC predictions from this source yet (Fig. 6 plot hidden)*")
        if not self.exchange.visible:
            note = "*waiting for frames*"
        if self.note.content != note:
            self.note.content = note
        self.refreshes += 1

    @staticmethod
    def status_markdown(frame: ViewFrame | None, extra: str = "") -> str:
        if frame is None:
            return "**waiting for frames** " + extra
        E = frame.E
        support = "" if frame.support is None else f" on the {LEG_NAMES[frame.support]} leg"
        source = "" if frame.source is None else f" &nbsp; u from **{SOURCES[frame.source]}**"
        return (f"**{frame.phase}**{support} &nbsp; **{trial_label(frame)}** &nbsp; "
                f"t {frame.t:6.2f} s{source}  \n"
                f"distance **{frame.distance:.3f} m** &nbsp; samples **{frame.samples_s:.1f} s**  \n"
                f"1^T E = {E.sum():.2f} J &nbsp; E* = {frame.E_star:.2f} J  \n{extra}")


class SteadyRange:
    """A y range for a uPlot scale that is set by hand, because viser's uPlot cannot range a scale
    whose data hold NaN (a gap): it draws the axis without a tick and no point (seen in headless
    chromium). The range follows the finite data with ``pad`` (a fraction) on a ``step`` grid and
    moves only when the data leave it or fill less than ``1 / slack`` of it: each move rebuilds the
    plot in the page, so it should be rare."""

    def __init__(self, step: float, pad: float = 0.1, slack: float = 4.0,
                 floor: tuple[float, float] | None = None) -> None:
        self.step, self.pad, self.slack, self.floor = step, pad, slack, floor
        self.range: tuple[float, float] | None = None

    def update(self, *columns) -> bool:
        """Fit the range to the finite values of ``columns``; True if it changed."""
        values = np.concatenate([np.ravel(c) for c in columns]) if columns else np.zeros(0)
        values = values[np.isfinite(values)]
        if self.floor is not None:
            values = np.concatenate([values, self.floor])
        if not len(values):
            return False
        lo, hi = float(values.min()), float(values.max())
        if self.range is not None:
            a, b = self.range
            inside = a <= lo and hi <= b
            if inside and (hi - lo) * self.slack >= (b - a):
                return False
        span = max(hi - lo, self.step)
        a = self.step * np.floor((lo - self.pad * span) / self.step)
        b = self.step * np.ceil((hi + self.pad * span) / self.step)
        self.range = (float(a), float(b))
        return True
