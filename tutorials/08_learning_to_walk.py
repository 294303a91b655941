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
# 4. how options beyond the paper plug in, without touching the method;
# 5. what a command latency does to u*, how a prediction answers it, and how well the ahead scheme's
#    own model predicts;
# 6. how to watch a run live in the browser (viser).
#
# This is a short run (seconds of samples, not the paper's 480 s): it shows the machinery and the
# numbers to look at, not the paper's success rates.

# %%
import dataclasses
import shutil
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from eed import energy
from eed.learning.config import LearnConfig
from eed.learning.controls import paper_controls
from eed.learning.mbrl import F_CONTROL, Learner
from eed.learning.rundir import RunDir
from eed.learning.starts import START_SPEED_SPREAD, nominal_entry_speed
from eed.options import controls
from eed.params import RobotParams
from eed.planner import fast

from _figures import FAST, save

# %% [markdown]
# ## 1. One step of the agent (Fig. 4)
#
# `eed.learning.agent.WalkingAgent.act` at step $t$ is four steps, each one module:
#
# 1. **phase and state** (`eed.learning.step`): update the gait phase from the foot forces (DS → SS when
#    $|F_\mathrm{sup}| \le 5$ N, SS → DS when $|F_\mathrm{swg}| \ge 20$ N, Sec. IV-C1) and measure the frame *once*
#    with the support leg into a `ControlStep`: the 9-D energy state (Eq. 16-18) and this step's control
#    space, the box and $u^*$ (Eq. 24-30);
# 2. **the control** from the run's *control source* (`eed.learning.controls`): the ahead plan made at
#    $t-1$ for this step, clipped into the box; $u^*$ when there is none; before a phase has a model (the
#    first trial), a uniform draw from the box. "No pMPC" is the source that always answers $u^*$;
# 3. **controller and clamp** (`eed.gait.controller.command`): add the PD holds of the other task
#    variables, map to the four actuators through the one clamp (±6 rad/s, joint limits), and return
#    beside the commands the task-space control they amount to (what the transition records);
# 4. **the ahead plan** (`eed.learning.ahead`, tutorial 06): predict $p(x_{t+1})$ with this phase's
#    model and solve Eq. (2) from it in the boxes of Eq. (24)-(30) (tutorial 07), inline in the
#    simulation or on a helper thread on a robot; its first control is kept for step $t+1$.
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
# **Options beyond the paper are plug-ins.** The paper's method has two control sources: the ahead
# plan (ours and standard pMPC) and $u^*$ (No pMPC). Every option the package keeps (deviations L8,
# L11, L14, L16) is a small control source in `eed/options` that wraps one of them, built from the
# config in one place, `eed.options.controls(config)`. The default config uses none, so the source is
# the paper's own; the method's modules never import an option (a test scans their imports):

# %%
print(type(controls(config)).__name__, "=", type(paper_controls(config.control_space)).__name__)
with_options = LearnConfig(ds_lookahead=16, plan_phases="ds", explore_noise=0.5)
print(with_options.options_in_use(), "->", type(controls(with_options)).__name__,
      "wrapping", type(controls(with_options).inner).__name__)
assert config.options_in_use() == [] and type(controls(config)) is type(paper_controls(config.control_space))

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
print(f"{n_ds} DS and {n_ss} SS transitions = {(n_ds + n_ss) / F_CONTROL:.2f} s at {F_CONTROL:.0f} Hz")
assert n_ds + n_ss == round(F_CONTROL * summary["samples_s"])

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
# The full (non-`EED_FAST`) run, 120 s of samples, seed 0 (the figure in
# `docs/img/tutorial_08_learning.png`): trial 1 reached 20 m, the others fell or ran out of budget after
# 7.5-19.2 m, and the evaluation trial fell at 1.4 m. One-step error of $\mathbf 1^\top\mathbf E$: median
# 0.18 J; plans: median 8.5 ms, 95th percentile 19 ms. A run of a quarter of the paper's budget says
# nothing about success rates — those need the paper's 480 s and many seeds (Fig. 5, 7,
# `papers/kuo2023_eed/results.md`) — but it shows where to look: the curve, the energy against $E^*$,
# the prediction error, the planning time. Why a run falls, and whether a better model would help, is
# tutorial 10.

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
ax_p.axvline(1e3 * RobotParams().dt, color="r", lw=1, label=f"{1e3 * RobotParams().dt:.0f} ms ({F_CONTROL:.0f} Hz)")
ax_p.set_xlabel("ahead plan per step (ms; > 50 in the last bin)")
ax_p.set_title("planning time", fontsize=10)
ax_p.legend(fontsize=7)
fig.tight_layout()
save(fig, "tutorial_08_learning")

# %% [markdown]
# ## 5. The loop's timing: a command that acts late
#
# The replica applies a command at the start of the period whose frame it was computed from; a real
# servo chain acts later. With a command latency $d$ (`--latency MS`,
# `ReplicaParams.command_latency`) the previous command goes on acting for the first $d$ ms of each
# period. The theoretical controls $u^*$ are a dead-beat rule (α = 40/s = 1/dt): late, they ring.
# Computed from the frame *extrapolated* by $d$ at its measured rates ("u* + predictor", nothing
# learned), they walk again, up to about 15 ms. The learner makes every command for the period in which
# it acts (deviation L18): what it learns at 15 ms, and where the hand predictor stops (20 ms and
# more), is in `papers/kuo2023_eed/results.md#latency`. Three starts each, at d = 15 ms:

# %%
from eed.learning.mbrl import evaluate_models, make_env

walk = 5.0 if FAST else 20.0
for predict in ("none", "constant-rate"):
    late = LearnConfig(control_space="none", command_latency=15.0, predict=predict, target_distance=walk)
    r = evaluate_models(late, {}, make_env(late), n=3, controls=controls(late))
    print(f"u* at d = 15 ms, predict={predict:13s}: walks {walk:g} m in {r['success_rate']:.0%} of 3 starts, "
          f"distances {r['distances_m']} m")
    if predict == "none":
        assert r["success_rate"] < 1.0   # late u* falls (0/10 starts of 20 m at 15 ms)

# %% [markdown]
# At 20 ms the predictor falls too (0/10), and the reason is the gait's phase switches. The phase rule
# (Sec. IV-C1) sees a lift-off or a touchdown only in the frame after it; with 20 ms of latency the
# command computed then acts a period late, so the kick goes on after the rear foot has left the ground.
# A perfect switch predictor (the replica itself stepped 20 ms ahead) walks 5/10 starts; extrapolating the foot
# force at its rate catches 24 of 717 lift-offs (the force drops abruptly) and walks 0/10. Option L24
# *learns* the switch: after every trial it fits a logistic classifier of "the next frame reads a
# switch" on the run's own logs, and computes each command for the phase it predicts. Here only the
# switch is learned (u* + predictor otherwise), from one short run:

# %%
import tempfile

from eed.learning.mbrl import Learner
from eed.learning.rundir import RunDir
from eed.options.switch import SWITCH

d20 = LearnConfig(control_space="none", command_latency=20.0, predict="constant-rate", predict_switch="learned",
                  samples_s=60.0, target_distance=walk, seed=0)
with tempfile.TemporaryDirectory() as tmp:
    learner = Learner(d20, RunDir(tmp), progress=False, controls=controls(d20))
    learned = learner.run()
switch = learner.agent.models[SWITCH]
print(f"switch classifiers fitted for {sorted(switch.params)}; learning trials {len(learned['trials'])}, "
      f"closing evaluation at d = 20 ms: {learned['evaluation']}")
for predict_switch in ("none", "learned", "ds-duration"):  # ds-duration: the control that learns nothing (L25)
    cfg = dataclasses.replace(d20, predict_switch=predict_switch)
    r = evaluate_models(cfg, {SWITCH: switch} if predict_switch == "learned" else {}, make_env(cfg), n=3,
                        controls=controls(cfg))
    print(f"u* + predictor at d = 20 ms, switch {predict_switch:11s}: walks {walk:g} m in {r['success_rate']:.0%} "
          f"of 3 starts, distances {r['distances_m']} m")
# Three starts of one 60 s run say little. On 20 seeds, each learning for 120 s: 8/20 walk 20 m with
# the learned switch, 0/20 without; after 480 s 13/20. And the last row, a control that learns
# nothing, does as well: lift-off predicted from the second DS step on (`--predict-switch
# ds-duration`, option L25) walks 13/20 at 20 ms. What the latency needs is the
# commands timed to the contact changes; the gait's regular DS length already gives that timing
# (results.md#latency).

# %% [markdown]
# At 25 ms, one full period (the paper's own loop: a command acts from the next frame), even the
# fixed DS duration walks 3/20. What u* then lacks is the *state* at the moment its command acts: with
# the replica's own frame at t + d (and its own phase) it walks 18/20, with the frame extrapolated at
# constant rates 2/10. Option L26 (`--predict learned`) learns that frame: after every trial, one
# ridge regression per phase and support leg of the frame at t + d on the frame as read and the two
# commands still acting, fitted on the run's own logs. Here a short run at 25 ms, and the frame it
# predicts against the next frame the replica reads:

# %%
from eed.learning.agent import WalkingAgent
from eed.learning.starts import reset_kwargs, trial_seed
from eed.learning.timing import extrapolate
from eed.observation import frame_vector
from eed.options.frame import ANGLES, FRAME

d25 = LearnConfig(control_space="none", command_latency=25.0, predict="learned", predict_switch="ds-duration",
                  samples_s=60.0, target_distance=walk, seed=0)
with tempfile.TemporaryDirectory() as tmp:
    learner = Learner(d25, RunDir(tmp), progress=False, controls=controls(d25))
    learner.run()
frame_model = learner.agent.models[FRAME]
env25 = make_env(d25)
agent25 = WalkingAgent(d25, {FRAME: frame_model}, explore=False, controls=controls(d25))
start = trial_seed(d25, 10_000)
frame = env25.reset(seed=start, **reset_kwargs(d25, start))
agent25.begin_trial(frame, 10_000)
err_learned, err_constant, guesses = [], [], None
for _ in range(80):
    command = agent25.act(frame)
    if guesses is not None:  # at d = one period, the frame at t + d is the next frame
        err_learned.append(frame_vector(guesses[0])[ANGLES] - frame_vector(frame)[ANGLES])
        err_constant.append(frame_vector(guesses[1])[ANGLES] - frame_vector(frame)[ANGLES])
    guesses = (agent25.acted.step.frame, extrapolate(frame, 0.025))
    frame = env25.step(command)
    agent25.observe(frame)
    if env25.termination(frame) is not None:
        break
rms_learned, rms_constant = (float(np.sqrt(np.mean(np.square(e)))) for e in (err_learned, err_constant))
print(f"angles at t + 25 ms, RMS over {len(err_learned)} steps: learned {rms_learned:.4f} rad, "
      f"constant rates {rms_constant:.4f} rad")
assert rms_learned < rms_constant
# On 20 seeds of 480 s runs, u* from the learned frame with the fixed DS duration walks 9/20 at 25 ms
# (19/20 at 15 ms, 14/20 at 20 ms), where every hand rule walks at most 3/20; with the replica's own
# phase the learned frame of one such run walks 17/20. What it still lacks is the lift-off's timing.
# A lift-off met one period late lets the kick go on in the air (0/20 starts), one met one period
# early costs little (14/20). So the learned switch classifier (L24) should call a lift-off as soon
# as its probability passes c_early / (c_early + c_late) = 3 / (3 + 17) = 0.15, in the walks that
# count. If the learning trials read it that way too (L30), the agent's own early swings unload the
# foot, the classifier learns those lift-offs, and the evaluations walk 8/20. With the learning
# trials at one half and the evaluations at 0.15 (L31, `--predict-switch learned-liftoff-eval`) it
# walks 15/20 at 25 ms after 480 s, and 14/20 after 120 s (results.md#latency).

# %% [markdown]
# And the paper's own answer, its *ahead* scheme (Sec. III-D)? It plans each control from the
# model's prediction of the state that control will act in. With a latency and L18's samples that is
# $\hat x(t + d) = f(x(t - 1 + d), u_{t-1})$, and the learner logs it at every planned step.
# `eed.studies.ahead_error` scores it against $x(t + d)$ as it came, beside the two predictions that
# learn nothing: the frame extrapolated at its measured rates (what u* + predictor uses) and the
# latest frame. Here a short paper-faithful run at 15 ms, its later half of trials:

# %%
from eed.studies import ahead_error

d15 = LearnConfig(command_latency=15.0, samples_s=60.0, target_distance=walk, seed=0)
with tempfile.TemporaryDirectory() as tmp:
    Learner(d15, RunDir(tmp), progress=False, controls=controls(d15)).run()
    names, errors = ahead_error.run_errors(tmp)
for row in ahead_error.summary(names, errors):
    print(f"{row['phase']} ({row['steps']} steps), RMS at t + 15 ms of phi_swg / psi_swg / theta_T (rad):",
          "; ".join(f"{p} " + " / ".join(f"{row[p][n]:.3f}" for n in ("phi_swg", "psi_swg", "theta_T"))
                    for p in ahead_error.PREDICTORS))
    assert row["latest_frame"]["phi_swg"] > row["constant_rates"]["phi_swg"]  # the delay is there to predict
# One 60 s run's models have little data: in SS they may predict worse than no prediction at all. On
# 10 seeds of 120 s runs (results.md#latency), in SS: the model 0.027 / 0.026 / 0.030 rad, the
# constant rates 0.016 / 0.012 / 0.008, the latest frame 0.045 / 0.034 / 0.028. The learned
# energy-state model predicts the state better than no prediction, but worse than the extrapolation
# that walks u* 8/10 here; the 9-D state holds no rates. At 20-25 ms its swing angles beat the constant
# rates by 10-27 % and its torso is 2.7-3.4x worse. That, and a swing plan whose gradient over the
# 200 ms a delay needs points the replica's way in about half the states, is why the paper's
# learner walks 0/10 at 15 ms, where u* from L26's learned frame walks 18/20.

# %% [markdown]
# ## 6. Watching it live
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
