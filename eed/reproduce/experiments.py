"""The experiments of Sec. V-A (Figs. 5, 7-10) as sweeps of ``eed learn`` attempts, and their tasks.

An *attempt* is one learning run from scratch (Sec. III-D, Fig. 4) of one variant with one seed, in
its own run directory ``<runs>/<variant>/seed_<k>`` (the :class:`eed.learning.rundir.RunDir`
format). An attempt is finished when its ``metrics.jsonl`` and ``summary.json`` exist; a finished
attempt is never re-run, an unfinished one is resumed (``Learner(..., resume=True)``), so a sweep
that was interrupted continues where it stopped. Evaluations of saved models (Fig. 5's success vs
sample duration, Fig. 10's cross-performing) are cached as JSON files under
``<run dir>/reproduce/`` the same way.

Success of an attempt at sample duration ``d`` ("the models after d s of samples"): the models
saved after the trial in which the cumulative sample duration first reaches ``d`` are evaluated in a
fresh trial without learning (``eed.learning.mbrl.evaluate_models``, the evaluation seed the closing
evaluation of ``eed learn`` uses); at the run's full budget that *is* the run's closing evaluation.
When a run directory does not hold per-trial models, the outcome of the learning trial that starts
at or after ``d`` is used instead, and labelled ``trial`` rather than ``eval``.
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from eed.learning.config import LearnConfig

PAPER_SAMPLES_S = 480.0
"""Sec. V-A: the target sample duration in simulation."""

QUICK = {"attempts": 2, "samples_s": 4.0, "target_distance": 1.0, "max_trial_s": 4.0}
"""``--quick``: a smoke run of the whole pipeline (tests), not a measurement."""


@dataclass(frozen=True)
class Variant:
    """One bar of a figure: a name (its run-directory name), a label and the LearnConfig fields it sets."""

    name: str
    label: str
    overrides: dict = field(default_factory=dict)
    paper: str = ""
    """The paper's value for this variant, as printed (text or figure caption)."""


@dataclass(frozen=True)
class Experiment:
    name: str
    title: str
    variants: tuple[Variant, ...]
    target_distance: float = 20.0
    checkpoints: tuple[float, ...] = (30.0, 60.0, 120.0, 240.0, 480.0)
    """Sample durations (s) at which the success rate is reported (clipped to the budget)."""


FIG5 = Experiment("fig5", "Fig. 5: energy in the state (all with the state-aware control space)", (
    Variant("eed", "Ours (energy state, Eq. 16, D = 9)", {"state": "eed"},
            "highest success (bars in Fig. 5; no number in the text)"),
    Variant("tde2", "TDE2-MBRL (Eq. 32, D = 13)", {"state": "tde2"}, "below ours (Fig. 5)"),
    Variant("standard", "Standard MBRL (Eq. 31, D = 16)", {"state": "standard"}, "below ours (Fig. 5)"),
))

FIG7 = Experiment("fig7", "Fig. 7: constraining the pMPC control space (energy state)", (
    Variant("ours", "Ours (state-aware, Eq. 24-30)", {"control_space": "state-aware"},
            "97.1 % after 120 s of samples"),
    Variant("nopmpc", "No pMPC (u* applied)", {"control_space": "none"}, "0 % (never walks)"),
    Variant("standard-pmpc", "Standard pMPC (full actuator range)", {"control_space": "full"},
            "learns slowly (below ours at every duration)"),
))

FIG9 = Experiment("fig9", "Fig. 9: uneven terrain", (
    Variant("rough10", "0-10 mm", {"terrain": "rough10"}, "> 95 %"),
    Variant("rough15", "0-15 mm", {"terrain": "rough15"}, "> 80 %"),
), target_distance=10.0, checkpoints=(480.0,))

FIG10 = Experiment("fig10", "Fig. 10: CoM peak speed v_p", (
    Variant("v0.3", "v_p = 0.3 m/s", {"speed": "0.3"}, "> 90 %"),
    Variant("v0.7", "v_p = 0.7 m/s", {"speed": "0.7"}, "> 90 %"),
    Variant("alternating", "alternating 0.3 / 0.7 every 5 m", {"speed": "alternating"}, "> 90 %"),
), target_distance=30.0, checkpoints=(480.0,))

# Interpretation P4: final models, five evaluation trials at the other speed
CROSS = (("v0.3", "0.7", "models learned at 0.3 m/s walking at 0.7 m/s", "> 75 %"),
         ("v0.7", "0.3", "models learned at 0.7 m/s walking at 0.3 m/s", "> 75 %"))
"""Fig. 10's cross-performing: (source variant, evaluation speed, label, paper)."""
CROSS_TRIALS = 5
"""Fig. 10 caption: "average walking distance over five trials"."""

# Issue 5's "learning must add value": ours vs No pMPC on the same seeds in the harder conditions the
# issue names (all three, fixed before any outcome of this sweep was seen). Not a figure of the paper.
VALUE_CONDITIONS = (
    ("v0.7", "v_p = 0.7 m/s", {"speed": "0.7"}),
    ("rough15", "0-15 mm terrain (10 m walks, as Fig. 9)", {"terrain": "rough15", "target_distance": 10.0}),
    ("damp3", "springs damped 3x less (0.468 N m s/rad)", {"spring_damping": 0.468}),
    # not a harder condition: issue 5's flat-ground target (>= 90 % of seeds after <= 120 s), measured
    # the same paired way (added 12:12 UTC)
    ("flat", "flat ground, default replica (the 90 % target)", {}),
)
VALUE_METHODS = (
    ("nopmpc", "No pMPC (u* applied)", {"control_space": "none"}),
    ("ours", "Ours (paper-faithful)", {}),
    ("fixed", "Ours, --fit fixed-lengthscales (L7)", {"fit": "fixed-lengthscales"}),
    # added at 12:10 UTC before any of its outcomes, after `eed diagnose --sensitivity` showed the 9-D
    # model's response to the swing controls has a coin-flip sign while TDE2's (with rates) is right
    ("tde2ss", "TDE2 state, planning in SS only (L8)", {"state": "tde2", "plan_phases": "ss"}),
    # added at 14:16 UTC (session 3) before any of their sweep outcomes, after the falls of No pMPC on
    # 0-15 mm ground and with damping / 3 were found to end with the torso pitched over (1.5-2.2 rad)
    # while the swing controls barely move the torso (model_quality.md section 8): the support hip
    # becomes a planned SS control and the SS loss gains a torso term (weight 1 = the two swing terms')
    ("torso", "Ours + support-hip control and torso term (L12, L13)",
     {"ss_torso_control": True, "ss_torso_weight": 1.0}),
    ("tde2sstorso", "TDE2, SS only, + support-hip control and torso term (L8, L12, L13)",
     {"state": "tde2", "plan_phases": "ss", "ss_torso_control": True, "ss_torso_weight": 1.0}),
    # added at 16:47 UTC (session 4) before any of their sweep outcomes (one pilot run, seed 0 on 0-15 mm,
    # was looked at), after the replica-as-model oracle gained +30-40 points only when each kick was
    # scored over 16 steps across the lift-off with u* in SS: the kick from a learned model of those
    # 16 step losses (L14), SS u* (L8 'ds'); 'lookdither' also dithers the learning trials' kicks (L11)
    ("look", "DS kick from the learned 16-step loss model, u* in SS (L8, L14)",
     {"ds_lookahead": 16, "plan_phases": "ds"}),
    ("lookdither", "as look, learning trials' kicks dithered by +-0.5 delta (L8, L11, L14)",
     {"ds_lookahead": 16, "plan_phases": "ds", "explore_noise": 0.5}),
    # added at 17:21 UTC (session 4) after the look/lookdither sweep at 120 s (rough15 18/30, +23 pp),
    # before any of its outcomes: the oracle's success grew with the horizon (H = 3, 8, 16: 6, 16, 23
    # of 30), so the same with 24 steps (600 ms)
    ("lookdither24", "as lookdither with a 24-step (600 ms) lookahead (L8, L11, L14)",
     {"ds_lookahead": 24, "plan_phases": "ds", "explore_noise": 0.5}),
    # added at 17:49 UTC (session 4) before any of its outcomes, after `eed diagnose --lookahead` found
    # lookdither's chosen kick on the upper edge of the state-aware box (u* + delta, a softer kick) in
    # 71-78 % of the DS states of 4 seeds, and the replica-as-model oracle's on a bound in 50 %: the
    # same kick model searching the whole actuator range (the "standard pMPC" box of Sec. V-A2)
    ("lookfull", "as lookdither, the kick searched over the actuator range (L8, L11, L14, 'full')",
     {"ds_lookahead": 16, "plan_phases": "ds", "explore_noise": 0.5, "control_space": "full"}),
    # added at 19:15 UTC (session 5) before any of their outcomes (no pilot looked at), after lookfull
    # walked less than lookdither (14/60 vs 30/60 on 0-15 mm) although its chosen kicks sat on the box
    # edge: a kick far from the data has a predicted loss that reverts to the prior mean, so where every
    # sampled kick looks bad an unexplored one looks good (choosing by the mean alone is optimistic).
    # 'lookpess' picks the kick by mean + 1 std of the summed loss (L15); 'lookwidepess' does so in a
    # box twice as wide, u* +- 2 delta (L15), its learning trials' dither clipped into that box
    ("lookpess", "as lookdither, the kick chosen by mean + 1 std of the predicted loss (L8, L11, L14, L15)",
     {"ds_lookahead": 16, "plan_phases": "ds", "explore_noise": 0.5, "look_risk": 1.0}),
    ("lookwidepess", "as lookpess, the kick searched in u* +- 2 delta (L8, L11, L14, L15)",
     {"ds_lookahead": 16, "plan_phases": "ds", "explore_noise": 0.5, "look_risk": 1.0, "look_width": 2.0}),
    # added at 22:20 UTC on 2026-12-19 (session 7) before any closed-loop outcome, for fresh seeds
    # 40-59 beside lookdither and No pMPC: the L14 model's kick choice on 0-15 mm ground loses 0.37 of
    # the 16-step loss to the best of 9 kicks, not reduced by M = 200-400, ensembles, half the data or
    # the feet's height difference as an input, while a replica that does not see the tiles ahead
    # loses only 0.04-0.10 (model_quality.md section 10); with the TDE2 state (rates) as its input the
    # model's regret was 0.21-0.40 on three pilot runs (seeds 20-22, against 0.22-0.78 with the 9-D state)
    ("looktde2", "as lookdither, TDE2 state (with rates) as the kick model's input (L8, L11, L14)",
     {"ds_lookahead": 16, "plan_phases": "ds", "explore_noise": 0.5, "state": "tde2"}),
    # added at 22:48 UTC on 2026-12-19 (session 7) after looktde2's outcome (+2 over lookdither on
    # seeds 40-59) and before any outcome of its own (no pilot): the replica-as-model kick, blind to
    # the tiles, keeps nearly all of the clairvoyant oracle's gain, so a model of the loss from a
    # fuller state should too; the standard state (rates, hip height and speeds, spring deflections)
    # is the fullest of the three. Seeds 40-59, paired with lookdither and No pMPC there
    ("lookstd", "as lookdither, the standard state (16-D) as the kick model's input (L8, L11, L14)",
     {"ds_lookahead": 16, "plan_phases": "ds", "explore_noise": 0.5, "state": "standard"}),
    # added at 08:15 UTC on 2026-12-20 (session 11) before any of its outcomes (no pilot): at the DS
    # states of the evaluation walks of lookdither seeds 40-43 (0-15 mm), the learned kick model picks
    # the box's soft edge u* + delta in 87 % of the states (first written as 91 %, a miscount) and its
    # choice's regret on the replica (0.61) is no smaller than that of always kicking u* + delta (0.58).
    # So: does the learned model do more than a fixed softer kick? The same seeds as nopmpc and
    # lookdither, no learning (ablation L16)
    ("softkick", "u* + delta as the DS kick, u* in SS, no learning (ablation L16)",
     {"control_space": "none", "ustar_kick_offset": 1.0}),
    # added at 08:17 UTC on 2026-12-20 (session 11) before any of its outcomes and before softkick's
    # (no pilot): the same look at lookdither seeds 40-43 found ~90 % of its planned DS kicks in the
    # top quarter of the box (the model's choices sit at u* + delta, the dither is +-0.5 delta), while
    # the replica's best kick lies below that in half of the states; a per-state linear trend of the
    # replica's loss over the kicks would pick with regret 0.34 against the model's 0.61. So the
    # learning trials also draw a quarter of the DS kicks uniformly from the box (L17, epsilon = 0.25)
    ("lookexplore", "as lookdither, a quarter of the learning trials' DS kicks uniform in the box (L8, L11, L14, L17)",
     {"ds_lookahead": 16, "plan_phases": "ds", "explore_noise": 0.5, "look_explore": 0.25}),
    # added at 03:37 UTC on 2026-12-23 (session 12) before any of their outcomes (no pilot): a best-kick
    # ceiling (eed.learning.kick_ceiling) finds that, given the replica's clean 9-kick loss curves at
    # 1 498 DS states of 20 lookdither walks (seeds 40-59, 0-15 mm), no predictor of the curve from the
    # energy state, the sensor frame or the full simulator state picks the kick at a held-out walk's
    # states much better than always kicking u* + delta (regret 0.39-0.46 against 0.43; each state's own
    # quadratic trend: 0.13). So what a kick model can learn there is little more than a bias; is a
    # bias beyond the box (u* + c delta, c > 1) worth more than c = 1? Seeds 0-19 of 0-15 mm ground,
    # paired with No pMPC and softkick there; a measurement of the replica, not a method (L16)
    ("softkick15", "u* + 1.5 delta as the DS kick, u* in SS, no learning (ablation L16)",
     {"control_space": "none", "ustar_kick_offset": 1.5}),
    ("softkick2", "u* + 2 delta as the DS kick, u* in SS, no learning (ablation L16)",
     {"control_space": "none", "ustar_kick_offset": 2.0}),
    ("softkick3", "u* + 3 delta as the DS kick, u* in SS, no learning (ablation L16)",
     {"control_space": "none", "ustar_kick_offset": 3.0}),
)
VALUE = Experiment("value", "Learning adds value? Ours vs No pMPC on the same seeds", tuple(
    Variant(f"{m}-{c}", f"{mlabel}; {clabel}", {**mo, **co})
    for c, clabel, co in VALUE_CONDITIONS for m, mlabel, mo in VALUE_METHODS), checkpoints=(480.0,))
VALUE_TRIALS = 3
"""Evaluation walks per attempt with its final models: the closing evaluation (trial 10 000) and
evaluation trials 10 001, 10 002; their starts are drawn from the attempt's seed, so the variants of
one seed walk from the same starts."""

FIG6_8_VARIANT = Variant("ours", "Ours (energy state, state-aware)", {})
"""Figs. 6 and 8 show runs of our approach (the same runs as Fig. 7's "ours" when --runs points there)."""

EXPERIMENTS = {"fig5": FIG5, "fig7": FIG7, "fig9": FIG9, "fig10": FIG10,
               "fig6": Experiment("fig6", "Fig. 6: actual vs predicted energy state", (FIG6_8_VARIANT,)),
               "fig8": Experiment("fig8", "Fig. 8: swing-leg trajectories early vs late", (FIG6_8_VARIANT,)),
               "value": VALUE}


@dataclass(frozen=True)
class Attempt:
    """One learning run of a sweep."""

    experiment: str
    variant: str
    seed: int
    run_dir: str
    config: LearnConfig


def base_config(experiment: Experiment, samples_s: float, quick: bool) -> dict:
    kw = {"samples_s": samples_s, "target_distance": experiment.target_distance}
    if quick:
        kw.update(samples_s=QUICK["samples_s"], target_distance=QUICK["target_distance"],
                  max_trial_s=QUICK["max_trial_s"])
    return kw


def attempts(experiment: Experiment, runs: Path, n: int, samples_s: float, quick: bool = False,
             variants: tuple[Variant, ...] | None = None) -> list[Attempt]:
    """Seeds ``0..n-1`` of every variant, seed-major (so an interrupted sweep has as many seeds of each)."""
    if n < 1:
        raise ValueError(f"--attempts must be >= 1, got {n}")
    kw = base_config(experiment, samples_s, quick)
    out = []
    for seed in range(n):
        for v in variants or experiment.variants:
            cfg = LearnConfig(**{**kw, **v.overrides, "seed": seed})
            out.append(Attempt(experiment.name, v.name, seed, str(runs / v.name / f"seed_{seed}"), cfg))
    return out


# --- tasks (module-level: they run in worker processes or on Ray nodes) --------------------------------


def is_finished(run_dir: str | os.PathLike) -> bool:
    p = Path(run_dir)
    return (p / "metrics.jsonl").exists() and (p / "summary.json").exists()


def learn_task(run_dir: str, config_json: str) -> dict:
    """Run (or resume, or skip if finished) one attempt; returns its summary (``Learner.run()``)."""
    from eed.learning.mbrl import Learner
    from eed.learning.rundir import RunDir

    path = Path(run_dir)
    config = LearnConfig.from_json(config_json)
    if is_finished(path):
        saved = RunDir(path).config()
        if saved != config:
            raise ValueError(f"{path} holds a finished run with another config:\n{saved}\nwanted:\n{config}")
        return json.loads((path / "summary.json").read_text())
    resume = (path / "config.json").exists()
    learner = Learner(config, RunDir(path), progress=False, resume=resume)
    summary = learner.run()
    if not (path / "summary.json").exists():  # a Learner that does not write it itself
        (path / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def cumulative_samples(metrics: list[dict]) -> list[float]:
    """Cumulative sample duration (s) at the end of each trial."""
    total, out = 0.0, []
    for row in metrics:
        total += float(row.get("samples_s") or 0.0)
        out.append(total)
    return out


def checkpoint_trial(metrics: list[dict], d: float) -> int | None:
    """Index of the trial in which the cumulative samples first reach ``d`` (None: never)."""
    for i, c in enumerate(cumulative_samples(metrics)):
        if c >= d - 1e-9:
            return i
    return None


def _cache(run_dir: str, name: str) -> Path:
    return Path(run_dir) / "reproduce" / f"{name}.json"


def evaluate_task(run_dir: str, trial: int | None, n: int, overrides_json: str, cache_name: str,
                  seed_offset: int = 10_000) -> dict:
    """Evaluate the models saved after ``trial`` (None: the final models) of a finished run in ``n``
    fresh trials without learning (evaluation trials ``seed_offset ...``; 10 000 is the closing
    evaluation's), under the run's config with ``overrides`` (e.g. another speed); cached in
    ``<run_dir>/reproduce/<cache_name>.json``."""
    from eed.learning.cli_evaluate import load_models
    from eed.learning.mbrl import evaluate_models, make_env
    from eed.learning.rundir import RunDir

    cache = _cache(run_dir, cache_name)
    if cache.exists():
        return json.loads(cache.read_text())
    rd = RunDir(run_dir)
    config = dataclasses.replace(rd.config(), **json.loads(overrides_json))
    models = load_models(rd, trial)
    if not models and config.control_space != "none":
        raise FileNotFoundError(f"{run_dir}: no models saved for trial {trial}")
    result = evaluate_models(config, models, make_env(config), n=n, seed_offset=seed_offset)
    if "success_rate" not in result:
        result["success_rate"] = float(result["success"])
        result["distances_m"] = [result["distance_m"]]
    result.update(trial=trial, n=n, overrides=json.loads(overrides_json))
    cache.parent.mkdir(parents=True, exist_ok=True)
    tmp = cache.with_name(cache.name + ".tmp")
    tmp.write_text(json.dumps(result))
    os.replace(tmp, cache)
    return result


def has_trial_models(run_dir: str | os.PathLike, trial: int) -> bool:
    m = Path(run_dir) / "models"
    return any((m / f"trial_{trial:04d}_{ph}.npz").exists() for ph in ("ds", "ss"))


def read_metrics(run_dir: str | os.PathLike) -> list[dict]:
    from eed.learning.rundir import RunDir

    return RunDir(run_dir).metrics()


def read_summary(run_dir: str | os.PathLike) -> dict | None:
    f = Path(run_dir) / "summary.json"
    return json.loads(f.read_text()) if f.exists() else None
