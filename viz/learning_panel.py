"""The learning panel: the paper's Fig. 7 growing live -- the distance each trial walked against the
training samples collected so far, with its successes (a 20 m walk, Sec. III-D) and the evaluation
walk(s) with the final models, labelled "evaluation", never by their trial number.

* :class:`LearningHistory` (no viser) keeps one :class:`TrialOutcome` per trial. Live, it is built
  from the step frames (a trial's outcome is its last step seen: distance walked and samples so far);
  for a replay it is preloaded from the run's own records (:func:`run_outcomes`: ``metrics.jsonl``
  and ``summary.json`` of an ``eed learn`` run, or the frames of an ``eed-replay-1`` run), and the
  trial being played is marked.
* :class:`LearningPanel` draws it with uPlot: one point per learning trial, success marks, the
  evaluation walk(s), the target distance as a dashed line, and the trial in progress.

uPlot in viser takes one x array for all series; a series is left out at a row by NaN. NaN breaks
uPlot's own ranging, so the distance axis is ranged here (:class:`viz.plots.SteadyRange`, from
0 m to past the target line); with a set range the NaN rows are simply not drawn.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from viz.plots import SteadyRange
from viz.sources import ViewFrame
from viz.steps import EVALUATION_FROM, is_evaluation

TARGET_DISTANCE = 20.0
"""m: a trial succeeds when it walks this far (Sec. III-D; ``eed.learning.config.LearnConfig``)."""
@dataclass(frozen=True)
class TrialOutcome:
    """One trial's point of Fig. 7."""

    trial: int
    samples_s: float
    """Training samples collected by the end of the trial, s (the x of Fig. 7)."""
    distance: float
    """Distance walked, m."""
    success: bool
    evaluation: bool
    finished: bool = True


class LearningHistory:
    """Per-trial outcomes of a run, oldest first (see module doc)."""

    def __init__(self, target_distance: float = TARGET_DISTANCE) -> None:
        self.target_distance = float(target_distance)
        self._outcomes: dict[tuple[bool, int], TrialOutcome] = {}
        self._current: tuple[bool, int] | None = None
        self.preloaded = False
        self.version = 0
        """Counts changes (the panel redraws when it moves)."""

    def clear(self) -> None:
        self._outcomes.clear()
        self._current = None
        self.preloaded = False
        self.version += 1

    def preload(self, outcomes: list[TrialOutcome]) -> None:
        """A replay's outcomes, all known in advance; frames then only move the current marker."""
        self.clear()
        for o in outcomes:
            self._outcomes[(o.evaluation, o.trial)] = o
        self.preloaded = True

    def push(self, frame: ViewFrame) -> None:
        key = (is_evaluation(frame), frame.trial)
        if self.preloaded:
            if key != self._current:
                self._current = key
                self.version += 1
            return
        if self._current is not None and key != self._current and self._current in self._outcomes:
            self._outcomes[self._current] = replace(self._outcomes[self._current], finished=True)
        self._current = key
        self._outcomes[key] = TrialOutcome(
            trial=frame.trial, samples_s=float(frame.samples_s), distance=float(frame.distance),
            success=frame.distance >= self.target_distance, evaluation=key[0], finished=False)
        self.version += 1

    @property
    def outcomes(self) -> list[TrialOutcome]:
        """Learning trials in trial order, then the evaluation trials."""
        return [self._outcomes[k] for k in sorted(self._outcomes)]

    @property
    def current(self) -> TrialOutcome | None:
        return self._outcomes.get(self._current) if self._current is not None else None

    def plot_data(self) -> tuple[np.ndarray, ...]:
        """uPlot data ``(samples_s, learning trials, successes, evaluation, current, target)``,
        ordered by samples (NaN where a row is not of that series)."""
        rows = self.outcomes
        if not rows:
            return tuple(np.zeros(0) for _ in range(6))
        order = sorted(range(len(rows)), key=lambda i: (rows[i].samples_s, rows[i].evaluation,
                                                         rows[i].trial))
        rows = [rows[i] for i in order]
        x = np.array([r.samples_s for r in rows])
        d = np.array([r.distance for r in rows])
        learning = np.array([not r.evaluation for r in rows])
        success = np.array([r.success for r in rows])
        evaluation = ~learning
        current = np.array([self._current == (r.evaluation, r.trial) for r in rows])

        def only(mask):
            return np.where(mask, d, np.nan)

        return (x, only(learning), only(learning & success), only(evaluation), only(current),
                np.full(len(rows), self.target_distance))

    def summary_markdown(self) -> str:
        rows = self.outcomes
        learning = [r for r in rows if not r.evaluation]
        evals = [r for r in rows if r.evaluation]
        if not rows:
            return "*no trial yet*"
        done = [r for r in learning if r.finished]
        parts = [f"**{len(done)}** learning trial(s) done"
                 + (f", **{sum(r.success for r in done)}** reached {self.target_distance:g} m" if done else "")
                 + (f"; best {max(r.distance for r in done):.2f} m" if done else "")]
        if learning:
            parts.append(f"samples **{max(r.samples_s for r in learning):.1f} s**")
        for r in evals:
            state = ("reached the target" if r.success else ("walking" if not r.finished else "stopped"))
            parts.append(f"**evaluation walk**: {r.distance:.2f} m ({state}) after "
                         f"{r.samples_s:.1f} s of samples")
        cur = self.current
        if cur is not None and not cur.finished and not cur.evaluation and not self.preloaded:
            parts.append(f"trial {cur.trial} walking: {cur.distance:.2f} m")
        if self.preloaded and cur is not None:
            parts.append(f"replaying {'the evaluation walk' if cur.evaluation else f'trial {cur.trial}'}")
        return "  \n".join(parts)


def run_outcomes(source) -> list[TrialOutcome] | None:
    """The outcomes of a replayed run (:class:`viz.sources.ReplaySource`): an ``eed learn`` run's
    ``metrics.jsonl`` (one row per trial with that trial's samples: summed here into the samples
    collected by its end) and its ``summary.json`` evaluation (whose log is not kept), else one per
    replayed trial from its frames; None if the source is not a replay."""
    trials = getattr(source, "trials", None)
    run_dir = getattr(source, "run_dir", None)
    if trials is None or run_dir is None:
        return None
    metrics = Path(run_dir) / "metrics.jsonl"
    if metrics.exists():
        rows = [json.loads(line) for line in metrics.read_text().splitlines() if line.strip()]
        ends = np.cumsum([float(r["samples_s"]) for r in rows])  # each row: its own trial's samples
        out = [TrialOutcome(trial=int(r.get("trial", i)), samples_s=float(end),
                            distance=float(r["distance_m"]), success=bool(r["success"]),
                            evaluation=False) for i, (r, end) in enumerate(zip(rows, ends))]
        summary = Path(run_dir) / "summary.json"
        if summary.exists():
            s = json.loads(summary.read_text())
            ev = s.get("evaluation") or {}
            if "distance_m" in ev:
                out.append(TrialOutcome(trial=EVALUATION_FROM, samples_s=float(s["samples_s"]),
                                        distance=float(ev["distance_m"]),
                                        success=bool(ev.get("success")), evaluation=True))
        return out
    history = LearningHistory()
    for k, trial in enumerate(trials):
        if len(trial):
            history.push(trial.frame(len(trial) - 1))
    return [replace(o, finished=True) for o in history.outcomes]


class LearningPanel:
    """The Fig. 7 plot and its summary line, added to the current viser GUI container."""

    COLORS = {"trial": "#1f77b4", "success": "#2ca02c", "evaluation": "#d62728",
              "current": "#ff7f0e", "target": "#7f7f7f"}

    def __init__(self, gui, history: LearningHistory, height: int = 180) -> None:
        from viser import uplot

        self.history = history
        c = self.COLORS
        no_line = "rgba(0,0,0,0)"

        def dots(label, color, size, fill=None):
            return uplot.Series(label=label, stroke=no_line, width=0, scale="y",
                                points={"show": True, "size": size, "stroke": color,
                                        "fill": fill or color, "width": 1.5})

        series = (uplot.Series(label="samples (s)"),
                  dots("trial", c["trial"], 6),
                  dots("20 m walk", c["success"], 11, "rgba(0,0,0,0)"),
                  dots("evaluation", c["evaluation"], 10),
                  dots("now", c["current"], 14, "rgba(0,0,0,0)"),
                  uplot.Series(label=f"{history.target_distance:g} m", stroke=c["target"], width=1.5,
                               dash=(6, 4), scale="y"))
        self.y_range = SteadyRange(step=5.0, pad=0.05, slack=1e9,
                                   floor=(0.0, 1.15 * history.target_distance))
        self.y_range.update()
        scales = self._scales()
        axes = (uplot.Axis(label="training samples (s)"), uplot.Axis(scale="y", label="distance (m)"))
        placeholder = tuple(np.zeros(1) for _ in series)
        self.plot = gui.add_uplot(data=placeholder, series=series, visible=False, scales=scales,
                                  axes=axes, height=height, aspect=1.6,
                                  title="Learning: distance per trial vs samples (Fig. 7)")
        self.note = gui.add_markdown("*no trial yet*")
        self._drawn_version = -1
        self.refreshes = 0

    def _scales(self) -> dict:
        from viser import uplot

        return {"x": uplot.Scale(time=False, auto=True),
                "y": uplot.Scale(auto=False, range=self.y_range.range)}

    def refresh(self) -> None:
        """Send the outcomes if they changed since the last refresh (>= 1 point: uPlot is given
        the target line's two ends around a single trial)."""
        version = self.history.version
        if version == self._drawn_version:
            return
        data = self.history.plot_data()
        if len(data[0]) == 1:  # one trial: uPlot needs >= 2 x values; repeat it at x = 0
            data = tuple(np.r_[np.nan if i not in (0, 5) else (0.0 if i == 0 else col[0]), col]
                         for i, col in enumerate(data))
        if len(data[0]) >= 2:
            if self.y_range.update(data[1], data[3]):
                self.plot.scales = self._scales()
            self.plot.data = data
            self.plot.visible = True
        note = self.history.summary_markdown()
        if self.note.content != note:
            self.note.content = note
        self._drawn_version = version  # only once it is sent (readers wait on it)
        self.refreshes += 1

