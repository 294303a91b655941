"""``eed evaluate DIR``: evaluation trials (Sec. III-D: walk 20 m, no learning) with a saved run's
final DS and SS models, under the run's config (state, control space, terrain, speed, damping)."""

from __future__ import annotations

import dataclasses
import json
import sys

from eed.learning.config import PREDICTORS, SWITCH_PREDICTORS


def add_arguments(parser) -> None:
    parser.add_argument("dir", help="run directory (eed learn --out DIR)")
    parser.add_argument("--trials", type=int, default=1, help="number of evaluation trials (default 1)")
    parser.add_argument("--seed-offset", type=int, default=10_000,
                        help="trial index of the first evaluation trial (its seed; default 10000, "
                             "the one eed learn's closing evaluation uses)")
    parser.add_argument("--latency", type=float, default=None, metavar="MS",
                        help="command latency d, ms, of the evaluation (default: the run's)")
    parser.add_argument("--predict", choices=PREDICTORS, default=None,
                        help="u*, holds and box from the latest, the extrapolated (L19, L27) or the learned "
                             "(L26) frame (default: the run's)")
    parser.add_argument("--predict-switch", choices=SWITCH_PREDICTORS, default=None,
                        help="the phase of the latest frame or the one predicted for when the command acts "
                             "(option L23; default: the run's)")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")


def load_run(path, latency: float | None = None, predict: str | None = None, predict_switch: str | None = None):
    """``(run directory, config, control source, final models)`` of a saved run, its config with the
    fields given here replaced (``None``: the run's own). Raises ``ValueError``, ``FileNotFoundError``
    or ``KeyError`` for a run that cannot be evaluated so."""
    from eed.learning.mbrl import load_models
    from eed.learning.rundir import RunDir
    from eed.options import controls

    rd = RunDir(path)
    config = rd.config()
    changes = {"command_latency": latency, "predict": predict, "predict_switch": predict_switch}
    config = dataclasses.replace(config, **{k: v for k, v in changes.items() if v is not None})
    source = controls(config)
    return rd, config, source, load_models(rd, source)


def run(args) -> int:
    from eed.learning.mbrl import evaluate_models, make_env

    if args.trials < 1:
        print("eed evaluate: --trials must be >= 1", file=sys.stderr)
        return 2
    try:
        rd, config, source, models = load_run(args.dir, args.latency, args.predict, args.predict_switch)
    except (ValueError, FileNotFoundError, KeyError) as exc:
        print(f"eed evaluate: {exc}", file=sys.stderr)
        return 2
    if not models and config.control_space != "none":
        print(f"eed evaluate: {rd.path} holds no models (models/ds.npz, ss.npz)", file=sys.stderr)
        return 2
    result = evaluate_models(config, models, make_env(config), n=args.trials, seed_offset=args.seed_offset,
                             controls=source)
    result = {"run": str(rd.path), "models": sorted(models), "trials": args.trials, **result}
    if "success_rate" not in result:
        result["success_rate"] = float(result["success"])
        result["distances_m"] = [result["distance_m"]]
    if args.json:
        print(json.dumps(result))
    else:
        print(f"{rd.path}: {args.trials} evaluation trial(s) with models {', '.join(result['models']) or 'none'}: "
              f"success {result['success_rate']:.0%}; distances {result['distances_m']} m; "
              f"first ended by {result['reason']}")
    return 0
