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
# # 08 · Learning to walk: the MBRL loop, its logs, and the learning curve
#
# Everything so far comes together in the process of Fig. 4 (Sec. III-D): trials at 40 Hz until a
# termination condition, the DS and SS models refitted on all samples after every trial, until the
# target sample duration is reached (480 s in the paper's simulations). `eed.learning` runs it on the
# replica; `eed learn` is its command line.
#
# **You will learn**
#
# 1. what one 40 Hz step of the agent does (phase switch, energy state, control source, ahead plan);
# 2. how to run the loop from Python (`Learner`) and what it writes (`RunDir`: config, per-trial samples
#    and logs, models, metrics);
# 3. how to read the learning curve (distance per trial against samples collected, as in Fig. 5/7),
#    the energy state against $E^*$ with the model's one-step predictions (Fig. 6), and the planning time
#    against the 25 ms control period;
# 4. how to watch a run live in the browser (viser).
#
# This is a short run (seconds of samples, not the paper's 480 s): it shows the machinery and the
# numbers to look at, not the paper's success rates.

# %%
import shutil
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from eed import energy, states
from eed.learning import falls, sensitivity
from eed.learning.cli_evaluate import load_models
from eed.learning.config import LearnConfig
from eed.learning.mbrl import START_SPEED_SPREAD, Learner, nominal_entry_speed
from eed.learning.rundir import RunDir
from eed.planner import fast

from _figures import FAST, save

# %% [markdown]
# ## 1. One step of the agent (Fig. 4)
#
# `eed.learning.agent.WalkingAgent.act` at step $t$:
#
# 1. update the gait phase from the foot forces (DS → SS when $|F_\mathrm{sup}| \le 5$ N, SS → DS when
#    $|F_\mathrm{swg}| \ge 20$ N, Sec. IV-C1) and measure the 9-D energy state with the support leg (Eq. 16-18);
# 2. pick the control of the phase (Eq. 20 in DS: $\dot\phi_\mathrm{sup}$; Eq. 22 in SS: $\dot\phi_\mathrm{swg}, \dot\psi_\mathrm{swg}$) — the ahead plan
#    made at $t-1$ if there is one for this phase; otherwise, before any model exists, a uniform draw from
#    the state-aware box (exploration), or the theoretical control $u^*$;
# 3. add the PD holds of the other task variables and map to the four actuators through the one clamp
#    (±6 rad/s, joint limits);
# 4. plan ahead (tutorial 06): predict $p(x_{t+1})$ with this phase's model and solve Eq. (2) from it, in the
#    boxes of Eq. (24)-(30) (tutorial 07).
#
# After the robot has moved, `observe` stores $(x_t, u_t, x_{t+1})$ in the phase's buffer, with $x_{t+1}$ measured
# with the *same* support leg (so the role swap at DS → SS is not a jump in the data).
#
# How does a trial start? The paper does not say (interpretation L1): each trial starts in the DS
# stance moving at about the speed that holds exactly $E^*$ — the nominal speed printed below, times a
# factor drawn from $U(1 - s, 1 + s)$ by the trial's seed, so that trials differ on flat ground:

# %%
config = (LearnConfig(samples_s=10.0, target_distance=3.0, n_frequencies=50, seed=0) if FAST
          else LearnConfig(samples_s=120.0, target_distance=20.0, seed=0))
print(config.to_json())
print(f"nominal entry speed {nominal_entry_speed(config):.3f} m/s, spread s = {START_SPEED_SPREAD}; "
      f"E* = {energy.target_energy():.3f} J")

# %% [markdown]
# ## 2. Run the loop
#
# `Learner(config, RunDir(path)).run()` repeats trials until the sample budget is spent, then runs one
# evaluation trial with the final models and no learning. From the shell the same run is
# `eed learn --samples 120 --target-distance 20 --out runs/demo` (add `--view` to watch it, section 5).
# Under `EED_FAST` this is a 10 s budget with a 3 m target and M = 50 features. In a simulation the
# planner has no wall-clock deadline (interpretation L9: only its evaluation cap ends a plan), so a
# seed gives the same run on one machine however busy it is; on another CPU the last bits of the
# floating point differ, and the walks, which are chaotic, can then part ways. The run goes to
# `runs/tutorial-08` under the working directory (replaced each time this tutorial runs), so that you
# can look at it afterwards, e.g. with `eed diagnose runs/tutorial-08` or `eed view --replay runs/tutorial-08`.

# %%
fast.warm_up()     # compile the planner's numba path now (seconds, once per code version), not in trial 1
run_dir = Path("runs") / "tutorial-08"
if run_dir.exists():
    shutil.rmtree(run_dir)  # this tutorial's own run of last time
print(f"run directory: {run_dir.resolve()}")
learner = Learner(config, RunDir(run_dir), progress=False)
summary = learner.run()
print(f"{summary['samples_s']:.1f} s of samples in {summary['wall_s']:.1f} s wall")
for row in summary["trials"]:
    print(f"  trial: {row['samples_s']:6.2f} s of samples, {row['distance_m']:6.2f} m, {row['reason']}")
print(f"evaluation with the final models: {summary['evaluation']}")
assert abs(summary["samples_s"] - config.samples_s) < 0.05

# %% [markdown]
# ## 3. What the run wrote
#
# `RunDir` keeps everything needed to resume after a crash (`eed learn --resume DIR`) and to replay:
# `config.json`, `trials/trial_NNNN.npz` (each trial's transitions per phase — `ds_X, ds_U, ds_Xn, ...` — and
# its per-step log `log_*`), `models/ds.npz`, `models/ss.npz`, and one `metrics.jsonl` line per trial
# (the listing below shows what this version of the package writes).

# %%
out = RunDir(run_dir)
print(sorted(p.name for p in run_dir.iterdir()), [p.name for p in out.trial_files()])
metrics = out.metrics()
trials = [np.load(p) for p in out.trial_files()]
print("log keys:", ", ".join(k for k in trials[0].files if k.startswith("log_")))
n_ds, n_ss = sum(len(t["ds_X"]) for t in trials), sum(len(t["ss_X"]) for t in trials)
print(f"{n_ds} DS and {n_ss} SS transitions = {(n_ds + n_ss) / 40:.2f} s at 40 Hz")
assert n_ds + n_ss == round(40 * summary["samples_s"])

# %% [markdown]
# ## 4. Reading the run
#
# **The learning curve** (as in Fig. 5 and 7): the distance each trial walked against the samples
# collected so far. **The energy state** (as in Fig. 6): the sum $\mathbf 1^\top\mathbf E$ of Eq. (18) along a trial against $E^*$,
# with the model's one-step-ahead prediction where a plan was used; the kick in DS pushes the sum up
# toward $E^*$, and damping, friction and impacts drain it. **The planning time** per step against the
# 25 ms period that a 40 Hz real-time loop allows (the ahead scheme needs the plan before the next step).

# %%
cumulative = np.cumsum([m["samples_s"] for m in metrics])
distance = np.array([m["distance_m"] for m in metrics])
success = np.array([m["success"] for m in metrics])
with_plans = [i for i, tr in enumerate(trials) if np.any(tr["log_source"] == 0)]
# show the longest trial that used the model's plans (the first trial explores: no model yet)
best = max(with_plans, key=lambda i: distance[i]) if with_plans else int(np.argmax(distance))
log = trials[best]
t, E_sum, E_star = log["log_t"], log["log_E"].sum(axis=1), log["log_E_star"]
phase, source = log["log_phase"], log["log_source"]
pred = log["log_pred_E_mean"].sum(axis=1)
pred_std = np.sqrt(np.nansum(log["log_pred_E_std"] ** 2, axis=1))       # ignoring cross-covariances
planned = source == 0
plan_ms = log["log_plan_ms"][planned]
print(f"trial {best}: {distance[best]:.2f} m in {t[-1]:.1f} s, {np.mean(phase == 0):.0%} of steps in DS, "
      f"controls: {np.mean(source == 0):.0%} planned, {np.mean(source == 1):.0%} u*, {np.mean(source == 2):.0%} explored")
if planned.any():
    err = np.abs(pred[planned] - E_sum[planned])
    print(f"one-step prediction of 1^T E: median error {np.median(err):.3f} J; "
          f"plan time median {np.median(plan_ms):.1f} ms, 95th percentile {np.percentile(plan_ms, 95):.1f} ms")
print(f"1^T E along the trial: median {np.median(E_sum):.2f} J against E* = {E_star[0]:.2f} J")

# %% [markdown]
# What we saw when writing this (the non-`EED_FAST` run: 120 s of samples, seed 0, 2-core machine), in
# three runs of this very notebook:
#
# * runs A and B (an earlier version that started every trial at exactly the nominal speed): in A (machine
#   busy) the exploring first trial walked the 20 m, and so did trial 2; the six later trials fell after
#   1-19 m and the evaluation fell at 5.6 m; in B (quieter machine) trials 0, 2 and 3 reached 20 m, trial 1
#   fell at 13.9 m and the evaluation walked 20 m.
# * run C (this version, start speeds spread by the trial seed; the figure in
#   `docs/img/tutorial_08_learning.png`): trial 1 reached 20 m, the others fell or ran out of budget after
#   7.5-19.2 m, and the evaluation trial fell at 1.4 m. One-step error of $\mathbf 1^\top\mathbf E$: median 0.18 J;
#   plans: median 8.5 ms, 95th percentile 19 ms.
#
# Same seed, different outcomes between A and B: in those versions the planner stopped at a wall-clock
# deadline (20 ms), so how much it optimised depended on the machine's load (no longer: see section 2). A run of a quarter of the paper's budget says
# nothing about success rates — those need the paper's 480 s and many seeds (Fig. 5, 7) — but it shows
# where to look: the curve, the energy against $E^*$, the prediction error, the planning time.

# %%
fig, (ax_c, ax_e, ax_p) = plt.subplots(1, 3, figsize=(13, 3.8), gridspec_kw={"width_ratios": [1, 1.7, 0.9]})
ax_c.plot(cumulative, distance, "o-", color="0.4")
ax_c.plot(cumulative[success], distance[success], "o", color="C2", label="reached the target")
ax_c.plot(cumulative[~success], distance[~success], "o", color="C3", label="fell / stopped")
ax_c.axhline(config.target_distance, color="k", ls=":", lw=0.8)
ax_c.set_xlabel("samples collected (s)")
ax_c.set_ylabel("distance walked (m)")
ax_c.set_title("learning curve", fontsize=10)
ax_c.legend(fontsize=7)
e_lo, e_hi = np.percentile(E_sum, 1) - 0.5, np.percentile(E_sum, 99) + 0.5     # impacts spike above
ax_e.fill_between(t, e_lo, e_hi, where=phase == 0, color="0.85", step="mid", label="DS")
ax_e.plot(t, E_sum, "k", lw=1, label=r"$\mathbf{1}^\top\mathbf{E}$ (Eq. 18)")
ax_e.plot(t, E_star, "C2--", lw=1, label=r"$E^*$ (Eq. 19)")
if planned.any():
    ax_e.fill_between(t, pred - 2 * pred_std, pred + 2 * pred_std, where=planned, color="C0", alpha=0.25,
                      step="mid", label=r"model $\pm 2\sigma$ (entries independent)")
    ax_e.plot(t[planned], pred[planned], ".", ms=2.5, color="C0", label="model, one step ahead")
ax_e.set_xlim(t[0], min(t[-1], t[0] + 6.0))
ax_e.set_ylim(e_lo, e_hi)
ax_e.set_xlabel("time in the trial (s)")
ax_e.set_ylabel("J")
ax_e.set_title(f"energy state, trial {best} (Fig. 6)", fontsize=10)
ax_e.legend(fontsize=7, loc="lower right", ncol=2)
if planned.any():
    ax_p.hist(np.minimum(plan_ms, 50.0), bins=np.linspace(0, 50, 51), color="C0")
ax_p.axvline(1e3 / 40, color="r", lw=1, label="25 ms (40 Hz)")
ax_p.set_xlabel("ahead plan per step (ms; > 50 in the last bin)")
ax_p.set_title("planning time", fontsize=10)
ax_p.legend(fontsize=7)
fig.tight_layout()
save(fig, "tutorial_08_learning")

# %% [markdown]
# ## 4b. Does the model know what the controls do?
#
# The planner chooses $u$ by following the model's *response to the control*, $\partial x_{t+1}/\partial u_t$ at a fixed
# state. A model can predict the next state well on the data and still get this wrong: in closed-loop
# data $u$ is almost a function of $x$ ($u = u^*(x)$ plus a small planned or exploratory part), so a
# flexible model may explain a change by either. `eed.learning.sensitivity` measures the derivative
# against the truth: it copies the MuJoCo state, steps it once with $u \pm \varepsilon$, and compares the central
# difference with the model's, along a trial driven by $u^*$ (`eed diagnose DIR --sensitivity` does the
# same for any saved run). What we saw on the 120 s runs (`papers/kuo2023_eed/model_quality.md`,
# section 7): with the paper's 9-D energy state, the sign of $\partial\phi_\mathrm{swg}/\partial\dot\phi_\mathrm{swg}$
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
# ## 4c. How do the trials fail, and would a perfect model help?
#
# The termination rules say *that* a trial failed, not how. `eed.learning.falls` (`eed diagnose DIR
# --falls`) reads the step logs of every failed trial: when the torso pitch and the hip height left their
# walking ranges, where the swing foot was at the last touchdown, and whether the robot was airborne
# (the support foot unloaded too) in the SS phase before it. Over the 880 failed learning trials of the
# value sweep (`papers/kuo2023_eed/results.md`, "Session 3"), 93 % start the same way: the kick throws
# the body into a short flight, the trailing foot -- just lifted, still behind the hip -- touches the
# ground first about 4 steps after lift-off, the force rule of Sec. IV-C1 reads that as a landing, and
# the robot collapses within a few tenths of a second.
#
# Is that something a better model could fix? `python -m eed.learning.oracle` plans with *the replica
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
# ## 4d. A model that predicts across the lift-off (option L14)
#
# The paper's DS model predicts DS states, measured with the DS support leg; it cannot say what a kick
# does after the lift-off, where the oracle found the value. `eed learn --ds-lookahead 16` learns that
# directly: `eed.model.lookahead` turns every DS step $t$ of the trial logs into an input
# $[x_t, u_t]$ and the 16 step losses $-\exp(-|E^* - \mathbf 1^\top \mathbf E_{t+k}|)$, $k = 1..16$, each measured on the
# leg that supports step $t+k$, and fits one LGM-FF to them; the kick is the best of 25 in the
# state-aware box by the summed predicted loss. It learns the bounded loss, not the energy error,
# because the error is heavy-tailed (falls give hundreds of J) and did not predict out of sample
# (`papers/kuo2023_eed/model_quality.md`, section 9). Here it is fitted to this run's logs (a run
# *without* the option: any run's logs have what it needs), and we look at what it predicts for the
# kicks of a few DS states. `eed diagnose DIR --lookahead` checks such a model against the replica,
# kick by kick; on 0-15 mm ground its ranking of the kicks agreed with the replica's (median rank
# correlation 0.91-0.97), and the option walked 18/30 starts where u* walked 11/30 (results.md,
# "Session 4"). Before crediting the model, compare it with the simplest rule that does what it
# does: its choice sits on the box's upper edge u* + delta in most states, and the fixed rule
# "kick u* + delta", with nothing learned (`--control-space none --ustar-kick-offset 1`), gives +12
# of its +17 points over u* on 60 seeds (results.md, "Session 11"). And before building a better
# model, ask whether anything *could* be learned: `python -m eed.learning.kick_ceiling` takes the
# replica's clean loss curves over 9 kicks at the DS states of several checked walks (`eed diagnose
# DIR --lookahead --json`) and asks how well a predictor trained on the other walks picks the kick.
# On 0-15 mm ground none did much better than "always kick softest" (0.39-0.46 against 0.43), where
# each state's own trend would lose 0.13: the per-state part is not learnable from this much data
# (results.md, "Session 12").

# %%
from eed.learning.mbrl import lookahead_data
from eed.model.lookahead import LookaheadModel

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
# ## 5. Watching it live
#
# `eed learn --view` starts a viser server on 127.0.0.1:8080 and streams every step: the replica in 3-D,
# the energy state against $E^*$ with the predictions, the phase, the distance. Open the printed address
# in a browser. Servers in this package stop by themselves when asked, so the same commands can run
# unattended:
#
# ```
# eed learn --samples 120 --view --max-seconds 600 --out runs/demo   # learn and watch
# eed view --replay runs/demo --speed 2                              # replay a run afterwards
# eed view --demo --walker replica-scripted --max-seconds 60           # the replica under No-pMPC controls
# ```
#
# ## Exercise
#
# Each trial's log has one row per 40 Hz step, and its samples are split by phase. **From `log_phase`
# alone, count the DS and SS steps of the best trial**, and check that they are exactly the sizes of
# that trial's DS and SS sample buffers (every step is stored in the buffer of the phase it started in).

# %%
# --- your answer (solution filled in; cover it and try first) ---
my_ds_steps = int(np.sum(log["log_phase"] == 0))
my_ss_steps = int(np.sum(log["log_phase"] == 1))
# --- self-check ---
assert (my_ds_steps, my_ss_steps) == (len(log["ds_X"]), len(log["ss_X"])), \
    f"DS/SS buffers hold {len(log['ds_X'])}/{len(log['ss_X'])} samples"
print(f"trial {best}: {my_ds_steps} DS + {my_ss_steps} SS steps = the two buffers: correct")
