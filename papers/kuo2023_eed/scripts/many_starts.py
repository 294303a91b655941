"""How often does each run's final model set walk, over many starts? (results.md, "Latency").

A sweep's closing evaluation is one 20 m walk per run, from one start: a run whose models walk 14
of 20 starts may fall on its one. This walks each run's final models from ``--trials`` evaluation
starts (trials 10 000, 10 001, ... of the run's seed, as ``eed evaluate --trials N``), under the
run's config or with ``--predict-switch`` replaced (e.g. ``learned-liftoff``: a run of L24's read as
option L30), and prints one JSON line per run and one for all of them, with a Wilson 95 % interval
over every walk (walks of one run are not independent: read the per-run counts too)::

    python papers/kuo2023_eed/scripts/many_starts.py papers/kuo2023_eed/figures/latency/runs/lframe-lswe-d25/seed_* --trials 20
"""

from __future__ import annotations

import argparse
import json
from multiprocessing import Pool

from eed.learning.config import SWITCH_PREDICTORS


def walk_run(job) -> dict:
    path, trials, predict_switch = job
    from eed.learning.cli_evaluate import load_run
    from eed.learning.mbrl import evaluate_models, make_env

    _, config, source, models = load_run(path, predict_switch=predict_switch)  # as eed evaluate loads it
    result = evaluate_models(config, models, make_env(config), n=trials, controls=source)
    distances = result.get("distances_m", [result["distance_m"]])
    return {"run": path, "predict_switch": config.predict_switch, "walks": sum(d >= config.target_distance for d in distances),
            "of": trials, "first_walks": bool(result["success"]), "distances_m": distances}


def main() -> None:
    from eed.reproduce.latency import wilson

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", help="run directories (eed learn --out DIR)")
    p.add_argument("--trials", type=int, default=20, help="evaluation starts per run (default 20)")
    p.add_argument("--predict-switch", choices=SWITCH_PREDICTORS, default=None,
                   help="the phase rule of the evaluations (default: each run's own)")
    p.add_argument("--workers", type=int, default=2)
    a = p.parse_args()
    if a.trials < 1:
        p.error("--trials must be >= 1")
    rows = []
    with Pool(a.workers) as pool:
        for row in pool.imap(walk_run, [(r, a.trials, a.predict_switch) for r in a.runs]):
            rows.append(row)
            print(json.dumps({k: v for k, v in row.items() if k != "distances_m"}), flush=True)
    k, n = sum(r["walks"] for r in rows), sum(r["of"] for r in rows)
    lo, hi = wilson(k, n)
    print(json.dumps({"runs": len(rows), "walks": k, "of": n, "rate": round(k / n, 3), "wilson95": [round(lo, 3), round(hi, 3)],
                      "per_run": [r["walks"] for r in rows], "first_start_walks": sum(r["first_walks"] for r in rows)}))


if __name__ == "__main__":
    main()
