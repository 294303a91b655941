"""``eed reproduce table2|fig5|fig6|fig7|fig8|fig9|fig10|value``: the paper's Table II and Figs. 5-10
(Sec. V-A) as measured on the MuJoCo replica, each beside the paper's values.

* ``table2``: time per pMPC iteration of Eq. (2) (one H-step moment-matching prediction, Eq. 1, with
  its gradient) for the 9-D / 13-D / 16-D models and the speed-up ratios (``eed bench pmpc`` logic).
* ``fig5`` (state formulation), ``fig7`` (control space), ``fig9`` (terrain), ``fig10`` (speed and
  cross-performing): sweeps of learning attempts from scratch (Sec. III-D), one run directory per
  attempt under ``<runs>/<variant>/seed_<k>``; success rate at sample durations.
* ``value`` (not a figure of the paper): issue 5's test that learning adds value, ours vs "No pMPC"
  on the same seeds in the harder conditions (v_p = 0.7, 0-15 mm terrain, springs damped 3x less).
* ``fig6`` (actual vs predicted energy state) and ``fig8`` (swing trajectories early vs late) from
  the trial logs of our approach's attempts.

Each writes ``<name>.png``, ``<name>.csv`` (every attempt) and ``<name>.md`` (paper beside ours)
into ``--out`` (default ``papers/kuo2023_eed/figures/<name>/``; ``--quick``:
``runs/reproduce-quick/<name>/``). Attempts run in a local process pool (``--workers``) or on a Ray
cluster (``--executor ray --address HOST:PORT``); finished attempts are never re-run.
"""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path

TARGETS = ("table2", "fig5", "fig6", "fig7", "fig8", "fig9", "fig10", "value", "latency")


def add_arguments(parser) -> None:
    parser.add_argument("target", choices=TARGETS, help="which table or figure")
    parser.add_argument("--attempts", type=int, default=None,
                        help="learning attempts (seeds) per variant (default 30, as the paper; --quick 2)")
    parser.add_argument("--samples", type=float, default=None,
                        help="target sample duration of each attempt, s (default 480, Sec. V-A)")
    parser.add_argument("--executor", choices=("local", "ray"), default="local")
    parser.add_argument("--address", default=None, help="Ray cluster address (with --executor ray)")
    parser.add_argument("--workers", type=int, default=2, help="parallel attempts (default 2)")
    parser.add_argument("--out", default=None, help="output directory (PNG, CSV, markdown)")
    parser.add_argument("--runs", default=None,
                        help="where the attempts' run directories live (default OUT/runs); e.g. fig6/fig8 "
                             "can use fig7's: --runs papers/kuo2023_eed/figures/fig7/runs")
    parser.add_argument("--checkpoints", default=None,
                        help="sample durations (s, comma-separated) at which success is evaluated "
                             "(default: the experiment's, clipped to --samples)")
    parser.add_argument("--late", type=float, default=240.0, help="fig8: 'late' from this many s of samples")
    parser.add_argument("--early", type=float, default=30.0, help="fig8: 'early' up to this many s of samples")
    parser.add_argument("--first-seed", type=int, default=0,
                        help="run only the attempts of seeds FIRST_SEED..attempts-1 (e.g. a confirmation on "
                             "fresh seeds); the analysis still covers every finished attempt")
    parser.add_argument("--variants", default=None,
                        help="run only these variants' attempts (comma-separated run-directory names); "
                             "the analysis still covers every finished attempt of the experiment")
    parser.add_argument("--analyse-only", action="store_true",
                        help="start no attempt: analyse the finished run directories that exist (the rows of the "
                             "out directory's earlier CSV whose run directories are gone are kept)")
    parser.add_argument("--latency", type=float, default=None, metavar="MS",
                        help="command latency d, ms, of every attempt (default: the experiment's; 0 for the "
                             "paper's figures); the default --out gets a -dMS suffix")
    parser.add_argument("--quick", action="store_true",
                        help="smoke run: 2 attempts x 4 s of samples, 1 m walks (not a measurement)")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")


def run(args) -> int:
    from eed.reproduce import pipeline

    from_shell = len(sys.argv) > 2 and sys.argv[1] == "reproduce"
    command = ("eed reproduce " + " ".join(shlex.quote(a) for a in sys.argv[2:]) if from_shell
               else f"eed reproduce {args.target} (in-process call)")
    try:
        result = pipeline.run_target(args, command)
    except (ValueError, RuntimeError, FileNotFoundError) as exc:
        print(f"eed reproduce: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result))
    else:
        print(result.get("markdown", ""))
        for f in result.get("files", []):
            print(f"wrote {f}", file=sys.stderr)
    return 1 if result.get("failed") else 0


def default_out(target: str, quick: bool) -> Path:
    return Path("runs/reproduce-quick" if quick else "papers/kuo2023_eed/figures") / target
