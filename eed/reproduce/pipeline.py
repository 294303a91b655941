"""The steps of ``eed reproduce <target>``: run (or resume) the attempts of the experiment on the
executor, run the evaluations its figure needs, then write the PNG, the CSV of every attempt and the
markdown table with the paper's values beside ours (Table II, Figs. 5-10 of Sec. V-A)."""

from __future__ import annotations

import json
import sys
import time
from collections import Counter
from pathlib import Path

from eed.reproduce import experiments as ex
from eed.reproduce import figures, tables
from eed.reproduce.executors import make_executor


def run_target(args, command: str, executor=None, learn_fn=None, evaluate_fn=None) -> dict:
    """``executor``, ``learn_fn``, ``evaluate_fn`` replace the defaults (tests)."""
    from eed.reproduce import default_out

    latency = getattr(args, "latency", None)
    if latency is not None and args.target in ("table2", "latency"):
        raise ValueError(f"--latency does not apply to {args.target} (the latency figure sets its own)")
    name = args.target if latency is None else f"{args.target}-d{latency:g}"
    out = Path(args.out) if args.out else default_out(name, args.quick)
    out.mkdir(parents=True, exist_ok=True)
    if args.target == "table2":
        return _table2(args, out, command)
    exp = ex.EXPERIMENTS[args.target]
    n = args.attempts if args.attempts is not None else (ex.QUICK["attempts"] if args.quick else 30)
    samples = args.samples if args.samples is not None else ex.PAPER_SAMPLES_S
    runs = Path(args.runs) if args.runs else out / "runs"
    atts = ex.attempts(exp, runs, n, samples, quick=args.quick, latency=latency)
    budget = atts[0].config.samples_s
    if executor is None:
        executor = make_executor(args.executor, args.address, args.workers)
    failed = []
    chosen = _chosen_variants(args, exp)
    first = int(getattr(args, "first_seed", 0) or 0)
    if not 0 <= first < n:
        raise ValueError(f"--first-seed must lie in [0, {n - 1}] (--attempts {n}), got {first}")
    if not args.analyse_only:
        todo = [a for a in atts if not ex.is_finished(a.run_dir) and a.variant in chosen and a.seed >= first]
        progress = SweepProgress(f"{exp.name}: attempts", [f"{a.variant}/seed_{a.seed}" for a in todo])
        print(f"[eed reproduce] {exp.name}: {len(todo)} attempt(s) to run, "
              f"{sum(ex.is_finished(a.run_dir) for a in atts)} of {len(atts)} finished before", file=sys.stderr)
        outcomes = executor.map(learn_fn or ex.learn_task, [(a.run_dir, a.config.to_json()) for a in todo],
                                on_done=progress)
        failed += [{"run_dir": a.run_dir, "error": o["error"]} for a, o in zip(todo, outcomes) if not o["ok"]]
    done = [a for a in atts if ex.is_finished(a.run_dir)]
    checkpoints = _checkpoints(args, exp, budget)
    evals, eval_failed = _evaluations(args, exp, done, checkpoints, executor, evaluate_fn or ex.evaluate_task,
                                      chosen)
    failed += eval_failed
    from eed.reproduce.latency import latency_figure
    from eed.reproduce.value import value_figure

    handler = {"fig6": _fig6, "fig8": _fig8, "value": value_figure, "latency": latency_figure}.get(
        args.target, _success_figure)
    result = handler(args, exp, atts, done, checkpoints, evals, out, command)
    result["failed"] = failed
    result["attempts"] = {"planned": len(atts), "finished": len(done)}
    for f in failed:
        print(f"eed reproduce: attempt {f['run_dir']} failed:\n{f['error']}", file=sys.stderr)
    return result


class SweepProgress:
    """The ``on_done`` of a sweep: one line on stderr per finished task, with what it found, the
    count, the time so far and a rough estimate of the time left (the mean so far per task)."""

    def __init__(self, label: str, names: list[str], stream=None, clock=time.monotonic):
        self.label, self.names, self.clock = label, names, clock
        self.stream = stream if stream is not None else sys.stderr
        self.t0, self.done = clock(), 0

    def __call__(self, i: int, outcome: dict) -> None:
        self.done += 1
        elapsed = self.clock() - self.t0
        left = elapsed / self.done * (len(self.names) - self.done)
        print(f"[eed reproduce] {self.label} {self.done}/{len(self.names)}: {self.names[i]} "
              f"{_outcome_text(outcome)}; {_duration(elapsed)} so far, about {_duration(left)} left",
              file=self.stream, flush=True)


def _outcome_text(outcome: dict) -> str:
    """What a finished task found: an attempt's closing evaluation (its summary) or an evaluation's
    walks."""
    if not outcome.get("ok"):
        return "FAILED (its traceback follows at the end)"
    value = outcome.get("value")
    ev = value.get("evaluation", value) if isinstance(value, dict) else None
    if not isinstance(ev, dict) or "success" not in ev:
        return "done"
    n = int(ev.get("n", 1))
    if n > 1:
        text = f"walked {round(float(ev['success_rate']) * n)}/{n} trials"
    elif ev["success"]:
        text = f"walked {float(ev['distance_m']):.1f} m"
    else:
        text = f"ended ({ev.get('reason')}) at {float(ev['distance_m']):.1f} m"
    return text + (f", {float(value['wall_s']):.0f} s of wall time" if "wall_s" in value else "")


def _duration(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    return f"{h} h {rest // 60:02d} min" if h else (f"{rest // 60} min {rest % 60:02d} s" if rest >= 60
                                                    else f"{rest} s")


def _chosen_variants(args, exp: ex.Experiment) -> set[str]:
    names = {v.name for v in exp.variants}
    if not getattr(args, "variants", None):
        return names
    chosen = {v.strip() for v in args.variants.split(",") if v.strip()}
    unknown = chosen - names
    if unknown or not chosen:
        raise ValueError(f"--variants: unknown {sorted(unknown)}; {exp.name} has {sorted(names)}")
    return chosen


def _checkpoints(args, exp: ex.Experiment, budget: float) -> list[float]:
    if args.checkpoints:
        try:
            cps = sorted({float(v) for v in args.checkpoints.split(",") if v.strip()})
        except ValueError:
            raise ValueError(f"--checkpoints must be numbers separated by commas, got {args.checkpoints!r}") from None
        if not cps or min(cps) <= 0:
            raise ValueError("--checkpoints must be positive sample durations")
    elif args.quick:
        cps = [budget / 2, budget]
    else:
        cps = [d for d in exp.checkpoints if d < budget] + [budget]
    return [min(d, budget) for d in cps]


def _evaluations(args, exp, done, checkpoints, executor, evaluate_fn, chosen=None) -> tuple[dict, list]:
    """Evaluation outcomes ``{(run_dir, d): dict}``: the closing evaluation at the full budget, the
    models after the checkpoint trial otherwise (when the run keeps per-trial models), and Fig. 10's
    cross-performing ``{(run_dir, "cross"): dict}``. For ``value`` the earlier checkpoints (a learning
    curve) are evaluated only when ``--checkpoints`` asks, for the ``chosen`` variants."""
    # Interpretation P1: the success at d is an evaluation of the models after the trial reaching d
    evals, jobs, keys = {}, [], []
    for a in done:
        metrics = ex.read_metrics(a.run_dir)
        summary = ex.read_summary(a.run_dir)
        for d in checkpoints:
            k = ex.checkpoint_trial(metrics, d)
            if d >= a.config.samples_s - 1e-9 or k == len(metrics) - 1:
                # the closing evaluation: the final models (the trials' own sample counts may pass the
                # budget before the last trial when a latency leaves each trial's last step unpaired)
                evals[(a.run_dir, d)] = summary["evaluation"]
                continue
            if k is None:
                continue
            elif ex.has_trial_models(a.run_dir, k) and (
                    exp.name in ("fig5", "fig7", "fig9", "fig10", "latency")
                    or (exp.name == "value" and args.checkpoints and (chosen is None or a.variant in chosen))):
                if args.analyse_only and not (Path(a.run_dir) / "reproduce" / f"eval_trial{k:04d}.json").exists():
                    continue
                jobs.append((a.run_dir, k, 1, "{}", f"eval_trial{k:04d}"))
                keys.append((a.run_dir, d))
        if exp.name == "value":
            name = "value_extra"  # the walks after the closing evaluation (trial 10 000)
            if not (args.analyse_only and not (Path(a.run_dir) / "reproduce" / f"{name}.json").exists()):
                jobs.append((a.run_dir, None, ex.VALUE_TRIALS - 1, "{}", name, 10_001))
                keys.append((a.run_dir, "value"))
        if exp.name == "fig10":
            for source, speed, _, _ in ex.CROSS:
                if a.variant == source:
                    name = f"cross_v{speed}"
                    if args.analyse_only and not (Path(a.run_dir) / "reproduce" / f"{name}.json").exists():
                        continue
                    jobs.append((a.run_dir, None, ex.CROSS_TRIALS, json.dumps({"speed": speed}), name))
                    keys.append((a.run_dir, "cross"))
    failed = []
    progress = SweepProgress(f"{exp.name}: evaluations", [f"{Path(j[0]).parent.name}/{Path(j[0]).name} {j[4]}"
                                                           for j in jobs])
    for key, job, o in zip(keys, jobs, executor.map(evaluate_fn, jobs, on_done=progress) if jobs else []):
        if o["ok"]:
            evals[key] = o["value"]
        else:
            failed.append({"run_dir": job[0], "error": o["error"]})
    return evals, failed


def _success_figure(args, exp, atts, done, checkpoints, evals, out, command) -> dict:
    name = exp.name
    png, csv, md = out / f"{name}.png", out / f"{name}.csv", out / f"{name}.md"
    budget = atts[0].config.samples_s
    rows = []
    for a in atts:
        if Path(a.run_dir, "metrics.jsonl").exists():
            rows.append({**figures.attempt_row(a, checkpoints, evals), "row_source": "run_dir"})
            c = evals.get((a.run_dir, "cross"))
            if c is not None:
                rows[-1].update(cross_speed=c["overrides"]["speed"], cross_success_rate=c["success_rate"],
                                cross_mean_distance_m=sum(c["distances_m"]) / len(c["distances_m"]))
    # the rows of attempts measured before whose run directories are gone (not committed)
    kept = figures.recorded_rows(csv, exp, {(r["variant"], r["seed"]) for r in rows},
                                 planned={(a.variant, a.seed) for a in atts}, budget=budget)
    rows += kept
    rates = figures.success_rates(rows, exp.variants, checkpoints)
    tables.write_csv(csv, rows)
    walk = atts[0].config.target_distance
    finished = {v.name: sum(1 for r in rows if r["variant"] == v.name and r.get("finished") is True)
                for v in exp.variants}
    figures.plot_success(png, f"{exp.title}, {walk:g} m walk ({sum(finished.values())} finished attempts, "
                         f"{budget:g} s budget)", exp.variants, checkpoints, rates, rows)
    header = ["Variant", "paper"] + [f"ours at {d:g} s" for d in checkpoints] + ["finished attempts"]
    body = []
    for v in exp.variants:
        cells = []
        for d in checkpoints:
            k, n, src = rates[v.name][d]
            cells.append(tables.rate_text(k, n) + ("" if src in (["eval"], []) else " (" + "+".join(src) + ")"))
        body.append([v.label, v.paper] + cells + [finished[v.name]])
    text = f"### {exp.title}, success of a {walk:g} m walk\n\n" + tables.markdown_table(header, body)
    if exp.name == "fig10":
        crow = []
        for source, speed, label, paper in ex.CROSS:
            rs = [r for r in rows if r["variant"] == source and r.get("cross_success_rate") is not None]
            if rs:
                sr = sum(r["cross_success_rate"] for r in rs) / len(rs)
                dist = sum(r["cross_mean_distance_m"] for r in rs) / len(rs)
                crow.append([label, paper, f"{100 * sr:.0f} % of {len(rs)} x {ex.CROSS_TRIALS} trials",
                             f"{dist:.1f} m"])
            else:
                crow.append([label, paper, "-", "-"])
        text += "\nCross-performing (final models, five evaluation trials each):\n\n" + tables.markdown_table(
            ["Test", "paper", "ours: success", "ours: mean distance"], crow)
    text += ("\nSuccess at d = a walk of the target distance with the models after d s of samples "
             "(eval); '(trial)' = from the learning trial that starts after d (no per-trial models saved).\n\n"
             + (f"{len(kept)} of the {len(rows)} attempts' rows were kept from the earlier `{csv.name}` (their run "
                "directories are not here; by source: " + "; ".join(
                    f"{src}: {n}" for src, n in sorted(Counter(r["row_source"] for r in kept).items()))
                + ").\n\n" if kept else "")
             + f"{tables.provenance(command)}.\n")
    md.write_text(text)
    return {"markdown": text, "files": [str(png), str(csv), str(md)], "rows": rows,
            "rates": {v: {f"{d:g}": list(r[:2]) for d, r in dr.items()} for v, dr in rates.items()}}


def _fig6(args, exp, atts, done, checkpoints, evals, out, command) -> dict:
    pick = figures.pick_walk([a.run_dir for a in done])
    if pick is None:
        raise RuntimeError("fig6: no finished attempt has a trial with model predictions")
    rd, trial, reached = pick
    walk = figures.energy_walk(rd, trial)
    what = "a trial that reached the target" if reached else "NO trial reached the target; the trial with the most planned steps"
    png, csv, md = out / "fig6.png", out / "fig6.csv", out / "fig6.md"
    figures.plot_energy(png, walk, f"Fig. 6: energy, actual vs one-step predicted ({Path(rd).parent.name}/{Path(rd).name}, trial {trial}: {what})")
    tables.write_csv(csv, [{"run_dir": rd, "trial": trial, "reached_target": reached, **s} for s in walk["stats"]])
    body = [[s["energy"], s["steps"], f"{s['rmse_J']:.3f}", f"{s['mean_abs_J']:.3f}",
             f"{s['mean_pred_std_J']:.3f}", f"{100 * s['within_2sd']:.0f} %" if s["within_2sd"] == s["within_2sd"] else "-"]
            for s in walk["stats"]]
    text = (f"### {exp.title}\n\nPaper: the predicted mean follows the actual energy exchange and captures the "
            f"energy loss in DS (qualitative, Fig. 6). Ours: {rd}, trial {trial} ({what}).\n\n"
            + tables.markdown_table(["energy", "planned steps", "one-step RMSE (J)", "mean abs(E) (J)",
                                     "mean predicted sd (J)", "within ±2 sd"], body)
            + f"\n{tables.provenance(command)}.\n")
    md.write_text(text)
    return {"markdown": text, "files": [str(png), str(csv), str(md)], "stats": walk["stats"]}


def _fig8(args, exp, atts, done, checkpoints, evals, out, command) -> dict:
    if not done:
        raise RuntimeError("fig8: no finished attempt to read swing trajectories from")
    samples = figures.swing_samples([a.run_dir for a in done], args.early, args.late)
    errs = figures.tracking_errors(samples)
    png, csv, md = out / "fig8.png", out / "fig8.csv", out / "fig8.md"
    figures.plot_swing(png, samples, args.early, args.late,
                       f"Fig. 8: swing leg vs reference, {len(done)} attempts (including failed trials)")
    tables.write_csv(csv, [{"stage": k, "threshold_s": args.early if k == "early" else args.late, **v}
                           for k, v in errs.items()])
    body = []
    for stage, paper in (("early", "scattered (<= 30 s)"), ("late", "much more concentrated (>= 240 s)")):
        e = errs[stage]
        body.append([f"{stage} ({'<=' if stage == 'early' else '>='} {args.early if stage == 'early' else args.late:g} s)",
                     paper, e["steps"]] + ([f"{e['rms_phi_deg']:.2f}", f"{e['rms_psi_deg']:.2f}",
                                            f"{e['std_phi_deg']:.2f}", f"{e['std_psi_deg']:.2f}"]
                                           if e["steps"] else ["-"] * 4))
    text = (f"### {exp.title}\n\nRead from the {len(done)} finished attempts of {len(atts)} (every SS step of "
            "their learning trials, failed trials included).\n\n" + tables.markdown_table(
        ["stage", "paper", "SS steps", "RMS phi_swg - phi* (deg)", "RMS psi^w_swg - S_psi (deg)",
         "sd phi error (deg)", "sd psi error (deg)"], body) + f"\n{tables.provenance(command)}.\n")
    md.write_text(text)
    return {"markdown": text, "files": [str(png), str(csv), str(md)], "errors": errs}


def _table2(args, out: Path, command: str) -> dict:
    bench = tables.bench_pmpc(quick=args.quick)
    rows = tables.table2_rows(bench)
    text = "### Table II: time per pMPC iteration\n\n" + tables.table2_markdown(rows, bench, command)
    tables.write_csv(out / "table2.csv", rows)
    (out / "table2.md").write_text(text)
    (out / "table2.json").write_text(json.dumps({"results": rows, "bench": bench}, indent=1))
    return {"markdown": text, "results": rows, "files": [str(out / "table2.md"), str(out / "table2.csv")]}
