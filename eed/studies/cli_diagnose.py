"""``eed diagnose DIR``: out-of-sample one-step and H-step error of a saved run's DS and SS models
(Eq. 1, rolled out as in Eq. 2) per state dimension, against the amount of data, in- vs out-of-sample,
and how often the planner's first control sits on a bound of the control box (issue 5, item 9).
The measurement itself is :mod:`eed.studies.diagnose`."""

from __future__ import annotations

import sys

from eed.model.transition import TARGETS


def _fractions(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"--fractions must be comma-separated numbers, got {text!r}") from None


def add_arguments(parser) -> None:
    parser.add_argument("dir", help="run directory (eed learn --out DIR)")
    parser.add_argument("--fractions", default="0.25,0.5,1.0",
                        help="shares of the training trials' samples to fit on (default 0.25,0.5,1.0)")
    parser.add_argument("--test-fraction", type=float, default=0.25,
                        help="hold out the last trials holding this share of the samples (default 0.25)")
    parser.add_argument("--horizon", type=int, default=None,
                        help="H of the multi-step error (default 3) or of --plan-gradient (default 8)")
    parser.add_argument("--frequencies", type=int, default=None, help="LGM-FF M (default: the run's)")
    parser.add_argument("--target", choices=TARGETS, default="delta", help="model targets (default delta)")
    parser.add_argument("--exclude-crossed", action="store_true",
                        help="fit without the samples whose step ended in a phase switch")
    parser.add_argument("--seed", type=int, default=None, help="LGM-FF frequency seed (default: the run's)")
    parser.add_argument("--search-iterations", type=int, default=30,
                        help="L-BFGS-B iterations of the lengthscale search (default 30, the loop's; 0 = none)")
    parser.add_argument("--search-samples", type=int, default=2000,
                        help="subsample size of the lengthscale search (default 2000, the loop's)")
    parser.add_argument("--lengthscale-min", type=float, default=0.05,
                        help="lower bound of the lengthscales, normalised units (default 0.05, the loop's)")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")
    parser.add_argument("--plot", default=None, metavar="FILE", help="write a PNG of error vs data")
    parser.add_argument("--sensitivity", action="store_true",
                        help="instead: the final models' control sensitivity d x_{t+1}/d u against the "
                             "simulator's (central differences of the replica along a u*-driven trial)")
    parser.add_argument("--plan-gradient", action="store_true",
                        help="instead: does the final SS model's H-step gradient dL/du_1 of Eq. (23) point "
                             "where the replica's does? (--horizon H, here default 8)")
    parser.add_argument("--falls", action="store_true",
                        help="instead: how the run's failed trials fail (torso pitch-over vs hip drop)")
    parser.add_argument("--lookahead", action="store_true",
                        help="instead (an L14 run): does the learned lookahead model rank the DS kicks "
                             "as the replica does? (one evaluation walk, each state's kicks simulated)")


def run(args) -> int:
    from eed.studies import diagnose as dg

    if args.sensitivity:
        return _sensitivity(args)
    if args.falls:
        return _falls(args)
    if args.plan_gradient:
        from eed.studies import plan_gradient as pg

        try:
            options = pg.PlanGradientOptions(H=8 if args.horizon is None else args.horizon)
        except ValueError as exc:
            print(f"eed diagnose: {exc}", file=sys.stderr)
            return 2
        return _report(args, lambda d: pg.plan_gradient(d, options), lambda r: r, pg.format_report)
    if args.lookahead:
        from eed.studies import lookahead_check as lc

        return _report(args, lc.check, lambda r: r, lc.format_check)
    try:
        options = dg.DiagnoseOptions(fractions=_fractions(args.fractions), test_fraction=args.test_fraction,
                                     horizon=3 if args.horizon is None else args.horizon, n_frequencies=args.frequencies,
                                     target=args.target, include_crossed=not args.exclude_crossed,
                                     seed=args.seed, max_search_iterations=args.search_iterations,
                                     n_search=args.search_samples, lengthscale_min=args.lengthscale_min)
        data = dg.load_run(args.dir)
        result = dg.diagnose(data, options)
    except (ValueError, FileNotFoundError, KeyError) as exc:
        print(f"eed diagnose: {exc}", file=sys.stderr)
        return 2
    if args.plot:
        dg.plot_curves(result, args.plot)
        result["plot"] = str(args.plot)
    print(dg.to_json(result) if args.json else dg.format_report(result))
    return 0


def _report(args, compute, to_json, to_text) -> int:
    """Run one of the alternative reports on ``args.dir`` and print it (``--json`` or text)."""
    import json

    try:
        report = compute(args.dir)
    except (ValueError, FileNotFoundError, KeyError) as exc:
        print(f"eed diagnose: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(to_json(report)) if args.json else to_text(report))
    return 0


def _sensitivity(args) -> int:
    from eed.studies import sensitivity as sn

    return _report(args, sn.control_sensitivity, lambda r: r, sn.format_sensitivity)


def _falls(args) -> int:
    from eed.studies import falls

    return _report(args, falls.run_failures,
                   lambda f: {"failures": falls.to_dicts(f), "summary": falls.summary(f)},
                   falls.format_failures)
