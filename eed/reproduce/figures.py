"""Figures 5-10 of Sec. V-A from the attempts' run directories: analysis (per-attempt rows, success
rates) and the PNGs (matplotlib, Agg).

* Figs. 5, 7, 9, 10: success rate of each variant at the sample durations of the experiment, where the
  success of an attempt at ``d`` is that of a walk of the target distance (20 / 10 / 30 m) with the
  models after ``d`` s of samples (see :mod:`eed.reproduce.experiments`).
* Fig. 6: the energy state E = [E_g, E_R, E_T, E_S] (Eq. 18) measured during a successful learning
  trial against the model's one-step predicted mean and standard deviation (Eq. 1), as logged by the
  agent (``log_E``, ``log_pred_E_mean``, ``log_pred_E_std``).
* Fig. 8: the swing leg's (phi_swg, psi^w_swg = psi_swg + theta_T, Eq. 33) against the support leg's
  world orientation psi^w_sup in SS, early (cumulative samples <= 30 s) and late (>= 240 s), against
  the references S_L (as phi*, Eq. 12, 14) and S_psi (Eq. 13) of :func:`eed.gait.reference.swing_reference`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from eed.reproduce import experiments as ex
from eed.reproduce import tables
from eed.params import RobotParams


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path: Path, title: str) -> None:
    plt = _plt()
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --- success vs samples (Figs. 5, 7, 9, 10) ---------------------------------------------------------


def trial_outcome_after(metrics: list[dict], d: float) -> bool | None:
    """Did the first learning trial that starts at or after ``d`` s of samples reach the target?
    (None: there is no such trial, or the sample budget / a crash cut it short.)"""
    k = ex.checkpoint_trial(metrics, d)
    if k is None or k + 1 >= len(metrics):
        return None
    row = metrics[k + 1]
    if row.get("reason") in ("budget", "interrupted"):
        return None
    return bool(row.get("success"))


def attempt_row(attempt: ex.Attempt, checkpoints: list[float], evals: dict) -> dict:
    """One CSV row: the attempt, its trials and its success at each checkpoint.
    ``evals[(run_dir, d)]`` holds the evaluation outcome dicts computed for it."""
    metrics = ex.read_metrics(attempt.run_dir)
    summary = ex.read_summary(attempt.run_dir)
    cum = ex.cumulative_samples(metrics)
    first = next((c for c, m in zip(cum, metrics) if m.get("success")), None)
    row = {"experiment": attempt.experiment, "variant": attempt.variant, "seed": attempt.seed,
           "finished": summary is not None, "samples_s": cum[-1] if cum else 0.0,
           "wall_s": summary.get("wall_s") if summary else None, "trials": len(metrics),
           "trials_reached_target": sum(bool(m.get("success")) for m in metrics),
           "first_target_cum_samples_s": first,
           "trial_distances_m": [m.get("distance_m") for m in metrics],
           "trial_cum_samples_s": [round(c, 3) for c in cum]}
    if summary:
        ev = summary["evaluation"]
        row.update(eval_success=bool(ev["success"]), eval_distance_m=ev["distance_m"], eval_reason=ev["reason"])
    for d in checkpoints:
        key = f"{d:g}"
        e = evals.get((attempt.run_dir, d))
        k = ex.checkpoint_trial(metrics, d)
        if e is not None:
            row[f"success_at_{key}s"], row[f"source_at_{key}s"] = bool(e["success"]), "eval"
        elif k is not None and ex.has_trial_models(attempt.run_dir, k):
            # its models exist but were not evaluated (--analyse-only): not measured, not mixed in
            row[f"success_at_{key}s"], row[f"source_at_{key}s"] = None, ""
        else:
            t = trial_outcome_after(metrics, d) if summary else None
            row[f"success_at_{key}s"], row[f"source_at_{key}s"] = t, ("trial" if t is not None else "")
    return row


def recorded_rows(path: Path, exp, present: set[tuple[str, int]], planned: set[tuple[str, int]] | None = None,
                  budget: float | None = None) -> list[dict]:
    """The rows of an earlier CSV of the experiment at ``path`` whose attempts have no run directory here.

    Run directories are not committed (hundreds of MB), so the figure's CSV is the record of the
    attempts measured before: a re-analysis keeps the rows of this experiment's variants it cannot
    recompute, marked ``row_source = <the CSV's name>`` (or the source an earlier analysis recorded,
    unless that was its run directory), and recomputes those whose run directory
    exists (``present``). ``planned`` (``(variant, seed)`` pairs) keeps only the attempts of this
    sweep, and ``budget`` only the finished rows measured with that sample duration (a run ends within
    a control step of its budget: 480.025 s counts as 480 s; a 120 s CSV is never mixed into a 480 s
    figure)."""
    if not path.exists():
        return []
    names = {v.name for v in exp.variants}
    return [{**r, "row_source": path.name if r.get("row_source") in (None, "run_dir") else r["row_source"]}
            for r in tables.read_csv(path)
            if r.get("experiment") == exp.name and r.get("variant") in names
            and (r["variant"], r["seed"]) not in present
            and (planned is None or (r["variant"], r["seed"]) in planned)
            and (budget is None or (r.get("finished") is True and isinstance(r.get("samples_s"), (int, float))
                                    and abs(r["samples_s"] - budget) <= 0.5))]


def success_rates(rows: list[dict], variants, checkpoints: list[float]) -> dict:
    """``{variant: {d: (successes, n, sources)}}`` over the rows that have a value at d."""
    out = {}
    for v in variants:
        out[v.name] = {}
        for d in checkpoints:
            key = f"{d:g}"
            vals = [(r[f"success_at_{key}s"], r[f"source_at_{key}s"]) for r in rows
                    if r["variant"] == v.name and r.get(f"success_at_{key}s") is not None]
            out[v.name][d] = (sum(bool(s) for s, _ in vals), len(vals), sorted({src for _, src in vals}))
    return out


def plot_success(path: Path, title: str, variants, checkpoints: list[float], rates: dict,
                 rows: list[dict]) -> None:
    """Left: success rate per variant at each sample duration (bars, k/n above); right: every learning
    trial's walked distance against the cumulative samples at its end."""
    plt = _plt()
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.2))
    width = 0.8 / max(len(variants), 1)
    x = np.arange(len(checkpoints))
    for i, v in enumerate(variants):
        k_n = [rates[v.name][d] for d in checkpoints]
        vals = [100.0 * k / n if n else 0.0 for k, n, _ in k_n]
        bars = a.bar(x + (i - (len(variants) - 1) / 2) * width, vals, width, label=v.label)
        for bar, (k, n, src) in zip(bars, k_n):
            a.text(bar.get_x() + bar.get_width() / 2, bar.get_height() + 1,
                   f"{k}/{n}" + ("" if src == ["eval"] or not src else "*"), ha="center", fontsize=7)
    a.set_xticks(x, [f"{d:g}" for d in checkpoints])
    a.set_xlabel("sample duration (s)")
    a.set_ylabel("success rate (%)")
    a.set_ylim(0, 110)
    a.set_title("success (k/n; * = from learning trials)", fontsize=9)
    a.legend(fontsize=7)
    for i, v in enumerate(variants):
        first = True
        for r in rows:
            if r["variant"] != v.name:
                continue
            b.plot(r["trial_cum_samples_s"], r["trial_distances_m"], "o", ms=3, ls="none",
                   color=f"C{i}", alpha=0.7, label=v.label if first else None)
            first = False
    b.set_xlabel("cumulative samples at the end of the trial (s)")
    b.set_ylabel("distance walked in the trial (m)")
    b.legend(fontsize=7)
    _save(fig, path, title)


# --- Fig. 6 ---------------------------------------------------------------------------------------------

ENERGY_NAMES = ("E_g", "E_R", "E_T", "E_S")


def pick_walk(run_dirs: list[str]) -> tuple[str, int, bool] | None:
    """A learning trial for Fig. 6: the first trial that reached the target with planned steps, in the
    given runs (else the trial with the most planned steps). Returns (run_dir, trial, reached)."""
    best = None
    for rd in run_dirs:
        for k, m in enumerate(ex.read_metrics(rd)):
            f = Path(rd) / "trials" / f"trial_{k:04d}.npz"
            if not f.exists():
                continue
            with np.load(f) as z:
                if "log_pred_E_mean" not in z:
                    continue
                planned = int(np.sum(np.all(np.isfinite(z["log_pred_E_mean"]), axis=1)))
            if m.get("success") and planned > 0:
                return rd, k, True
            if planned > 0 and (best is None or planned > best[0]):
                best = (planned, rd, k)
    return (best[1], best[2], False) if best else None


def energy_walk(run_dir: str, trial: int) -> dict:
    """Arrays of Fig. 6 from one trial log, and the one-step prediction statistics per energy."""
    with np.load(Path(run_dir) / "trials" / f"trial_{trial:04d}.npz") as z:
        t, E = z["log_t"], z["log_E"]
        mu, sd, phase = z["log_pred_E_mean"], z["log_pred_E_std"], z["log_phase"]
    # Interpretation P3: the one-step prediction of this step's energies, made one step earlier
    ok = np.all(np.isfinite(mu), axis=1)
    stats = []
    for i, name in enumerate(ENERGY_NAMES):
        err = mu[ok, i] - E[ok, i]
        stats.append({"energy": name, "steps": int(ok.sum()), "rmse_J": float(np.sqrt(np.mean(err ** 2))),
                      "mean_abs_J": float(np.mean(np.abs(E[ok, i]))),
                      "mean_pred_std_J": float(np.mean(sd[ok, i])),
                      "within_2sd": float(np.mean(np.abs(err) <= 2 * sd[ok, i] + 1e-12))})
    tot_err = mu[ok].sum(1) - E[ok].sum(1)
    stats.append({"energy": "sum", "steps": int(ok.sum()), "rmse_J": float(np.sqrt(np.mean(tot_err ** 2))),
                  "mean_abs_J": float(np.mean(np.abs(E[ok].sum(1)))), "mean_pred_std_J": float("nan"),
                  "within_2sd": float("nan")})
    return {"t": t, "E": E, "mu": mu, "sd": sd, "phase": phase, "ok": ok, "stats": stats}


def plot_energy(path: Path, walk: dict, title: str, window_s: float = 4.0) -> None:
    """A ``window_s`` window from the middle of the walk (a few steps, as in the paper's Fig. 6)."""
    plt = _plt()
    fig, axes = plt.subplots(5, 1, figsize=(10, 9), sharex=True)
    t = walk["t"]
    t0 = max(float(t[0]), 0.5 * (float(t[0]) + float(t[-1])) - 0.5 * window_s)
    sel = (t >= t0) & (t <= t0 + window_s)
    t, E, mu, sd, ok = t[sel], walk["E"][sel], walk["mu"][sel], walk["sd"][sel], walk["ok"][sel]
    phase = walk["phase"][sel]
    title = f"{title}; {t0:.1f}-{t0 + window_s:.1f} s shown"
    for i, ax in enumerate(axes[:4]):
        ax.plot(t, E[:, i], "k-", lw=1, label="actual")
        m = np.where(ok, mu[:, i], np.nan)
        s = np.where(ok, sd[:, i], np.nan)
        ax.plot(t, m, "C1-", lw=0.8, label="predicted mean")
        ax.fill_between(t, m - 2 * s, m + 2 * s, color="C1", alpha=0.25, lw=0, label="±2 sd")
        ax.set_ylabel(f"{ENERGY_NAMES[i]} (J)")
    axes[-1].plot(t, E.sum(1), "k-", lw=1, label="actual")
    axes[-1].plot(t, np.where(ok, mu.sum(1), np.nan), "C1-", lw=0.8, label="predicted mean")
    axes[-1].set_ylabel("sum (J)")
    for ax in axes:
        ds = phase == 0
        ax.fill_between(t, 0, 1, where=ds, transform=ax.get_xaxis_transform(), color="0.85", lw=0)
    axes[0].legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("time (s); grey = DS")
    _save(fig, path, title)


# --- Fig. 8 ---------------------------------------------------------------------------------------------


def swing_samples(run_dirs: list[str], early_s: float, late_s: float) -> dict:
    """SS steps of every trial, split by the cumulative sample time of the step (<= early_s, >= late_s).
    Returns ``{"early"|"late": (psi_sup_w, phi_swg, psi_swg_w)}`` arrays in radians."""
    from eed.learning.rundir import RunDir
    from eed.states import STATE_FORMULATIONS

    out = {"early": [[], [], []], "late": [[], [], []]}
    for rd in run_dirs:
        layout = STATE_FORMULATIONS[RunDir(rd).config().state]
        idx = [layout.index(n) for n in ("psi_sup", "theta_T", "phi_swg", "psi_swg")]
        offset = 0.0
        for k, _ in enumerate(ex.read_metrics(rd)):
            f = Path(rd) / "trials" / f"trial_{k:04d}.npz"
            if not f.exists():
                break
            with np.load(f) as z:
                x, phase = z["log_x"], z["log_phase"]
            # Interpretation P2: each step is early / late by the cumulative sample time at that step
            cum = offset + np.arange(1, len(phase) + 1) * RobotParams().dt
            offset = cum[-1] if len(cum) else offset
            ss = phase == 1
            psi_sup, theta_T, phi_swg, psi_swg = (x[:, i] for i in idx)
            for name, sel in (("early", ss & (cum <= early_s)), ("late", ss & (cum >= late_s))):
                out[name][0].append(psi_sup[sel] + theta_T[sel])
                out[name][1].append(phi_swg[sel])
                out[name][2].append(psi_swg[sel] + theta_T[sel])
    return {k: tuple(np.concatenate(a) if a else np.zeros(0) for a in v) for k, v in out.items()}


def tracking_errors(samples: dict) -> dict:
    """RMS of (phi_swg - phi*) and (psi^w_swg - S_psi) in degrees, per stage, and the spread of the
    trajectories (std of the error)."""
    from eed.gait.reference import swing_reference

    out = {}
    for stage, (psi_w, phi, psi_swg_w) in samples.items():
        if psi_w.size == 0:
            out[stage] = {"steps": 0}
            continue
        ref = swing_reference(psi_w)
        e_phi, e_psi = np.degrees(phi - ref.phi), np.degrees(psi_swg_w - ref.psi_w)
        out[stage] = {"steps": int(psi_w.size), "rms_phi_deg": float(np.sqrt(np.mean(e_phi ** 2))),
                      "rms_psi_deg": float(np.sqrt(np.mean(e_psi ** 2))),
                      "std_phi_deg": float(np.std(e_phi)), "std_psi_deg": float(np.std(e_psi))}
    return out


def plot_swing(path: Path, samples: dict, early_s: float, late_s: float, title: str) -> None:
    from eed.gait.reference import swing_reference
    from eed.params import GaitParams

    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    half = 0.5 * GaitParams().theta_stride
    grid = np.linspace(-half, half, 200)
    ref = swing_reference(grid)
    for ax, (j, name, r) in zip(axes, ((1, "phi_swg (deg)", ref.phi), (2, "psi^w_swg (deg)", ref.psi_w))):
        for stage, color, lab in (("early", "C3", f"early (<= {early_s:g} s)"), ("late", "C0", f"late (>= {late_s:g} s)")):
            s = samples[stage]
            if s[0].size:
                ax.plot(np.degrees(s[0]), np.degrees(s[j]), ".", ms=1.5, color=color, alpha=0.4, label=lab)
        ax.plot(np.degrees(grid), np.degrees(r), "k--", lw=1.5, label="reference")
        ax.set_xlabel("psi^w_sup (deg)")
        ax.set_ylabel(name)
        # the support leg rotates from +half stride to -half stride; falls leave these limits
        ax.set_xlim(2 * np.degrees(half), -2 * np.degrees(half))
        ax.set_ylim(float(np.degrees(r).min()) - 30.0, float(np.degrees(r).max()) + 30.0)
        ax.legend(fontsize=7, markerscale=5)
    _save(fig, path, title + " (axes: 2x the stride, ±30 deg around the reference)")
