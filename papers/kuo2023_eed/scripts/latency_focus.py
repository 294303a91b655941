"""The latency figure the issue asks for: five methods, every latency, 120 s and 480 s (results.md, "Latency").

``eed reproduce latency`` draws every method measured on at least 10 seeds, over thirty of them. This
draws the five that answer the question: the three baselines (No pMPC, u* + predictor, standard
pMPC), ours (paper-faithful), and the best option set, u* from the learned frame with the learned
lift-off (L26, L31). It reads the CSVs of the sweeps (``figures/latency-120/latency.csv``: 120 s runs;
``figures/latency/latency.csv``: 480 s runs and their models after 120 s) and writes
``latency_focus.png``, ``.csv`` and ``.md``::

    python papers/kuo2023_eed/scripts/latency_focus.py papers/kuo2023_eed/figures/latency-120/latency.csv \\
        papers/kuo2023_eed/figures/latency/latency.csv --out papers/kuo2023_eed/figures/latency

Each cell is one value per seed. A seed measured in several CSVs (a 120 s run, and a 480 s run's
models after 120 s) counts once, from the first CSV named: the 120 s panel prefers runs made for
that budget. Methods that learn nothing (No pMPC, u* + predictor) walk the same at every budget:
their commands do not read the models, and each evaluation start is drawn from the seed alone. So
their 120 s runs stand in the 480 s panel, marked as such in the table (which methods learn
nothing is derived from their configs: :func:`learns`).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

FOCUS = (("nopmpc", "No pMPC (u* from the latest frame)"),
         ("predictor", "u* + predictor (nothing learned)"),
         ("standard-pmpc", "Standard pMPC"),
         ("ours", "Ours (paper-faithful)"),
         ("lframe-lswe", "Best option set: u* on the learned frame + learned lift-off (L26, L31)"))
"""(method of ``LATENCY_METHODS``, label): the rows of the figure, in that order."""


def learns(method: str) -> bool:
    """Does a method fit any model? Its phase models unless it plans nothing (``fit_models``), and its
    control source's own models (``model_kinds``), as its ``LATENCY_METHODS`` config builds them."""
    from eed.learning.config import LearnConfig
    from eed.options import controls
    from eed.reproduce.experiments import LATENCY_METHODS

    config = LearnConfig(**next(o for m, _, o in LATENCY_METHODS if m == method))
    return config.control_space != "none" or bool(controls(config).model_kinds)


CHECKPOINTS = (120.0, 480.0)
MIN_SEEDS = 10
"""Seeds a cell needs to be drawn (the issue's batch); smaller cells are in the table only."""


def _flag(text: str | None) -> bool | None:
    if text in (None, ""):
        return None
    if text in ("True", "true", "1"):
        return True
    if text in ("False", "false", "0"):
        return False
    raise ValueError(f"not a success flag: {text!r}")


def read_cells(paths: list[Path]) -> dict:
    """``{(method, d_ms, checkpoint): {seed: (success, source)}}`` over the CSVs, the first CSV that
    has a seed's value winning; ``source`` is ``"csv-name"`` or ``"csv-name, 120 s"`` where a method
    that learns nothing stands in at another budget."""
    names = {m for m, _ in FOCUS}
    learning = {m: learns(m) for m in names}
    cells: dict = {}
    for path in paths:
        with open(path, newline="") as f:
            for row in csv.DictReader(f):
                variant = row["variant"]
                method, _, d_text = variant.rpartition("-d")
                if method not in names:
                    continue
                d = float(row.get("command_latency_ms") or d_text)
                for c in CHECKPOINTS:
                    s = _flag(row.get(f"success_at_{c:g}s"))
                    if s is not None:
                        cells.setdefault((method, d, c), {}).setdefault(int(row["seed"]), (s, path.parent.name))
    for (method, d, c), seeds in list(cells.items()):
        if learning[method]:
            continue
        for other in CHECKPOINTS:  # nothing learned: the same walk at every budget
            into = cells.setdefault((method, d, other), {})
            for seed, (s, src) in seeds.items():
                into.setdefault(seed, (s, src if other == c else f"{src}, {c:g} s"))
    return cells


def table(cells: dict) -> list[dict]:
    from eed.reproduce.experiments import LATENCIES_MS
    from eed.reproduce.latency import wilson

    rows = []
    for method, label in FOCUS:
        for d in LATENCIES_MS:
            for c in CHECKPOINTS:
                seeds = cells.get((method, d, c), {})
                k, n = sum(s for s, _ in seeds.values()), len(seeds)
                lo, hi = wilson(k, n)
                rows.append({"method": method, "label": label, "latency_ms": d, "samples_s": c, "walks": k,
                             "seeds": n, "wilson_lo": lo, "wilson_hi": hi,
                             "sources": "; ".join(sorted({src for _, src in seeds.values()}))})
    return rows


def plot(path: Path, rows: list[dict]) -> None:
    from eed.reproduce import figures

    plt = figures._plt()
    fig, axes = plt.subplots(1, len(CHECKPOINTS), figsize=(13.5, 4.6), sharey=True)
    styles = [("tab:gray", "o", ":"), ("tab:olive", "s", ":"), ("tab:purple", "v", "--"), ("tab:blue", "^", "-"),
              ("tab:red", "D", "-")]
    for ax, c in zip(axes, CHECKPOINTS):
        for i, ((method, label), (colour, marker, line)) in enumerate(zip(FOCUS, styles)):
            pts = [r for r in rows if r["method"] == method and r["samples_s"] == c and r["seeds"] >= MIN_SEEDS]
            if not pts:
                continue
            x = [r["latency_ms"] + 0.4 * (i - 2) for r in pts]
            y = [100 * r["walks"] / r["seeds"] for r in pts]
            err = [[v - 100 * r["wilson_lo"] for v, r in zip(y, pts)], [100 * r["wilson_hi"] - v for v, r in zip(y, pts)]]
            ax.errorbar(x, y, yerr=err, capsize=3, color=colour, marker=marker, linestyle=line, label=label)
        ax.set_title(f"after {c:g} s of samples", fontsize=9)
        ax.set_xlabel("command latency d (ms)")
        ax.set_xticks([0, 5, 10, 15, 20, 25])
        ax.set_ylim(-5, 105)
    axes[0].set_ylabel("walks 20 m (% of seeds)")
    handles = {}
    for ax in axes:  # a method may be drawn in one panel only
        handles.update(zip(*reversed(ax.get_legend_handles_labels())))
    order = [label for _, label in FOCUS if label in handles]
    axes[-1].legend([handles[label] for label in order], order, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8)
    figures._save(fig, path, "Success against command latency (flat, 20 m; Wilson 95 %, cells of >= "
                  f"{MIN_SEEDS} seeds): the baselines, ours and the best option set")


def markdown(rows: list[dict]) -> str:
    from eed.reproduce import tables
    from eed.reproduce.experiments import LATENCIES_MS

    text = ""
    for c in CHECKPOINTS:
        body, stood_in = [], False
        for method, label in FOCUS:
            cells = []
            for d in LATENCIES_MS:
                r = next(r for r in rows if r["method"] == method and r["latency_ms"] == d and r["samples_s"] == c)
                cell = "-" if r["seeds"] == 0 else (f"{tables.rate_text(r['walks'], r['seeds'])} "
                                                      f"[{100 * r['wilson_lo']:.0f}, {100 * r['wilson_hi']:.0f}]")
                if r["seeds"] and ", " in r["sources"]:
                    cell += " †"
                    stood_in = True
                cells.append(cell)
            body.append([label] + cells)
        text += (f"After {c:g} s of samples (walks 20 m, Wilson 95 % interval):\n\n"
                 + tables.markdown_table(["method"] + [f"d = {d:g} ms" for d in LATENCIES_MS], body) + "\n")
        if stood_in:
            text += "† learns nothing: the walks of its runs at the other budget (the same by construction).\n\n"
    return text


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("csvs", nargs="+", type=Path, help="latency.csv files of eed reproduce latency, in order of preference")
    p.add_argument("--out", type=Path, required=True, help="directory for latency_focus.{png,csv,md}")
    a = p.parse_args(argv)
    for path in a.csvs:
        if not path.is_file():
            p.error(f"no such CSV: {path}")
    a.out.mkdir(parents=True, exist_ok=True)
    rows = table(read_cells(a.csvs))
    with open(a.out / "latency_focus.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (a.out / "latency_focus.md").write_text(markdown(rows))
    plot(a.out / "latency_focus.png", rows)
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
