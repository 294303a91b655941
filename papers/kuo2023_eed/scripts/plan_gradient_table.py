"""Does each run's SS model send the planner the replica's way over H steps? (results.md, "Latency").

Runs ``eed diagnose RUN --plan-gradient --horizon H`` (:mod:`eed.studies.plan_gradient`) on each run
directory for each H, and prints one JSON line per (run, H) and a markdown table per method (the run
directory's parent): per H, the share of probed SS states where the model's gradient of Eq. (23)
over H steps is a descent direction of the replica's loss, each run's and the median over runs::

    python papers/kuo2023_eed/scripts/plan_gradient_table.py \\
        papers/kuo2023_eed/figures/latency-120/runs/ours-d0/seed_* --horizons 3,8 \\
        --out papers/kuo2023_eed/figures/plan_gradient/ours-d0.jsonl

With ``--out`` the JSON lines are also written to the file, and a run already there is not probed
again (a stopped batch resumes).
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np


def probe_line(run: str, H: int) -> dict:
    from eed.studies import plan_gradient as pg

    rep = pg.plan_gradient(run, pg.PlanGradientOptions(H=H))
    sign = {r["control"]: round(r["sign_agreement"], 3) for r in rep["dL"]}
    return {"run": run, "method": Path(run).parent.name, "H": H, "states": rep["states"],
            "descent": round(rep["descent"], 3), "dL_sign": sign}


def table(lines: list[dict]) -> str:
    by = defaultdict(lambda: defaultdict(list))
    for ln in lines:
        by[ln["method"]][ln["H"]].append(ln)
    out = ["| method | H | descent share per run (runs with >= 20 probed states) | median |", "|---|---|---|---|"]
    for method, per_h in by.items():
        for H, lns in sorted(per_h.items()):
            ok = [ln for ln in sorted(lns, key=lambda ln: ln["run"]) if ln["states"] >= 20]
            shares = ", ".join(f"{ln['descent']:.2f}" for ln in ok)
            med = f"{np.median([ln['descent'] for ln in ok]):.2f}" if ok else "-"
            out.append(f"| {method} | {H} | {shares} | {med} |")
    return "\n".join(out)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", help="run directories (eed learn --out DIR)")
    p.add_argument("--horizons", default="3,8", help="comma-separated H (default 3,8)")
    p.add_argument("--out", default=None, help="JSON-lines file to append to (and resume from)")
    args = p.parse_args(argv)
    horizons = [int(h) for h in args.horizons.split(",")]
    done: list[dict] = []
    if args.out and Path(args.out).exists():
        done = [json.loads(s) for s in Path(args.out).read_text().splitlines() if s.strip()]
    seen = {(d["run"], d["H"]) for d in done}
    lines = list(done)
    for run in args.runs:
        for H in horizons:
            if (run, H) in seen:
                continue
            try:
                ln = probe_line(run, H)
            except (FileNotFoundError, ValueError) as exc:
                ln = {"run": run, "method": Path(run).parent.name, "H": H, "states": 0, "descent": None,
                      "error": str(exc)}
            print(json.dumps(ln), flush=True)
            lines.append(ln)
            if args.out:
                Path(args.out).parent.mkdir(parents=True, exist_ok=True)
                with open(args.out, "a") as fh:
                    fh.write(json.dumps(ln) + "\n")
    print(table([ln for ln in lines if ln.get("descent") is not None]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
