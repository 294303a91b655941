# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 10 · Diagnosing a replication: what the model knows, how trials fail, what a perfect model adds
#
# When a replication does not reach the paper's numbers, the questions are the order of work:
# measure the model before tuning the planner. `eed/studies` holds the diagnostic studies that ask
# them; the method (`eed/learning`, tutorial 08) imports none of them. Each study also runs from the
# command line (`eed diagnose DIR ...`, `python -m eed.studies.<name>`).
#
# **You will learn**
#
# 1. whether a learned model gets the *response to the control* right, against the replica's own
#    derivative (`eed.studies.sensitivity`);
# 2. how the trials fail, read from the step logs (`eed.studies.falls`), and what a planner with a
#    *perfect* model could add (`eed.studies.oracle`);
# 3. whether a model ranks the controls as the replica does (`eed.studies.lookahead_check`), and
#    whether anything per state could be learned at all (`eed.studies.kick_ceiling`).
#
# ## 1. A short run to diagnose
#
# Any saved run works (`eed learn --out DIR`); here a short one of the paper's method, as in tutorial 08.

# %%
import shutil
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from eed import states
from eed.learning.config import LearnConfig
from eed.learning.mbrl import Learner, load_models
from eed.learning.rundir import RunDir
from eed.options.lookahead import LookaheadModel, lookahead_data
from eed.planner import fast
from eed.studies import falls, sensitivity

from _figures import FAST, save

config = (LearnConfig(samples_s=10.0, target_distance=3.0, n_frequencies=50, seed=0) if FAST
          else LearnConfig(samples_s=120.0, target_distance=20.0, seed=0))
fast.warm_up()
run_dir = Path("runs") / "tutorial-10"
if run_dir.exists():
    shutil.rmtree(run_dir)  # this tutorial's own run of last time
summary = Learner(config, RunDir(run_dir), progress=False).run()
out = RunDir(run_dir)
print(f"{len(summary['trials'])} trials, {summary['samples_s']:.1f} s of samples; evaluation: {summary['evaluation']}")

# %% [markdown]
# ## 2. Does the model know what the controls do?
#
# The planner chooses $u$ by following the model's *response to the control*, $\partial x_{t+1}/\partial u_t$ at a fixed
# state. A model can predict the next state well on the data and still get this wrong: in closed-loop
# data $u$ is almost a function of $x$ ($u = u^*(x)$ plus a small planned or exploratory part), so a
# flexible model may explain a change by either. `eed.studies.sensitivity` measures the derivative
# against the truth: it copies the MuJoCo state, steps it once with $u \pm \varepsilon$, and compares the central
# difference with the model's, along a trial driven by $u^*$ (`eed diagnose DIR --sensitivity` does the
# same for any saved run). Measured on the 120 s runs
# (`papers/kuo2023_eed/model_quality.md#does-the-model-get-the-effect-of-the-controls-right`): with the paper's 9-D energy state, the sign of $\partial\phi_\mathrm{swg}/\partial\dot\phi_\mathrm{swg}$
# is right in only 50-84 % of the states, and the DS model's response of the energy sum to the kick has
# the wrong sign in most states, while a state with the swing leg's rates (TDE2) gets the swing
# response right in 99-100 %. Here, on this run's models:

# %%
models = load_models(out)
probe_options = sensitivity.SensitivityOptions(steps=200 if FAST else 1200)
pairs = sensitivity.probe(config, models, probe_options)
names = states.STATE_FORMULATIONS[config.state].names()
fig, axes = plt.subplots(1, len(pairs), figsize=(5 * len(pairs), 3.6), squeeze=False)
for ax, (phase, (J_true, J_model)) in zip(axes[0], pairs.items()):
    d = names.index("phi_swg" if phase == "SS" else "E_R")
    ax.plot(J_true[:, d, 0], J_model[:, d, 0], "o", ms=3)
    lim = np.max(np.abs(np.r_[J_true[:, d, 0], J_model[:, d, 0]])) * 1.1
    ax.plot([-lim, lim], [-lim, lim], "k--", lw=0.8, label="model = truth")
    ax.axhline(0, color="0.7", lw=0.5), ax.axvline(0, color="0.7", lw=0.5)
    ax.set_xlabel(f"replica: d {names[d]}' / d {sensitivity.CONTROL_NAMES[phase][0]}")
    ax.set_ylabel("model")
    ax.set_title(f"{phase}: {len(J_true)} states", fontsize=10)
    ax.legend(fontsize=7)
    for row in sensitivity.summarise(J_true, J_model, names, sensitivity.CONTROL_NAMES[phase])[:4]:
        print(f"{phase} {row['dim']:8s}/{row['control']:12s} truth {row['true_median']:+.4f}  "
              f"model {row['model_median']:+.4f}  sign agrees {row['sign_agreement']:.0%}")
fig.tight_layout()
save(fig, "tutorial_08_sensitivity")
# the replica's swing leg follows its own command within one step, by less than u * dt (servo lag)
if "SS" in pairs:
    J_ss = pairs["SS"][0][:, names.index("phi_swg"), 0]
    assert 0.0 < np.median(J_ss) < 0.025

# %% [markdown]
# ## 3. How do the trials fail, and would a perfect model help?
#
# The termination rules say *that* a trial failed, not how. `eed.studies.falls` (`eed diagnose DIR
# --falls`) reads the step logs of every failed trial: when the torso pitch and the hip height left their
# walking ranges, where the swing foot was at the last touchdown, and whether the robot was airborne
# (the support foot unloaded too) in the SS phase before it. Over the 880 failed learning trials of the
# value sweep (`papers/kuo2023_eed/results.md#how-the-trials-fail`), 93 % start the same way: the kick throws
# the body into a short flight, the trailing foot -- just lifted, still behind the hip -- touches the
# ground first about 4 steps after lift-off, the force rule of Sec. IV-C1 reads that as a landing, and
# the robot collapses within a few tenths of a second.
#
# Is that something a better model could fix? `python -m eed.studies.oracle` plans with *the replica
# itself* as the model: at every DS step it simulates each candidate kick on a copy of the MuJoCo state
# and applies the one with the smallest Eq. (21) loss over H = 3 steps. On the same 30 starts of 0-15 mm
# ground it walked 6/30 where u* alone walked 11/30 (choosing the swing controls the same way by
# Eq. 23: 1/30): minimising the paper's losses perfectly over H = 3 steps does not keep the robot on
# the ground. Scored over 16 steps (400 ms) across the lift-off, on whichever leg supports, the same DS
# oracle walks 23/30: the value is there for a model that can predict across the phase switch. (It takes
# a few minutes, so it is not run here.) The failures of this run, if it has any:

# %%
failures = falls.run_failures(out.path)
print(falls.format_failures(failures) if failures else "this run had no failed trial (fall or back)")
summary_f = falls.summary(failures)
assert summary_f["failures"] == len(failures) and summary_f["torso_over"] <= len(failures)

# %% [markdown]
# ## 4. A model that predicts across the lift-off (option L14)
#
# The paper's DS model predicts DS states, measured with the DS support leg; it cannot say what a kick
# does after the lift-off, where the oracle found the value. `eed learn --ds-lookahead 16` learns that
# directly: `eed.options.lookahead` turns every DS step $t$ of the trial logs into an input
# $[x_t, u_t]$ and the 16 step losses $-\exp(-|E^* - \mathbf 1^\top \mathbf E_{t+k}|)$, $k = 1..16$, each measured on the
# leg that supports step $t+k$, and fits one LGM-FF to them; the kick is the best of 25 in the
# state-aware box by the summed predicted loss. It learns the bounded loss, not the energy error,
# because the error is heavy-tailed (falls give hundreds of J) and did not predict out of sample
# (`papers/kuo2023_eed/model_quality.md#can-a-model-predict-the-kicks-consequences-across-the-lift-off`). Here it is fitted to this run's logs (a run
# *without* the option: any run's logs have what it needs), and we look at what it predicts for the
# kicks of a few DS states. `eed diagnose DIR --lookahead` checks such a model against the replica,
# kick by kick; on 0-15 mm ground its ranking of the kicks agreed with the replica's (median rank
# correlation 0.91-0.97), and the option walked 18/30 starts where u* walked 11/30 (`results.md#l14-the-kick-from-a-learned-model-of-its-16-step-loss`). Before crediting the model, compare it with the simplest rule that does what it
# does: its choice sits on the box's upper edge u* + delta in most states, and the fixed rule
# "kick u* + delta", with nothing learned (`--control-space none --ustar-kick-offset 1`), gives +12
# of its +17 points over u* on 60 seeds (`results.md#l16-a-fixed-kick-offset-nothing-learned`). And before building a better
# model, ask whether anything *could* be learned: `python -m eed.studies.kick_ceiling` takes the
# replica's clean loss curves over 9 kicks at the DS states of several checked walks (`eed diagnose
# DIR --lookahead --json`) and asks how well a predictor trained on the other walks picks the kick.
# On 0-15 mm ground none did much better than "always kick softest" (0.39-0.46 against 0.43), where
# each state's own trend would lose 0.13: the per-state part is not learnable from this much data
# (`model_quality.md#how-predictable-is-the-best-kick-at-all`).

# %%
Z_look, Y_look = lookahead_data(out, 16)
print(f"{len(Z_look)} DS steps, each with 16 step losses (mean {Y_look.mean():.2f}, in [-1, 0])")
look = LookaheadModel(n_frequencies=config.n_frequencies, seed=0).fit(Z_look, Y_look)
fig, ax = plt.subplots(figsize=(6, 3.6))
rows = np.linspace(0, len(Z_look) - 1, min(4, len(Z_look))).astype(int)
for i in rows:
    x_i, u_i = Z_look[i, :-1], Z_look[i, -1]
    kicks = np.linspace(u_i - 1.2, u_i + 1.2, 25)          # delta = 1.2 rad/s around the applied kick
    ax.plot(kicks, look.loss(x_i, kicks), label=f"DS step {i}")
    ax.plot([u_i], look.loss(x_i, [u_i]), "k.", ms=6)
ax.set_xlabel("kick phi_sup_dot (rad/s)"), ax.set_ylabel("predicted 16-step loss (sum)")
ax.set_title("lookahead model: the kick's predicted consequences (dot: the kick applied)", fontsize=9)
ax.legend(fontsize=7)
fig.tight_layout()
save(fig, "tutorial_08_lookahead")
assert np.all((Y_look <= 0) & (Y_look >= -1))

# %% [markdown]
# ## Exercise
#
# The lookahead samples of section 4 are built from the trial logs: one sample per DS step, its
# future padded with the trial's last step where the trial ends sooner. **Count the DS steps of this
# run from `log_phase` of each trial file** and check the count against the number of samples
# `lookahead_data` returned.

# %%
# --- your answer (solution filled in; cover it and try first) ---
my_count = sum(int(np.sum(np.load(path)["log_phase"] == 0)) for path in out.trial_files())
# --- self-check ---
assert my_count == len(Z_look), f"lookahead_data built {len(Z_look)} samples"
print(f"{my_count} DS steps, one lookahead sample each: correct")
