"""Exploration data for measuring the models of Eq. (1): the same trajectories in every state
formulation of Sec. V-A1 (Eq. 16, 32, 31), saved as run directories that ``eed diagnose`` reads.

What a model must predict in the learning loop is the robot under controls the planner picks inside
the state-aware box of Eq. (24)-(30). Before any model is good, the best stand-in for those controls is
a uniform draw from that box (delta = 1.2 rad/s, Sec. V-A) -- the agent's ``explore`` mode, the same as
the scripted runner's ``--explore 1.2`` (walking-notes.md: models fitted on u* data alone predict the
limit cycle and fail once the controls are perturbed). Each trial starts from one of several initial
hip speeds (0 - 0.6 m/s) with its own seed; a trial ends at a termination condition of Sec. III-D or
after ``max_trial_s``.

Samples are taken by :class:`eed.learning.agent.WalkingAgent` itself (so phases, support-leg roles,
the realised control after the clamp and the ``crossed`` flag are exactly the loop's); a recorder
measures each step's two sensor frames in every formulation with the support leg of step t.

``python -m eed.studies.datagen --out DIR [--samples 160] [--damping C]`` writes ``DIR/eed``,
``DIR/tde2``, ``DIR/standard`` (and ``DIR/datagen.json``); ``python -m eed.studies.datagen --quality
DIR`` then prints the model-quality tables of ``papers/kuo2023_eed/model_quality.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eed.learning.config import STATES, LearnConfig
from eed.learning.dataset import Dataset
from eed.learning.mbrl import F_CONTROL
from eed.learning.rundir import RunDir
from eed.learning.trial import log_arrays, run_trial
from eed.model.transition import TransitionModel
from eed.observation import SensorFrame
from eed.params import param
from eed.states import STATE_FORMULATIONS, measure


@dataclass(frozen=True)
class DatagenParams:
    """The exploration data set. Field metadata: symbol, unit, source."""

    samples_s: float = param(160.0, "-", "s", "chosen here: ~120 s to train on + ~40 s held out (issue 5: 120 s)")
    initial_speeds: tuple[float, ...] = param(
        (0.0, 0.2, 0.4, 0.6), "-", "m/s", "walking-notes.md: starts at 0 - 0.6(0.8) m/s; cycled trial by trial")
    max_trial_s: float = param(15.0, "-", "s", "chosen here: long walks are cut so that many starts enter the data")
    delta: float = param(1.2, "delta", "rad/s", "Sec. V-A: the simulation's box half-width (PlannerParams.delta_sim)")
    seed: int = param(0, "-", "-", "chosen here: seeds every trial's start and exploration draws")
    spring_damping: float | None = param(None, "c", "N m s/rad", "replica default when None (ReplicaParams)")


class RecordingAgent:
    """A :class:`eed.learning.agent.WalkingAgent` (exploring, no model) whose transitions are also
    measured in every state formulation (one :class:`Dataset` each)."""

    def __init__(self, inner, states=STATES):
        self.inner = inner
        self.layouts = {s: STATE_FORMULATIONS[s] for s in states}
        self.datasets = {s: Dataset(L.dim()) for s, L in self.layouts.items()}
        self._frame: SensorFrame | None = None

    @property
    def distance(self) -> float:
        return self.inner.distance

    @distance.setter
    def distance(self, value: float) -> None:
        self.inner.distance = value

    def begin_trial(self, frame: SensorFrame, trial: int) -> None:
        self._trial = trial
        self.inner.begin_trial(frame, trial)

    def act(self, frame: SensorFrame) -> np.ndarray:
        self._frame = frame
        return self.inner.act(frame)

    def observe(self, next_frame: SensorFrame) -> dict:
        rec = self.inner.observe(next_frame)
        phase = "DS" if rec["phase"] == 0 else "SS"
        buf = self.inner.dataset.buffer(phase)
        u, crossed = buf.Uc[-1], buf.crossed[-1]
        m0 = measure(self._frame, rec["support"], self.inner.robot)
        m1 = measure(next_frame, rec["support"], self.inner.robot)
        for s, L in self.layouts.items():
            self.datasets[s].buffer(phase).add(L.from_measurements(m0).to_vector(), u,
                                               L.from_measurements(m1).to_vector(), crossed, self._trial)
        return rec

    def com_from_support(self, frame: SensorFrame):
        return self.inner.com_from_support(frame)


def _trial_arrays(ds: Dataset, starts: tuple[int, int], log: dict) -> dict:
    part = Dataset(ds.D)
    for buf, src, n0 in ((part.ds, ds.ds, starts[0]), (part.ss, ds.ss, starts[1])):
        for i in range(n0, len(src)):
            buf.add(src.X[i], src.Uc[i], src.X_next[i], src.crossed[i], src.trial[i])
    return {**part.ds.to_arrays("ds"), **part.ss.to_arrays("ss"), **log}


def generate(out, params: DatagenParams = DatagenParams(), states=STATES, env=None,
             progress: bool = False) -> dict[str, RunDir]:
    """Run exploration trials until ``params.samples_s`` seconds of samples; write one run directory
    per state formulation under ``out`` (same trajectories in each). Returns them by state name."""
    from eed.learning.agent import WalkingAgent
    from eed.learning.mbrl import make_env
    from eed.learning.starts import trial_seed

    out = Path(out)
    base = LearnConfig(samples_s=params.samples_s, seed=params.seed, max_trial_s=params.max_trial_s,
                       spring_damping=params.spring_damping)
    dirs = {s: RunDir(out / s) for s in states}
    for s, rd in dirs.items():
        rd.create(dataclasses.replace(base, state=s))
    env = env if env is not None else make_env(base)
    agent = RecordingAgent(WalkingAgent(base, delta=params.delta, explore=True), states)
    steps_target = int(round(params.samples_s * F_CONTROL))
    max_steps = int(round(params.max_trial_s * F_CONTROL))
    trial, t0 = 0, time.perf_counter()
    while len(agent.inner.dataset) < steps_target:
        starts = {s: (len(d.ds), len(d.ss)) for s, d in agent.datasets.items()}
        speed = params.initial_speeds[trial % len(params.initial_speeds)]
        remaining = steps_target - len(agent.inner.dataset)
        r = run_trial(env, agent, trial=trial, seed=trial_seed(base, trial), target_distance=1e9,
                      max_steps=min(max_steps, remaining), reset_kwargs={"initial_speed": speed})
        log = {k: v for k, v in log_arrays(r.log).items() if k != "log_qpos"}
        metrics = {**r.metrics(), "initial_speed": speed}
        for s, rd in dirs.items():
            rd.save_trial(trial, _trial_arrays(agent.datasets[s], starts[s], log), metrics)
        if progress:
            sys.stderr.write(f"\rtrial {trial}: {len(agent.inner.dataset) / F_CONTROL:6.1f}/{params.samples_s:.0f} s "
                             f"samples, last {r.distance_m:5.2f} m ({r.reason}) {time.perf_counter() - t0:5.0f} s wall ")
        trial += 1
    if progress:
        sys.stderr.write("\n")
    info = {"params": dataclasses.asdict(params), "trials": trial,
            "samples_s": len(agent.inner.dataset) / F_CONTROL, "wall_s": round(time.perf_counter() - t0, 1)}
    (out / "datagen.json").write_text(json.dumps(info, indent=2))
    return dirs


# --- the model-quality sweep (papers/kuo2023_eed/model_quality.md) -----------------------------------


class PerOutputModel:
    """LGM-FF with its own lengthscales (and lam) per output dimension: D independent models on delta
    targets. An option inside the method (the paper does not say whether outputs share them);
    ``eed.model.lgmff`` shares one frequency matrix across outputs."""

    def __init__(self, n_frequencies: int, seed: int, **options):
        self.M, self.seed, self.options = n_frequencies, seed, options

    def fit(self, X, U, Xn) -> "PerOutputModel":
        from eed.model.lgmff import LGMFF

        Z = np.hstack([X, U])
        self.models = [LGMFF(self.M, self.seed + d, **self.options).fit(Z, (Xn - X)[:, [d]])
                       for d in range(X.shape[1])]
        return self

    def predict(self, X, U):
        Z = np.hstack([X, U])
        out = [m.predict(Z) for m in self.models]
        return X + np.hstack([o[0] for o in out]), np.hstack([o[1] for o in out])


VARIANTS = {
    # name: (description, factory(options, M, seed) -> model with fit/predict, options overrides)
    "M40": "delta targets, M = 40",
    "M100": "delta targets, M = 100 (the loop's default)",
    "M200": "delta targets, M = 200",
    "absolute": "absolute targets y = x_{t+1}, M = 100",
    "no-crossed": "trained without phase-crossing samples, M = 100",
    "no-search": "no lengthscale search (initial l = sqrt(E) in normalised units; lam still fitted), M = 100",
    "long-search": "lengthscale search on all samples, 100 iterations, M = 100",
    "lmin1": "lengthscales bounded below by 1 (normalised units: one std of the input) instead of 0.05, M = 100",
    "seed1": "M = 100, another frequency draw (seed 1)",
    "seed2": "M = 100, another frequency draw (seed 2)",
    "per-output": "separate LGM-FF (own lengthscales) per output dimension, M = 100",
    "no-fall-tail": "trained without the last 0.5 s (20 steps) of trials that ended in a fall, M = 100",
    "linear": "least-squares linear model of the change (reference, not LGM-FF)",
}


FALL_TAIL_STEPS = 20
"""The "no-fall-tail" variant drops this many last steps (0.5 s) of every trial that ended in a fall."""


def _variant_model(name: str, base: "DiagnoseOptions", reasons: dict | None = None):
    from eed.studies import diagnose as dg

    opts = dict(M=100, seed=0, target="delta", max_search_iterations=base.max_search_iterations,
                n_search=base.n_search, include_crossed=True, lengthscale_bounds=(0.05, 100.0))
    if name in ("M40", "M200"):
        opts["M"] = int(name[1:])
    elif name == "absolute":
        opts["target"] = "absolute"
    elif name == "no-crossed":
        opts["include_crossed"] = False
    elif name == "no-search":
        opts["max_search_iterations"] = 0
    elif name == "lmin1":
        opts["lengthscale_bounds"] = (1.0, 100.0)
    elif name == "long-search":
        opts.update(max_search_iterations=100, n_search=10 ** 9)
    elif name.startswith("seed"):
        opts["seed"] = int(name[4:])

    def fit(train: "dg.PhaseData"):
        data = train if opts["include_crossed"] else train.subset(~train.crossed)
        if name == "no-fall-tail":
            fell = np.array([(reasons or {}).get(int(t)) in ("fall", "back") for t in data.trial])
            data = data.subset(~(fell & (data.to_end >= 0) & (data.to_end < FALL_TAIL_STEPS)))
        if name == "linear":
            return dg.LinearModel().fit(data.X, data.U, data.Xn)
        if name == "per-output":
            return PerOutputModel(opts["M"], opts["seed"], max_search_iterations=opts["max_search_iterations"],
                                  n_search=opts["n_search"]).fit(data.X, data.U, data.Xn)
        return TransitionModel(n_frequencies=opts["M"], seed=opts["seed"], target=opts["target"],
                               max_search_iterations=opts["max_search_iterations"], n_search=opts["n_search"],
                               lengthscale_bounds=opts["lengthscale_bounds"]).fit(data.X, data.U, data.Xn)
    return fit


WALKING_TRIAL_S = 5.0
"""A test trial with at least this many seconds of samples counts as "walking" (the short ones are falls)."""


def variant_errors(run, variants, test_fraction: float = 0.25) -> dict:
    """Out-of-sample one-step error per dimension of each variant, per phase, on the leave-trials-out
    split (100 % of the training trials): ``{phase: {variant: {"all": [...], "noncrossed": [...],
    "walking": [...], "in": [...], "fit_s": s}}}`` ("walking": test samples of trials with >=
    ``WALKING_TRIAL_S`` of samples, i.e. without the short fall transients)."""
    from eed.studies import diagnose as dg

    counts = dg.samples_per_trial(run.phases)
    train_trials, test_trials = dg.leave_trials_out(counts, test_fraction)
    base = dg.DiagnoseOptions(test_fraction=test_fraction)
    out = {}
    for ph in dg.PHASES:
        data = run.phases[ph]
        train = data.subset(np.isin(data.trial, train_trials))
        test = data.subset(np.isin(data.trial, test_trials))
        walking = [t for t in test_trials if counts[t] >= WALKING_TRIAL_S * F_CONTROL]
        test_walk = test.subset(np.isin(test.trial, walking))
        res = {}
        for v in variants:
            t0 = time.perf_counter()
            model = _variant_model(v, base, run.reasons)(train)
            res[v] = {"all": dg.one_step_error(model, test).tolist(),
                      "noncrossed": dg.one_step_error(model, test.subset(~test.crossed)).tolist(),
                      "walking": dg.one_step_error(model, test_walk).tolist(),
                      "loss_quantities": dg.loss_quantity_error(model, test, run.names),
                      "loss_quantities_walking": dg.loss_quantity_error(model, test_walk, run.names),
                      "in": dg.one_step_error(model, train).tolist(),
                      "fit_s": round(time.perf_counter() - t0, 2)}
        out[ph] = {"n_train": len(train), "n_test": len(test), "n_test_noncrossed": int((~test.crossed).sum()),
                   "n_test_walking": len(test_walk), "variants": res}
    return out


def cross_validated_errors(run, variants, folds: int = 4) -> dict:
    """Leave-trials-out cross-validation: every fold of consecutive trials (:func:`diagnose.trial_folds`)
    is predicted by a model fitted on all other folds; the errors are computed over all samples pooled
    (per dimension, and for the loss quantities). ``{phase: {variant: {"all": [...], "walking": [...],
    "loss_quantities": {...}, "loss_quantities_walking": {...}}}}``."""
    from eed.studies import diagnose as dg

    counts = dg.samples_per_trial(run.phases)
    fold_trials = dg.trial_folds(counts, folds)
    base = dg.DiagnoseOptions()
    out = {}
    for ph in dg.PHASES:
        data = run.phases[ph]
        res = {}
        for v in variants:
            parts, preds = [], []
            for held in fold_trials:
                mask = np.isin(data.trial, held)
                if mask.sum() == 0 or (~mask).sum() < 2:
                    continue
                model = _variant_model(v, base, run.reasons)(data.subset(~mask))
                parts.append(data.subset(mask))
                preds.append(model.predict(parts[-1].X, parts[-1].U)[0])
            test = dg.PhaseData(*(np.concatenate([getattr(p, a) for p in parts])
                                  for a in ("X", "U", "Xn", "crossed", "trial")))
            pred = np.concatenate(preds)
            walk = np.array([counts[int(t)] >= WALKING_TRIAL_S * F_CONTROL for t in test.trial])
            res[v] = {"all": dg.normalised_rmse(test.Xn - test.X, pred - test.X).tolist(),
                      "walking": dg.normalised_rmse((test.Xn - test.X)[walk], (pred - test.X)[walk]).tolist(),
                      "loss_quantities": dg.loss_quantity_error_arrays(test.X, test.Xn, pred, run.names),
                      "loss_quantities_walking": dg.loss_quantity_error_arrays(
                          test.X[walk], test.Xn[walk], pred[walk], run.names)}
        out[ph] = {"n": len(data), "folds": len(fold_trials), "variants": res}
    return out


def cv_tables(roots, variants, folds: int = 4, states=STATES) -> str:
    """Markdown tables of :func:`cross_validated_errors` on the pooled data sets ``roots``."""
    from eed.studies import diagnose as dg

    rows, lq, per_dim = [], [], []
    for s in states:
        run = dg.pool_runs([dg.load_run(Path(r) / s) for r in roots])
        res = cross_validated_errors(run, variants, folds)
        for ph in dg.PHASES:
            V = res[ph]["variants"]
            for k in ("all", "walking"):
                rows.append([s, ph, k] + [float(np.nanmean(V[v][k])) for v in variants])
            for q in ("E_sum", "psi_swg_w"):
                lq.append([s, ph, q] + [f"{_num(V[v]['loss_quantities'].get(q))} / "
                                        f"{_num(V[v]['loss_quantities_walking'].get(q))}" for v in variants])
            per_dim += [[s, ph, n] + [V[v]["all"][j] for v in variants] for j, n in enumerate(run.names)]
    n_trials = len(dg.samples_per_trial(run.phases))
    head = [f"{folds}-fold leave-trials-out cross-validation over {n_trials} trials of "
            f"{', '.join(str(r) for r in roots)} (pooled)", ""]
    return "\n".join(head + ["Mean over dimensions (all / walking samples as rows):", ""]
                     + _md_table(["state", "phase", "samples"] + list(variants), rows)
                     + ["", "Loss quantities (all / walking):", ""]
                     + _md_table(["state", "phase", "quantity"] + list(variants), lq)
                     + ["", "Per dimension (all samples):", ""]
                     + _md_table(["state", "phase", "dimension"] + list(variants), per_dim))


def _num(v) -> str:
    return "-" if v is None or not np.isfinite(v) else f"{v:.2f}"


def _md_table(header: list[str], rows: list[list]) -> list[str]:
    def cell(v):
        return v if isinstance(v, str) else _num(v)
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(v) for v in r) + " |" for r in rows]
    return lines


def quality_tables(root, quick: bool = False, states=STATES, variants=None) -> str:
    """Markdown tables of the model-quality measurements on a data set written by :func:`generate`
    (one directory per state formulation under ``root``)."""
    from eed.studies import diagnose as dg

    root = Path(root)
    variants = list(variants or (["M40", "M100", "M200"] if quick else VARIANTS))
    out, summary, lq_rows = [], [], []
    for s in states:
        run = dg.load_run(root / s)
        res = variant_errors(run, variants)
        names = list(run.names)
        out += ["", f"### State `{s}` ({len(names)}-D): out-of-sample one-step error per dimension",
                "", f"DS: {res['DS']['n_train']} training / {res['DS']['n_test']} test samples "
                f"({res['DS']['n_test_noncrossed']} without a phase switch, {res['DS']['n_test_walking']} "
                f"in walking trials); SS: {res['SS']['n_train']} / {res['SS']['n_test']} "
                f"({res['SS']['n_test_noncrossed']}, {res['SS']['n_test_walking']}). All test samples unless "
                f"the column says nc (without a phase switch) or walk (trials >= {WALKING_TRIAL_S:.0f} s, "
                "no fall transient).", ""]
        ms = [v for v in ("M40", "M100", "M200") if v in variants]
        head = ["dimension"] + [f"{ph} {v}" for ph in dg.PHASES for v in ms]
        rows = [[n] + [res[ph]["variants"][v]["all"][j] for ph in dg.PHASES for v in ms]
                for j, n in enumerate(names)]
        rows.append(["**mean**"] + [float(np.nanmean(res[ph]["variants"][v]["all"])) for ph in dg.PHASES
                                    for v in ms])
        out += _md_table(head, rows)
        if len(variants) > 3:
            for ph in dg.PHASES:
                cols = [("M100", "all"), ("M100", "noncrossed"), ("M100", "walking"), ("absolute", "all"),
                        ("no-crossed", "noncrossed"), ("no-search", "all"), ("no-search", "walking"),
                        ("lmin1", "all"), ("long-search", "all"), ("seed1", "all"), ("seed2", "all"),
                        ("no-fall-tail", "all"), ("no-fall-tail", "walking"), ("per-output", "all"),
                        ("linear", "all"), ("M100", "in")]
                cols = [c for c in cols if c[0] in variants]
                label = {"all": "", "noncrossed": " nc", "walking": " walk", "in": " in-sample"}
                head = ["dimension"] + [f"{v}{label[k]}" for v, k in cols]
                V = res[ph]["variants"]
                rows = [[n] + [V[v][k][j] for v, k in cols] for j, n in enumerate(names)]
                rows.append(["**mean**"] + [float(np.nanmean(V[v][k])) for v, k in cols])
                out += ["", f"{ph} model, options at M = 100 (fit seconds: " +
                        ", ".join(f"{v} {V[v]['fit_s']}" for v in V) + "):", ""]
                out += _md_table(head, rows)
        if not quick:
            diag = dg.diagnose(run, dg.DiagnoseOptions(n_frequencies=100, seed=0))
            for ph in dg.PHASES:
                curve = diag["phases"][ph]["curve"]
                head = ["dimension"] + [f"out {r['fraction']:.0%} ({r['n_train']})" for r in curve] + \
                       ["in 100%", f"H={diag['options']['horizon']} out ({curve[-1]['h_windows']} windows)"]
                rows = [[n] + [r["one_step_out"][j] if r["one_step_out"] else None for r in curve] +
                        [curve[-1]["one_step_in"][j], curve[-1]["h_step_out"][j]] for j, n in enumerate(names)]
                out += ["", f"{ph} model, M = 100: error vs amount of data, in-sample, H-step:", ""]
                out += _md_table(head, rows)
        for ph in dg.PHASES:
            for q in ("E_sum", "psi_swg_w"):
                V = res[ph]["variants"]
                lq_rows.append([s, ph, q] + [f"{_num(V[v]['loss_quantities'].get(q))} / "
                                             f"{_num(V[v]['loss_quantities_walking'].get(q))}" for v in variants])
            for k in ("all", "walking"):
                summary.append([s, ph, k] + [float(np.nanmean(res[ph]["variants"][v][k])) for v in variants])
    table = _md_table(["state", "phase", "test samples"] + [f"{v}" for v in variants], summary)
    table += ["", "### The loss quantities: E_sum = E_g + E_R + E_T + E_S (DS, Eq. 21) and psi^w_swg = "
              "psi_swg + theta_T (SS, Eq. 23), one-step out-of-sample (all / walking test trials)", ""]
    table += _md_table(["state", "phase", "quantity"] + variants, lq_rows)
    return "\n".join(["### Summary: mean over dimensions of the out-of-sample one-step error", "",
                      "test samples: all held-out samples, or those of the walking trials (>= "
                      f"{WALKING_TRIAL_S:.0f} s, no fall transient)", ""] + table + out)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="exploration data in every state formulation, and "
                                                 "the model-quality tables on it")
    parser.add_argument("--out", help="write the data set here (DIR/eed, DIR/tde2, DIR/standard)")
    parser.add_argument("--samples", type=float, default=DatagenParams.samples_s)
    parser.add_argument("--damping", type=float, default=None, help="spring damping, N m s/rad")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quality", metavar="DIR", help="print the model-quality tables of a data set")
    parser.add_argument("--cv", metavar="DIR,DIR", help="cross-validated tables over these data sets, pooled")
    parser.add_argument("--folds", type=int, default=4, help="with --cv: number of folds (default 4)")
    parser.add_argument("--quick", action="store_true", help="with --quality: no data-amount curves")
    parser.add_argument("--variants", default=None,
                        help=f"with --quality: comma-separated subset of {','.join(VARIANTS)}")
    args = parser.parse_args(argv)
    if args.out:
        generate(args.out, DatagenParams(samples_s=args.samples, seed=args.seed,
                                         spring_damping=args.damping), progress=True)
    if args.quality:
        variants = args.variants.split(",") if args.variants else None
        unknown = set(variants or ()) - set(VARIANTS)
        if unknown:
            parser.error(f"unknown variants {sorted(unknown)}; choose from {list(VARIANTS)}")
        print(quality_tables(args.quality, quick=args.quick, variants=variants))
    if args.cv:
        variants = args.variants.split(",") if args.variants else ["M100", "no-search", "linear"]
        print(cv_tables(args.cv.split(","), variants, args.folds))
    if not (args.out or args.quality or args.cv):
        parser.print_help()
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
