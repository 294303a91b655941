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
    retired: str = ""
    """The retired options (deviation rows) it uses: its measured rows are kept, it runs no more."""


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

# Does learning add value? Ours vs No pMPC on the same seeds in three harder conditions (fixed before
# any outcome of the sweep was seen) and on flat ground. Not a figure of the paper; each method was
# registered with its expected effect before its sweep.
VALUE_CONDITIONS = (
    ("v0.7", "v_p = 0.7 m/s", {"speed": "0.7"}),
    ("rough15", "0-15 mm terrain (10 m walks, as Fig. 9)", {"terrain": "rough15", "target_distance": 10.0}),
    ("damp3", "springs damped 3x less (0.468 N m s/rad)", {"spring_damping": 0.468}),
    ("flat", "flat ground, default replica (the 90 % target)", {}),
)
_LOOK = {"ds_lookahead": 16, "plan_phases": "ds"}
_LOOKDITHER = {**_LOOK, "explore_noise": 0.5}
VALUE_METHODS = (
    ("nopmpc", "No pMPC (u* applied)", {"control_space": "none"}),
    ("ours", "Ours (paper-faithful)", {}),
    ("fixed", "Ours, --fit fixed-lengthscales (L7)", {"fit": "fixed-lengthscales"}),
    ("tde2ss", "TDE2 state, planning in SS only (L8)", {"state": "tde2", "plan_phases": "ss"}),
    ("torso", "Ours + support-hip control and torso term (L12, L13)",
     {"ss_torso_control": True, "ss_torso_weight": 1.0}),
    ("tde2sstorso", "TDE2, SS only, + support-hip control and torso term (L8, L12, L13)",
     {"state": "tde2", "plan_phases": "ss", "ss_torso_control": True, "ss_torso_weight": 1.0}),
    ("look", "DS kick from the learned 16-step loss model, u* in SS (L8, L14)", _LOOK),
    ("lookdither", "as look, learning trials' kicks dithered by +-0.5 delta (L8, L11, L14)", _LOOKDITHER),
    ("lookdither24", "as lookdither with a 24-step (600 ms) lookahead (L8, L11, L14)",
     {**_LOOKDITHER, "ds_lookahead": 24}),
    ("lookfull", "as lookdither, the kick searched over the actuator range (L8, L11, L14, 'full')",
     {**_LOOKDITHER, "control_space": "full"}),
    ("lookpess", "as lookdither, the kick chosen by mean + 1 std of the predicted loss (L8, L11, L14, L15)",
     {**_LOOKDITHER, "look_risk": 1.0}),
    ("lookwidepess", "as lookpess, the kick searched in u* +- 2 delta (L8, L11, L14, L15)",
     {**_LOOKDITHER, "look_risk": 1.0, "look_width": 2.0}),
    ("looktde2", "as lookdither, TDE2 state (with rates) as the kick model's input (L8, L11, L14)",
     {**_LOOKDITHER, "state": "tde2"}),
    ("lookstd", "as lookdither, the standard state (16-D) as the kick model's input (L8, L11, L14)",
     {**_LOOKDITHER, "state": "standard"}),
    ("softkick", "u* + delta as the DS kick, u* in SS, no learning (ablation L16)",
     {"control_space": "none", "ustar_kick_offset": 1.0}),
    ("lookexplore", "as lookdither, a quarter of the learning trials' DS kicks uniform in the box (L8, L11, L14, L17)",
     {**_LOOKDITHER, "look_explore": 0.25}),
    ("softkick15", "u* + 1.5 delta as the DS kick, u* in SS, no learning (ablation L16)",
     {"control_space": "none", "ustar_kick_offset": 1.5}),
    ("softkick2", "u* + 2 delta as the DS kick, u* in SS, no learning (ablation L16)",
     {"control_space": "none", "ustar_kick_offset": 2.0}),
    ("softkick3", "u* + 3 delta as the DS kick, u* in SS, no learning (ablation L16)",
     {"control_space": "none", "ustar_kick_offset": 3.0}),
)
"""(name, label, LearnConfig fields) of every method of the value sweep."""
VALUE_RETIRED = {"fixed": "L7", "torso": "L12, L13", "tde2sstorso": "L12, L13", "lookpess": "L15",
                 "lookwidepess": "L15", "lookexplore": "L17"}
"""Methods whose options are retired: their committed rows are kept and shown, they run no more."""
VALUE = Experiment("value", "Learning adds value? Ours vs No pMPC on the same seeds", tuple(
    Variant(f"{m}-{c}", f"{mlabel}; {clabel}", {**mo, **co}, retired=VALUE_RETIRED.get(m, ""))
    for c, clabel, co in VALUE_CONDITIONS for m, mlabel, mo in VALUE_METHODS), checkpoints=(480.0,))
VALUE_TRIALS = 3
"""Evaluation walks per attempt with its final models: the closing evaluation (trial 10 000) and
evaluation trials 10 001, 10 002; their starts are drawn from the attempt's seed, so the variants of
one seed walk from the same starts."""

# Value against command latency (issue: the paper's control loop). Methods and their expected success
# at 15 ms, registered before the sweep: No pMPC 0 % (0/10 starts measured), u* + predictor ~100 %
# (10/10 starts), standard pMPC <= 10 %, ours (timing-aware, paper-faithful) <= 20 % (0 of 2 seeds),
# ours with the predictor frame and a first trial near u* (L19, L20) 30-60 % at 120 s (1 of 2 seeds).
# The predicted phase switch (L23), registered before its sweep: u* + predictor + L23 8-10/10 at
# 15 ms, 2-6/10 at 20 ms, 0-3/10 at 25 ms (u* + predictor: 8/10, 0/10, 0/10; its falls at 20 ms are
# the trailing foot touching down behind the hip after a flight, the lift-off met late); the best
# option set + L19 + L20 + L23 6-9/10 at 15 ms, 2-6/10 at 20 ms. The learned switch (L24), registered
# before its sweep (one seed seen: u* + predictor + L24 at 20 ms, seed 0, 60 s, walked its
# evaluation): u* + predictor + L24 5-8/10 at 15 ms, 2-6/10 at 20 ms, 0-2/10 at 25 ms (a perfect
# switch predictor, at t + d: 0/10, 5/10, 2/10; the next frame's phase at d = 15 ms, t + 24 ms: 7/10);
# the best option set + L19 + L20 + L24 the same. The fixed DS duration (L25) is the hand-made control
# of L24, added after L24's result: its walks from the closing-evaluation starts were measured with
# scripts/switch_oracle.py (--phase ds-steps) before this variant ran: 18/20 at 15 ms, 13/20 at 20 ms.
# The best option set + L19 + L20 + L25, registered before its sweep: 6-9/10 at 15 ms, 2-6/10 at
# 20 ms (with L24 instead: 5/10, 0/10).
# The learned frame predictor (L26), registered before its sweep. Measured first: u* + predictor with
# the replica's own frame and phase at t + d walks 9/10 at 15, 20 and 25 ms (switch_oracle.py --frame
# true), with its positions but the measured rates 8/10 at 25 ms; a per-phase ridge model of the
# frame at t + d, fitted on 395 s of u* + predictor + L25 trials of other seeds at 25 ms, walked 8/10
# with L25 (positions only: 1/10). Expected at 120 s: u* + L26 + L25 5-9/10 at 25 ms, 6-10/10 at
# 20 ms, 7-10/10 at 15 ms; with L24 instead of L25 the same at 20-25 ms. Its hand-made control, the
# frame at constant acceleration (L27, nothing learned): 0-3/10 at 25 ms, 0-6/10 at 20 ms.
# Measured (120 s, seeds 0-9): u* + L26 + L25 8/10, 6/10, 3/10 at 15, 20, 25 ms; + L24 0/10, 5/10 at
# 20, 25 ms; L27 + L25 9/10, 3/10, 0/10; 480 s at 25 ms: L26 + L25 7/10, L26 + L24 2/10. The 0 ms
# best option set + L20 + L26 + L25, registered before its sweep: 2-6/10 at 25 ms and 3-7/10 at 20 ms
# after 120 s (on top of L19 + L25 its learned kick cost 3-4 of 10 seeds).
# Seeds 10-19 of u* + L26 + L25 at 25 ms, 480 s: 2/10 (9/20). With the replica's own frame, L25
# walks 15/20 at 25 ms and the replica's own phase 18/20: L25 falls at 0.1-0.7 m on the starts of
# seeds 4, 8, 9, 12, 14, where the learned frame falls too. The phase the paper's rule reads in the
# learned frame's predicted foot forces at t + d (L28, the frame model given the forces as outputs),
# registered before its sweep: u* + L26 + L28 at 25 ms 4-8/10 after 120 s, 6-9/10 after 480 s (10
# seeds); at 20 ms 4-8/10 after 120 s. Measured: 0/10 at 25 ms, 2/10 at 20 ms (120 s; its forces
# are 15-30 N off). With the learned frame of a 480 s run and the replica's own phase, u* walks 17/20
# at 25 ms; with the replica's lift-off alone 13/20, its touchdown alone 0/20, L24's lift-off 5/20: at
# one period the lift-off is what is missing. L24's classifier given the support leg's state at t + d
# from the learned frame (L29) catches 4232 of 4676 lift-offs with 281 false in 5599 DS steps, against
# 3557 and 833 without (the logs of 3 + 3 runs; scripts/liftoff_features.py, written after the
# registration, measures 4267 of 4667 with 291 false, 3427 and 736 without). Registered before its
# sweep: u* + L26 + L29 at 25 ms 6-9/10 after 480 s, 3-7/10 after 120 s.
# L24's lift-off read at P > 0.15, L23's touchdown in the learned frame (L30), registered before its
# sweep. Measured first (switch_oracle.py, closing-evaluation starts of seeds 0-19, 25 ms, the
# learned frame of one 480 s run): the replica's own phase 17/20, its lift-off always one period
# early 14/20, always one period late 0/20, whence the threshold 3 / (3 + 17). With the frame and
# L24 models of the 480 s runs of u* + L26 + L24 (seeds 0-3), this decision walks 11 (at P > 0.2;
# at 0.15, measured after the sweep had started, 14), 14, 19, 15 of 20 (at one half 1, 13, 1, 11). Expected, u* + L26 + L30, seeds 0-19: at 25 ms 10-16/20 after
# 480 s, 4-12/20 after 120 s; at 20 ms 12-18/20 after 480 s; at 15 ms 16-20/20 after 120 s.
# Measured: 8/20 at 25 ms after 480 s. Its classifier, fitted on its own trials, learns lift-offs its
# early swings made (in the last trials 37 % of the DS phases got no kick, under L24 16 %): with the
# learned frame of its seed-0 run, its own classifier walks 8/20 starts, L24's of seed 0 16/20.
# The learning trials as L24, the evaluations as L30 (L31), registered before its sweep. Measured
# first (switch_oracle.py --liftoff-threshold 0.15, the closing-evaluation starts of seeds 0-19):
# the models of the 480 s runs of u* + L26 + L24 at 25 ms, seeds 0-9, read as L30, walk 14, 14, 19,
# 15, 18, 14, 16, 15, 11, 19 of 20 starts (155/200), and their own closing-evaluation starts 5/10;
# L31's learning trials are those runs' (seeds 0-9 repeat them). Expected, u* + L26 + L31 at 25 ms:
# after 480 s seeds 0-9 5/10 (as measured), seeds 10-19 5-9/10; after 120 s 3-9/20.
# Measured at 25 ms: 15/20 after 480 s (14/20 after 120 s); its runs' models walk 141 of 200 starts
# (scripts/many_starts.py, 10 each). Its seeds 0-9 did not repeat those runs bit for bit (they part
# at trial 3-4 by 1e-14; those runs predate 93635b0 and 25c80aa). Registered before its sweep at 20 ms (where L25 alone walks
# 13/20, L26 + L25 14/20, L26 + L24 0/10 after 120 s, its touchdowns read by the classifier; L30's
# threshold was derived at 25 ms): u* + L26 + L31 at 20 ms 10-17/20 after 480 s.
# Measured at 20 ms: 13/20 after 480 s (14/20 after 120 s), as L25 alone.
# The paper's planner on top of L26 + L31 (the 0 ms best option set + L20 + L26 + L31), registered
# before its sweep: on top of L26 + L25 it walked 1/10 at 25 ms after 120 s, where L26 + L25 walked
# 3/10 on the same seeds; expected 2-6/10 at 25 ms after 120 s (seeds 0-9).
# Measured: 5/10 after 120 s (u* + L26 + L31's models after 120 s on the same seeds: 9/10).
# Registered before its 480 s sweep: 3-7/10 at 25 ms after 480 s (seeds 0-9).
# Measured: 4/10 after 480 s (its models after 120 s 7/10; u* + L26 + L31 on the same seeds 7/10).
# The figure's empty cells (issue item 4: every latency for the baselines, ours and the best option
# set), registered before their sweeps, seeds 0-9 unless said. The best option set at 20-25 ms is
# u* + L26 + L31; at d = 0 L26 and L31 do nothing (the agent reads the latest frame and phase), so
# its row there is No pMPC's by construction. Expected: u* + L26 + L31 after 480 s (and its models
# after 120 s) 10/10 at 0 ms, 8-10/10 at 5 and 10 ms, 16-20/20 at 15 ms (seeds 0-19; L26 + L25
# walks 19/20). Ours (paper-faithful), 480 s runs: 3-8/10 at 5 ms, 0-4/10 at 10 ms (No pMPC 7/10,
# 2/10; ours 16/20 at 0 ms, 0/10 at 15 ms). Ours, 120 s runs only (a 480 s run that keeps falling
# costs ~375 s of wall time): 0-1/10 at 20 and 25 ms. Standard pMPC, 120 s runs: 0-2/10 at 0, 5 and
# 10 ms, 0-1/10 at 20 and 25 ms (Fig. 7: 3-17 % at 0 ms; 0/10 at 15 ms).
# Measured: u* + L26 + L31 after 480 s 10/10, 10/10, 10/10, 18/20 (after 120 s 10/10, 10/10, 9/10,
# 18/20); ours 3/10 at 5 ms, 0/10 at 10 ms (480 s), 0/10 at 20 and 25 ms (120 s); standard pMPC 0/10 at
# 5 and 10 ms, 0, 20 and 25 ms not run.
# The horizon (L32), registered before its sweeps. Measured first, with the replica as the model
# (python -m eed.studies.oracle --terrain flat --latency 15 --predict constant-rate --phases ss
# --candidates 5 --follow-support, closing-evaluation starts of seeds 0-4): the swing planned by Eq.
# (23) over H = 3 falls on 4 of 4 starts where u* + predictor walks; over H = 8 it walks those 4 (and
# reaches 12.6 m on seed 4, where u* + predictor falls at 3.3 m). So under a latency a 75 ms horizon,
# not the loss, is what made planning fall. Expected, seeds 0-9, 120 s of samples: ours with the SS
# planned over H = 8 and u* in DS + L19 + L20 (ours-ss8-pred) 2-7/10 at 15 ms (ours + L19 + L20
# 2/10, u* + predictor 8/10 on these seeds; the learned SS model's response to the swing controls has
# the right sign in 50-84 % of states, model_quality.md); u* + L26 + L31 with the SS planned over H =
# 8 (lframe-lswe-ss8) 3-8/10 at 25 ms (u* + L26 + L31's models after 120 s 9/10 on these seeds; the
# DS planner on top 5/10) and 6-10/10 at 15 ms.
# Measured (120 s, seeds 0-9): ours-ss8-pred 2/10 at 15 ms, lframe-lswe-ss8 3/10 at 25 ms and 2/10
# at 15 ms (u* + L26 + L31's models after 120 s 10/10 on these seeds). The replica-as-model oracle over all 10 starts: H = 8 7/10, H = 3 0/10, u* + predictor 8/10.
# Model or search? (the two differences between the oracle and L32), registered before its sweep.
# Measured first (eed diagnose RUN --sensitivity, its truth now taken over L18's window; seed 0 of
# ours-ss8-pred at 15 ms): the 9-D model's answer of the swing leg to its own controls has the right
# sign in 99-100 % of SS states (rel. err 0.31 / 0.54, as at 0 ms), but the couplings do not: the
# torso theta_T 35 %, E_T 12-36 % (30-50x too large), phi_swg to psi_swg_dot 38 %. Over H = 8 the
# couplings compound. (Measured again after the sweep had started, once the probe's step after the
# window held the unperturbed control: rel. err 0.41 / 0.60, theta_T 35-36 %, E_T 13-36 % and
# 60-90x, phi_swg to psi_swg_dot 38 %.) The standard state (Eq. 31, with rates) got the cross answer psi^w_swg / phi_dot_swg
# right in 95-99 % of states at 0 ms, TDE2 (Eq. 32) in 50-80 %, the 9-D state in 1-91 %
# (model_quality.md). Same planner, same search, another model: expected, seeds 0-9, 120 s, 15 ms,
# ours-ss8-pred with the standard state (ours-ss8-pred-std) 2-7/10, with TDE2 (ours-ss8-pred-tde2)
# 2-6/10 (ours-ss8-pred 2/10, the oracle 7/10, u* + predictor 8/10). Read: >= 6/10 says the energy
# state's model is what costs the walks; <= 3/10 says the model of the state alone is not (the
# search, or what Eq. (23) asks over 200 ms).
# Measured: 2/10 and 2/10. Over 8 steps the SS models' gradient of Eq. (23) points the replica's way
# in a median 35 % (standard) and 68 % (TDE2) of states, over 3 steps 99 % and 94 %
# (eed diagnose RUN --plan-gradient).
# The figure's remaining baseline cells, registered before their sweeps (seeds 0-9, 120 s): standard
# pMPC at 0, 20 and 25 ms as registered above (0-2/10, 0-1/10, 0-1/10); u* + predictor at 0 ms 10/10
# (its lead is 0: it is No pMPC by construction). And ours (paper-faithful) at 15 ms after 480 s:
# 0-1/10 (0/10 after 120 s; 3/10 at 5 ms and 0/10 at 10 ms after 480 s).
# Measured: standard pMPC 0/10, 0/10, 0/10; u* + predictor at 0 ms 10/10 (No pMPC's runs to the
# last digit); ours at 15 ms after 480 s 0/10.
_PREDICTOR = {"control_space": "none", "predict": "constant-rate"}
"""u* + predictor: u* from the frame extrapolated by the latency (L19), nothing learned."""
_LFRAME = {"control_space": "none", "predict": "learned"}
"""u* from the learned frame (L26), nothing planned."""
_BEST_PRED = {"ds_lookahead": 16, "plan_phases": "ds", "explore_noise": 0.5, "predict": "constant-rate",
              "explore_width": 0.25}
"""The option set that walks 20/20 at 0 ms (L14 H_L = 16, L8 ds, L11 0.5) + L19, L20."""
LATENCY_METHODS = (
    ("nopmpc", "No pMPC (u* from the latest frame)", {"control_space": "none"}),
    ("predictor", "u* + predictor (frame extrapolated by the latency, nothing learned)",
     _PREDICTOR),
    ("standard-pmpc", "Standard pMPC (full actuator range)", {"control_space": "full"}),
    ("ours", "Ours (timing-aware, paper-faithful)", {}),
    ("ours-pred", "Ours + predictor frame + first trial near u* (L19, L20)",
     {"predict": "constant-rate", "explore_width": 0.25}),
    ("ours-fl", "Ours, command in flight as a model input (L21)", {"transitions": "in-flight"}),
    ("ours-fl-pred", "Ours, command in flight as a model input + L19, L20",
     {"transitions": "in-flight", "predict": "constant-rate", "explore_width": 0.25}),
    ("ours-lag", "Ours, samples from when the servo answers (L22, tau = 9 ms)", {"servo_lag": 9.0}),
    ("ours-lag-pred", "Ours + L19, L20, L22 (tau = 9 ms)",
     {"servo_lag": 9.0, "predict": "constant-rate", "explore_width": 0.25}),
    ("best-pred", "Ours with the 0 ms best option set (L14 H_L = 16, L8 ds, L11 0.5) + L19, L20",
     _BEST_PRED),
    ("ours-fl-dither", "Ours, command in flight as a model input + L19, L20, L11 (dither 0.25)",
     {"transitions": "in-flight", "predict": "constant-rate", "explore_width": 0.25, "explore_noise": 0.25}),
    ("predictor-sw", "u* + predictor + predicted phase switch (L19, L23; nothing learned)",
     {**_PREDICTOR, "predict_switch": "constant-rate"}),
    ("best-pred-sw", "Ours with the 0 ms best option set + L19, L20, L23 (predicted phase switch)",
     {**_BEST_PRED, "predict_switch": "constant-rate"}),
    ("predictor-lsw", "u* + predictor + learned phase switch (L19, L24; only the switch is learned)",
     {**_PREDICTOR, "predict_switch": "learned"}),
    ("predictor-dsd", "u* + predictor + a fixed DS duration (L19, L25: lift-off from the 2nd DS step; nothing learned)",
     {**_PREDICTOR, "predict_switch": "ds-duration"}),
    ("best-pred-dsd", "Ours with the 0 ms best option set + L19, L20, L25 (a fixed DS duration)",
     {**_BEST_PRED, "predict_switch": "ds-duration"}),
    ("best-pred-lsw", "Ours with the 0 ms best option set + L19, L20, L24 (learned phase switch)",
     {**_BEST_PRED, "predict_switch": "learned"}),
    ("lframe-dsd", "u* + learned frame predictor + a fixed DS duration (L26, L25; the frame's dynamics learned)",
     {**_LFRAME, "predict_switch": "ds-duration"}),
    ("lframe-lsw", "u* + learned frame predictor + learned phase switch (L26, L24)",
     {**_LFRAME, "predict_switch": "learned"}),
    ("accel-dsd", "u* + frame at constant acceleration + a fixed DS duration (L27, L25; nothing learned)",
     {"control_space": "none", "predict": "constant-acceleration", "predict_switch": "ds-duration"}),
    ("lframe-fsw", "u* + learned frame predictor, the phase read in its predicted foot forces (L26, L28)",
     {**_LFRAME, "predict_switch": "frame"}),
    ("lframe-lfsw", "u* + learned frame predictor + learned phase switch given the learned frame (L26, L29)",
     {**_LFRAME, "predict_switch": "learned-frame"}),
    ("lframe-clo", "u* + learned frame predictor + learned lift-off at P > 0.15 (L26, L30)",
     {**_LFRAME, "predict_switch": "learned-liftoff"}),
    ("lframe-lswe", "u* + learned frame predictor + learned switch, read as L30 in the evaluations (L26, L31)",
     {**_LFRAME, "predict_switch": "learned-liftoff-eval"}),
    ("best-lframe-dsd", "Ours with the 0 ms best option set + L20, L26, L25 (learned frame, fixed DS duration)",
     {**_BEST_PRED, "predict": "learned", "predict_switch": "ds-duration"}),
    ("best-lframe-lswe", "Ours with the 0 ms best option set + L20, L26, L31 (learned frame, learned lift-off read early)",
     {**_BEST_PRED, "predict": "learned", "predict_switch": "learned-liftoff-eval"}),
    ("ours-ss8-pred", "Ours, the swing planned over H = 8, u* in DS + L19, L20 (L8 ss, L32)",
     {"plan_phases": "ss", "horizon": 8, "predict": "constant-rate", "explore_width": 0.25}),
    ("ours-ss8-pred-std", "Ours with the standard state (Eq. 31), the swing over H = 8, u* in DS + L19, L20",
     {"plan_phases": "ss", "horizon": 8, "predict": "constant-rate", "explore_width": 0.25, "state": "standard"}),
    ("ours-ss8-pred-tde2", "Ours with the TDE2 state (Eq. 32), the swing over H = 8, u* in DS + L19, L20",
     {"plan_phases": "ss", "horizon": 8, "predict": "constant-rate", "explore_width": 0.25, "state": "tde2"}),
    ("lframe-lswe-ss8", "u* + L26 + L31, the swing planned over H = 8 (L8 ss, L32, L20)",
     {**_LFRAME, "control_space": "state-aware", "plan_phases": "ss", "horizon": 8,
      "predict_switch": "learned-liftoff-eval", "explore_width": 0.25}),
)
"""(name, label, LearnConfig fields) of each method of the latency figure."""
LATENCIES_MS = (0.0, 5.0, 10.0, 15.0, 20.0, 25.0)
LATENCY = Experiment("latency", "Success against command latency (flat ground, 20 m)", tuple(
    Variant(f"{m}-d{d:g}", f"{label}; d = {d:g} ms", {**mo, "command_latency": d})
    for d in LATENCIES_MS for m, label, mo in LATENCY_METHODS), checkpoints=(120.0, 480.0))

FIG6_8_VARIANT = Variant("ours", "Ours (energy state, state-aware)", {})
"""Figs. 6 and 8 show runs of our approach (the same runs as Fig. 7's "ours" when --runs points there)."""

EXPERIMENTS = {"fig5": FIG5, "fig7": FIG7, "fig9": FIG9, "fig10": FIG10,
               "fig6": Experiment("fig6", "Fig. 6: actual vs predicted energy state", (FIG6_8_VARIANT,)),
               "fig8": Experiment("fig8", "Fig. 8: swing-leg trajectories early vs late", (FIG6_8_VARIANT,)),
               "value": VALUE, "latency": LATENCY}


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
             variants: tuple[Variant, ...] | None = None, latency: float | None = None) -> list[Attempt]:
    """Seeds ``0..n-1`` of every variant, seed-major (so an interrupted sweep has as many seeds of each);
    ``latency`` (ms) sets every attempt's command latency."""
    if n < 1:
        raise ValueError(f"--attempts must be >= 1, got {n}")
    kw = base_config(experiment, samples_s, quick)
    if latency is not None:
        kw["command_latency"] = float(latency)
    asked = [v for v in variants or () if v.retired]
    if asked:
        from eed.learning.config import RETIRED_AT

        raise ValueError(f"{', '.join(v.name for v in asked)}: uses retired options ({asked[0].retired}); "
                         f"its measured rows stay in {experiment.name}.csv, its code is at commit {RETIRED_AT}")
    out = []
    for seed in range(n):
        for v in [v for v in variants or experiment.variants if not v.retired]:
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
    from eed.options import controls

    path = Path(run_dir)
    config = LearnConfig.from_json(config_json)
    if is_finished(path):
        saved = RunDir(path).config()
        if saved != config:
            raise ValueError(f"{path} holds a finished run with another config:\n{saved}\nwanted:\n{config}")
        return json.loads((path / "summary.json").read_text())
    resume = (path / "config.json").exists()
    learner = Learner(config, RunDir(path), progress=False, resume=resume, controls=controls(config))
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
    from eed.learning.mbrl import evaluate_models, load_models, make_env
    from eed.learning.rundir import RunDir
    from eed.options import controls

    cache = _cache(run_dir, cache_name)
    if cache.exists():
        return json.loads(cache.read_text())
    rd = RunDir(run_dir)
    config = dataclasses.replace(rd.config(), **json.loads(overrides_json))
    source = controls(config)
    models = load_models(rd, source, trial)
    if not models and config.control_space != "none":
        raise FileNotFoundError(f"{run_dir}: no models saved for trial {trial}")
    result = evaluate_models(config, models, make_env(config), n=n, seed_offset=seed_offset, controls=source)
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
    """Whether the run saved models after ``trial``: DS / SS models or a control source's own (a run
    of u* + predictor with the learned switch, L24, saves only ``switch``)."""
    return any((Path(run_dir) / "models").glob(f"trial_{trial:04d}_*.npz"))


def read_metrics(run_dir: str | os.PathLike) -> list[dict]:
    from eed.learning.rundir import RunDir

    return RunDir(run_dir).metrics()


def read_summary(run_dir: str | os.PathLike) -> dict | None:
    f = Path(run_dir) / "summary.json"
    return json.loads(f.read_text()) if f.exists() else None
