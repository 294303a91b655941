"""``eed reproduce latency``: success against the loop's command latency (not a figure of the paper).

The paper's "No pMPC" never walks while its learner does (Fig. 7), and its ahead scheme exists "to
alleviate control delay" (Sec. III-D). Here every method runs with a command latency d
(``ReplicaParams.command_latency``: the command computed from frame t acts from t + d) at d = 0 ... 25
ms: No pMPC (u* from the latest frame), "u* + predictor" (u* from the frame extrapolated by d at its
measured rates, nothing learned), standard pMPC, ours, and ours with options. Success at a sample
duration is the walk of an evaluation trial with the models after that many seconds of samples
(as Fig. 7); the interval is Wilson's 95 % score interval over the attempts (seeds).
"""

from __future__ import annotations

import math
from pathlib import Path

from eed.reproduce import experiments as ex
from eed.reproduce import figures, tables


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson's score interval of a success rate k/n (0..1)."""
    if n == 0:
        return float("nan"), float("nan")
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return min(p, max(0.0, centre - half)), max(p, min(1.0, centre + half))  # exact at k = 0 and k = n


def by_method(rates: dict, checkpoints: list[float]) -> dict:
    """``{method: {d_ms: {checkpoint: (k, n)}}}`` from the per-variant rates."""
    out: dict = {}
    for m, _, _ in ex.LATENCY_METHODS:
        for d in ex.LATENCIES_MS:
            r = rates.get(f"{m}-d{d:g}")
            if r is not None:
                out.setdefault(m, {})[d] = {c: r[c][:2] for c in checkpoints}
    return out


FULL_BATCH = 10
"""Seeds a cell needs to be drawn in the figure (the issue's batch); cells of fewer seeds, levers
measured on a few, are in the table only."""


STYLES = [(c, mk, ls) for mk, ls in (("o", "-"), ("s", "--"), ("^", ":"))
          for c in ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink",
                    "tab:gray", "tab:olive", "tab:cyan")]
"""(colour, marker, line) per method, by its place in LATENCY_METHODS: no two methods look alike."""


def ex_index(method: str) -> int:
    return [m for m, _, _ in ex.LATENCY_METHODS].index(method)


def plot(path: Path, title: str, table: dict, checkpoints: list[float]) -> None:
    plt = figures._plt()
    fig, axes = plt.subplots(1, len(checkpoints), figsize=(6.0 * len(checkpoints) + 4.5, 4.6), squeeze=False)
    labels = {m: label for m, label, _ in ex.LATENCY_METHODS}
    drawn = [m for m, per_d in table.items()
             if any(kn[c][1] >= FULL_BATCH for kn in per_d.values() for c in checkpoints)]
    for ax, c in zip(axes[0], checkpoints):
        for i, m in enumerate(drawn):
            pts = [(d, k, n) for d, kn in sorted(table[m].items()) for k, n in [kn[c]] if n >= FULL_BATCH]
            if not pts:
                continue
            d = [p[0] + 0.35 * (i - (len(drawn) - 1) / 2) for p in pts]
            rate = [100 * k / n for _, k, n in pts]
            lo, hi = zip(*(wilson(k, n) for _, k, n in pts))
            err = [[max(0.0, r - 100 * a) for r, a in zip(rate, lo)], [max(0.0, 100 * b - r) for r, b in zip(rate, hi)]]
            style = STYLES[ex_index(m) % len(STYLES)]
            ax.errorbar(d, rate, yerr=err, capsize=3, label=labels[m], color=style[0], marker=style[1],
                        linestyle=style[2])
        ax.set_xlabel("command latency d (ms)")
        ax.set_ylabel("walks 20 m (% of attempts)")
        ax.set_title(f"after {c:g} s of samples (cells of >= {FULL_BATCH} seeds)", fontsize=9)
        ax.set_ylim(-5, 105)
        ax.set_xticks(list(ex.LATENCIES_MS))
    axes[0][-1].legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=7)
    figures._save(fig, path, title)


def latency_figure(args, exp, atts, done, checkpoints, evals, out, command) -> dict:
    png, csv, md = out / "latency.png", out / "latency.csv", out / "latency.md"
    rows = [{**figures.attempt_row(a, checkpoints, evals), "command_latency_ms": a.config.command_latency}
            for a in atts if Path(a.run_dir, "metrics.jsonl").exists()]
    tables.write_csv(csv, rows)
    rates = figures.success_rates(rows, exp.variants, checkpoints)
    table = by_method(rates, checkpoints)
    budget = atts[0].config.samples_s
    plot(png, f"{exp.title} ({len(rows)} attempts, {budget:g} s budget)", table, checkpoints)
    labels = {m: label for m, label, _ in ex.LATENCY_METHODS}
    text = f"### {exp.title}\n\n"
    for c in checkpoints:
        header = ["method"] + [f"d = {d:g} ms" for d in ex.LATENCIES_MS]
        body = [[labels[m]] + [_cell(per_d.get(d, {}).get(c, (0, 0))) for d in ex.LATENCIES_MS]
                for m, per_d in table.items()]
        text += f"After {c:g} s of samples (walks 20 m, Wilson 95 % interval):\n\n" + tables.markdown_table(header, body) + "\n"
    text += f"{tables.provenance(command)}.\n"
    md.write_text(text)
    return {"markdown": text, "files": [str(png), str(csv), str(md)], "rows": rows,
            "rates": {m: {f"{d:g}": {f"{c:g}": list(kn) for c, kn in per.items()} for d, per in per_d.items()}
                      for m, per_d in table.items()}}


def _cell(kn: tuple[int, int]) -> str:
    k, n = kn
    if n == 0:
        return "-"
    lo, hi = wilson(k, n)
    return f"{tables.rate_text(k, n)} [{100 * lo:.0f}, {100 * hi:.0f}]"
