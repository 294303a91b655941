"""Tables of the reproduction: Table II (time per pMPC iteration, Sec. V-A1), the CSV of every attempt
and the markdown tables with the paper's values beside ours.

Table II of the paper: 0.58 ms (D = 9, ours), 0.83 ms (D = 13, TDE2), 0.99 ms (D = 16, standard) per
pMPC iteration (one H-step prediction with its gradient for Eq. (2)), speed-up 1.71x / 1.19x / 1x
relative to the 16-D model. Ours is measured by ``eed bench pmpc`` (synthetic data of each
dimension, interleaved timing, one BLAS thread), whose logic this runs in a subprocess so that the
thread pinning takes effect before numpy loads.
"""

from __future__ import annotations

import csv
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

PAPER_TABLE2 = {9: (0.58, 4.61, 1.71), 13: (0.83, 2.73, 1.19), 16: (0.99, None, 1.0)}
"""D -> (ms per iteration, std in %, speed-up vs D = 16), Table II."""
PAPER_NAMES = {9: "Ours", 13: "TDE2-MBRL [19]", 16: "Standard MBRL"}


def bench_pmpc(quick: bool = False, extra: list[str] | None = None) -> dict:
    """Run ``eed bench pmpc --json`` (its own process: it pins BLAS to one thread) and return its JSON."""
    args = ["--json", "--sweep-M="]
    if quick:
        args += ["--quick", "--N=300", "--refit-N=400", "--sample-sizes=300", "--plans=2"]
    else:
        args += ["--refit-N=2000", "--sample-sizes=2000"]
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    proc = subprocess.run([sys.executable, "-m", "eed.bench.pmpc", *args, *(extra or [])],
                          capture_output=True, text=True, env=env, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"eed bench pmpc failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


# Interpretation P5: medians of interleaved timings (the shared machine's load), ratios as the comparison
def table2_rows(bench: dict) -> list[dict]:
    """Per state: our iteration time (wall and CPU), speed-up vs the 16-D model, beside the paper's."""
    res = {r["D"]: r for r in bench["results"]}
    ref = res[16]
    rows = []
    for r in bench["results"]:
        D = r["D"]
        p_ms, p_std, p_speed = PAPER_TABLE2[D]
        rows.append({"state": r["state"], "D": D, "iteration_us": r["iteration_us"],
                     "iteration_cpu_us": r["iteration_cpu_us"],
                     "speedup_vs_16": ref["iteration_us"] / r["iteration_us"],
                     "speedup_cpu_vs_16": ref["iteration_cpu_us"] / r["iteration_cpu_us"],
                     "plan_ms": r.get("plan_ms"), "plan20_cpu_ms": r.get("plan20_cpu_ms"),
                     "paper_iteration_ms": p_ms, "paper_std_pct": p_std, "paper_speedup": p_speed})
    return rows


def table2_markdown(rows: list[dict], bench: dict, command: str) -> str:
    head = ("| Instance | D | paper: ms / iteration | ours: ms / iteration (wall) | ours: CPU ms | "
            "paper speed-up | ours speed-up (wall) | ours speed-up (CPU) |\n|---|---|---|---|---|---|---|---|\n")
    body = ""
    for r in rows:
        std = f" ± {r['paper_std_pct']} %" if r["paper_std_pct"] is not None else ""
        body += (f"| {PAPER_NAMES[r['D']]} | {r['D']} | {r['paper_iteration_ms']:.2f}{std} | "
                 f"{r['iteration_us'] / 1e3:.3f} | {r['iteration_cpu_us'] / 1e3:.3f} | "
                 f"{r['paper_speedup']:.2f}x | {r['speedup_vs_16']:.2f}x | {r['speedup_cpu_vs_16']:.2f}x |\n")
    s = bench.get("settings", {})
    return (head + body + f"\n{provenance(command)}; M = {bench['results'][0]['M']}, "
            f"H = {bench['results'][0]['H']}, N = {s.get('N')} synthetic samples per model, "
            f"{s.get('repeats')} interleaved repetitions, load average {bench.get('load_average', float('nan')):.1f}.\n")


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def provenance(command: str) -> str:
    """Machine, date and command of a measurement."""
    verb = ("Drawn from run directories measured earlier (--analyse-only)" if "--analyse-only" in command
            else "Measured")
    return (f"{verb} {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} on {platform.node() or 'host'} "
            f"({cpu_model()}, {os.cpu_count()} cores, "
            f"load average {os.getloadavg()[0]:.1f}), command `{command}`")


def write_csv(path: Path, rows: list[dict]) -> None:
    """Every row; the columns are the union of the rows' keys, in first-seen order."""
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: _fmt(r.get(k)) for k in keys})


def read_csv(path: Path) -> list[dict]:
    """The rows :func:`write_csv` wrote, with their cells back as values (bools, numbers, lists;
    an empty cell is None)."""
    with open(path, newline="") as fh:
        return [{k: _parse(v) for k, v in r.items()} for r in csv.DictReader(fh)]


def _parse(text: str):
    if text == "":
        return None
    if text in ("True", "False"):
        return text == "True"
    try:
        return json.loads(text)
    except ValueError:
        return text


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, tuple)):
        return json.dumps(v)
    return v


def markdown_table(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def rate_text(successes: int, n: int) -> str:
    """``k/n = p %`` (``-`` when nothing was measured)."""
    return "-" if n == 0 else f"{successes}/{n} = {100.0 * successes / n:.0f} %"
