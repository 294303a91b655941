"""``eed reproduce value``: does learning add value? Issue 5's paired test, not a figure of the paper.

For each harder condition the issue names (v_p = 0.7 m/s, 0-15 mm terrain, springs damped 3x less),
three methods learn from scratch with the same seeds: "No pMPC" (u* of Eq. 26-28 applied, Sec. V-A2),
ours (energy state, state-aware control space, Sec. III-D) and ours with the fixed-lengthscale fit
(deviation L7). Each attempt's final models then walk ``VALUE_TRIALS`` evaluation trials whose starts
are drawn from the attempt's seed, so the three methods of one seed walk from the same starts.

The measure is the per-seed success rate over those walks; the value of learning in a condition is the
mean over seeds of (ours - No pMPC), with a 95 % bootstrap interval over seeds (paired: the seeds are
resampled together). The issue's target: at least +30 percentage points in at least one condition.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from eed.reproduce import experiments as ex
from eed.reproduce import figures, tables

BOOTSTRAP = 4000
"""Bootstrap resamples of the seeds for the interval of the paired difference."""


def seed_rates(rows: list[dict], variant: str) -> dict[int, float]:
    """``{seed: success rate over its evaluation walks}`` of one variant (attempts with evaluations)."""
    return {r["seed"]: r["value_success_rate"] for r in rows
            if r["variant"] == variant and r.get("value_success_rate") is not None}


def paired_difference(a: dict[int, float], b: dict[int, float], seed: int = 0) -> tuple[float, float, float, int]:
    """Mean over the seeds both hold of ``a - b`` and its 95 % bootstrap interval: (mean, lo, hi, n)."""
    seeds = sorted(set(a) & set(b))
    if not seeds:
        return float("nan"), float("nan"), float("nan"), 0
    d = np.array([a[s] - b[s] for s in seeds])
    rng = np.random.default_rng(seed)
    boot = d[rng.integers(0, len(d), size=(BOOTSTRAP, len(d)))].mean(axis=1)
    return float(d.mean()), float(np.percentile(boot, 2.5)), float(np.percentile(boot, 97.5)), len(seeds)


def objective_stats(run_dirs: list[str]) -> dict:
    """How well the steps achieved what the losses ask (Eq. 21 in DS, Eq. 23 in SS), over every
    learning trial's steps that were planned or applied u* (not the first trial's exploration):
    RMS of phi_swg - phi* and psi^w_swg - S_psi (deg) in SS (as Fig. 8's tracking errors), and mean
    |E_sum - E*| (J) in DS. If a planner tracks no better than u*, its model does not help it reach
    its own objective."""
    from eed.learning.rundir import RunDir
    from eed.states import STATE_FORMULATIONS

    swing, e_E = [[], [], []], []
    for rd in run_dirs:
        layout = STATE_FORMULATIONS[RunDir(rd).config().state]
        idx = [layout.index(n) for n in ("psi_sup", "theta_T", "phi_swg", "psi_swg")]
        for f in sorted((Path(rd) / "trials").glob("trial_*.npz")):
            with np.load(f) as z:
                x, phase, source, E, E_star = (z[k] for k in ("log_x", "log_phase", "log_source", "log_E",
                                                             "log_E_star"))
            keep = source != 2  # 0 plan, 1 u*, 2 explore
            ss, ds = keep & (phase == 1), keep & (phase == 0)
            psi_sup, theta_T, phi_swg, psi_swg = (x[ss, i] for i in idx)
            for acc, v in zip(swing, (psi_sup + theta_T, phi_swg, psi_swg + theta_T)):
                acc.append(v)
            e_E.append(np.abs(E[ds].sum(axis=1) - E_star[ds]))
    cat = tuple(np.concatenate(a) if a else np.zeros(0) for a in swing)
    track = figures.tracking_errors({"all": cat})["all"]
    dE = np.concatenate(e_E) if e_E else np.zeros(0)
    return {"ss_steps": track["steps"], "rms_phi_deg": track.get("rms_phi_deg", float("nan")),
            "rms_psi_deg": track.get("rms_psi_deg", float("nan")), "ds_steps": int(dE.size),
            "mean_abs_dE_J": float(dE.mean()) if dE.size else float("nan")}


def _successes(result: dict) -> list[bool]:
    """The per-walk outcomes of an evaluation result (``evaluate_models`` gives the rate for n > 1)."""
    n = len(result["distances_m"])
    k = round(result["success_rate"] * n)
    return [True] * k + [False] * (n - k)


def value_figure(args, exp, atts, done, checkpoints, evals, out: Path, command: str) -> dict:
    """Rows (one per attempt: from its run directory, or kept from the earlier ``value.csv`` when the
    run directory is gone), the paired table per condition, the PNG and the markdown."""
    rows = []
    present = {(a.variant, a.seed) for a in atts if Path(a.run_dir, "metrics.jsonl").exists()}
    for a in atts:
        if not Path(a.run_dir, "metrics.jsonl").exists():
            continue
        r = figures.attempt_row(a, checkpoints, evals)
        r["row_source"] = "run_dir"
        e, closing = evals.get((a.run_dir, "value")), ex.read_summary(a.run_dir)
        if e is not None and closing is not None:
            ev = closing["evaluation"]
            walks = [bool(ev["success"])] + _successes(e)
            r.update(value_success_rate=float(np.mean(walks)), value_walks=len(walks),
                     value_distances_m=[ev["distance_m"]] + list(e["distances_m"]))
        rows.append(r)
    kept = figures.recorded_rows(out / "value.csv", exp, present)
    rows += kept
    tables.write_csv(out / "value.csv", rows)
    learners = [m for m, _, _ in ex.VALUE_METHODS if m != "nopmpc"]
    header = ["Condition"] + [label for _, label, _ in ex.VALUE_METHODS] + [
        f"{m} - No pMPC (pp, 95 % CI)" for m in learners]
    body, summary = [], {}
    for cond, clabel, _ in ex.VALUE_CONDITIONS:
        rates = {m: seed_rates(rows, f"{m}-{cond}") for m, _, _ in ex.VALUE_METHODS}
        cells = []
        for m, _, _ in ex.VALUE_METHODS:
            rs = rates[m]
            walks = [r for r in rows if r["variant"] == f"{m}-{cond}" and r.get("value_walks")]
            k = sum(round(r["value_success_rate"] * r["value_walks"]) for r in walks)
            n = sum(r["value_walks"] for r in walks)
            cells.append(f"{tables.rate_text(k, n)} ({len(rs)} seeds)" if rs else "-")
        diffs = {}
        for m in learners:
            mean, lo, hi, n = paired_difference(rates[m], rates["nopmpc"])
            diffs[m] = {"mean_pp": 100 * mean, "lo_pp": 100 * lo, "hi_pp": 100 * hi, "seeds": n}
            cells.append("-" if n == 0 else f"{100 * mean:+.0f} [{100 * lo:+.0f}, {100 * hi:+.0f}] (n = {n})")
        body.append([clabel] + cells)
        summary[cond] = {"rates": {m: rates[m] for m in rates}, "differences": diffs}
    obj_rows = []
    for cond, clabel, _ in ex.VALUE_CONDITIONS:
        for m, mlabel, _ in ex.VALUE_METHODS:
            dirs = [a.run_dir for a in done if a.variant == f"{m}-{cond}"]
            if dirs:
                o = objective_stats(dirs)
                summary[cond].setdefault("objective", {})[m] = o
                obj_rows.append([clabel, mlabel, len(dirs), o["ss_steps"], f"{o['rms_phi_deg']:.2f}",
                                 f"{o['rms_psi_deg']:.2f}", o["ds_steps"], f"{o['mean_abs_dE_J']:.3f}"])
    curve_rows = _curve_rows(rows, checkpoints, atts[0].config.samples_s)
    walked = sum(1 for r in rows if r.get("value_walks"))  # every attempt in the table, kept rows too
    _plot(out / "value.png", summary, f"{exp.title} ({walked} attempts, "
          f"{atts[0].config.samples_s:g} s of samples, {ex.VALUE_TRIALS} evaluation walks each)")
    text = (f"### {exp.title}\n\nSuccess of the evaluation walks (final models, {ex.VALUE_TRIALS} walks per "
            "attempt from starts drawn from its seed), and the mean over seeds of the per-seed difference "
            "with a paired 95 % bootstrap interval. Issue 5's target: ours >= +30 pp over No pMPC in at "
            "least one condition.\n\n" + tables.markdown_table(header, body)
            + "\nWhat the steps achieved of the losses' objectives (every learning trial's planned or u* "
            "steps, not the first trial's exploration; smaller is better): the swing leg's tracking of "
            "the references in SS (Eq. 23) and the energy error in DS (Eq. 21).\n\n"
            + tables.markdown_table(["Condition", "Method", "attempts", "SS steps", "RMS phi_swg - phi* (deg)",
                                     "RMS psi^w_swg - S_psi (deg)", "DS steps", "mean abs(E_sum - E*) (J)"],
                                    obj_rows)
            + (("\nLearning curves (`--checkpoints`): the success of one evaluation walk (trial 10 000's "
                "start) with the models saved after the trial in which the samples first reached each "
                "duration (interpretation P1), over the seeds evaluated.\n\n"
                + tables.markdown_table(["Condition", "Method"] + [f"{d:g} s" for d in checkpoints], curve_rows))
               if curve_rows else "")
            + (f"\n{len(kept)} of the {len(rows)} attempts' rows were kept from the earlier `value.csv` (their "
               "run directories are not here; the objective table covers only the run directories "
               "present).\n" if kept else "")
            + f"\n{tables.provenance(command)}.\n")
    (out / "value.md").write_text(text)
    return {"markdown": text, "files": [str(out / "value.png"), str(out / "value.csv"), str(out / "value.md")],
            "rows": rows, "summary": summary}


def _curve_rows(rows: list[dict], checkpoints: list[float], budget: float) -> list[list[str]]:
    """Per condition and method with evaluated earlier checkpoints: ``k/n`` seeds walking at each."""
    early = [d for d in checkpoints if d < budget]
    out = []
    for cond, clabel, _ in ex.VALUE_CONDITIONS:
        for m, mlabel, _ in ex.VALUE_METHODS:
            mine = [r for r in rows if r["variant"] == f"{m}-{cond}"]
            if not any(r.get(f"source_at_{d:g}s") == "eval" for r in mine for d in early):
                continue
            cells = []
            for d in checkpoints:
                got = [r.get(f"success_at_{d:g}s") for r in mine
                       if r.get(f"source_at_{d:g}s") == "eval" or (d >= budget and r.get("eval_success") is not None)]
                got = [bool(g) for g in got if g is not None]
                cells.append(tables.rate_text(sum(got), len(got)) if got else "-")
            out.append([clabel, mlabel] + cells)
    return out


def _plot(path: Path, summary: dict, title: str) -> None:
    """One panel per condition with data: each method's mean success over its seeds (bar) with a 95 %
    bootstrap interval over the seeds, every seed's rate (dots), No pMPC's mean (dashed) and issue
    5's target, No pMPC + 30 points (dotted)."""
    plt = figures._plt()
    panels = []
    for cond, clabel, _ in ex.VALUE_CONDITIONS:
        rates = summary[cond]["rates"]
        shown = [(i, m) for i, (m, _, _) in enumerate(ex.VALUE_METHODS) if rates[m]]
        if shown:
            panels.append((cond, clabel, shown))
    if not panels:
        return
    palette = [plt.cm.tab20(k) for k in range(20) if k not in (14, 15)]   # tab20 without its greys
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 1.1 + 0.32 * sum(len(p[2]) + 2 for p in panels)),
                             sharex=True, squeeze=False,
                             gridspec_kw={"height_ratios": [len(p[2]) + 1 for p in panels]})
    for ax, (cond, clabel, shown) in zip(axes[:, 0], panels):
        rates = summary[cond]["rates"]
        for y, (i, m) in enumerate(shown):
            v = rates[m]
            mean, lo, hi, n = paired_difference(v, dict.fromkeys(v, 0.0))
            color = "0.45" if m == "nopmpc" else palette[i % len(palette)]   # a method's colour in every panel
            ax.barh(y, 100 * mean, 0.6, color=color, alpha=0.7)
            ax.errorbar(100 * mean, y, xerr=[[100 * (mean - lo)], [100 * (hi - mean)]], fmt="none",
                        ecolor="k", capsize=2, lw=0.8)
            jitter = np.linspace(-0.2, 0.2, len(v)) if len(v) > 1 else np.zeros(1)
            ax.plot(100 * np.array(list(v.values())), y + jitter, "o", ms=2, color=color, alpha=0.7)
        base = rates["nopmpc"]
        if base:
            b = 100 * float(np.mean(list(base.values())))
            ax.axvline(b, color="0.3", ls="--", lw=0.8)
            if b + 30 <= 100:
                ax.axvline(b + 30, color="C3", ls=":", lw=1.0)
        ax.set_yticks(range(len(shown)), [f"{m} (n = {len(rates[m])})" for _, m in shown], fontsize=7)
        ax.invert_yaxis()
        ax.set_title(clabel, fontsize=8, loc="left")
        ax.set_xlim(-3, 103)
    axes[-1, 0].set_xlabel("success rate of the evaluation walks (%): mean over seeds, 95 % interval, "
                           "seeds as dots\ndashed: No pMPC's mean; dotted: No pMPC + 30 points "
                           "(issue 5's target)", fontsize=8)
    figures._save(fig, path, title)
