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
# # 06 · pMPC: expected loss, optimiser, the ahead scheme, and timing
#
# With a learned model and moment matching, the planner of Sec. II-B solves, at every 25 ms step,
#
# $$\min_{\hat u_1..\hat u_H}\ \mathcal L = \sum_{k=2}^{H+1}\mathbb E[\ell(\hat x_k)\mid p(\hat x_k)]\quad\text{s.t.}\quad p(\hat x_{k+1}) = f_M(p(\hat x_k), \hat u_k),\ \ \hat u_k \in \mathbb U \qquad (2)$$
#
# with $H = 3$ (Sec. III-D). `eed.planner.pmpc.PMPC` implements it.
#
# **You will learn**
#
# 1. the saturating losses of Eq. (21)/(23), $-\exp(-|a - c^\top x|)$, and their expectation under a Gaussian in
#    closed form — and how uncertainty changes them;
# 2. how the gradient $\partial\mathcal L/\partial u$ flows back through the moment-matching rollout (checked by
#    finite differences), and the L-BFGS-B optimiser with box bounds and warm starts;
# 3. the *ahead* scheme: plan from the predicted next state while the current control runs;
# 4. a closed loop on the replica: the planner drives the energy sum $\mathbf 1^\top\mathbf E$ to a target (the
#    energy-control problem of Eq. 21), with the toy model of tutorials 04-05;
# 5. the cost of one optimisation iteration for $D = 9, 13, 16$ (Table II), measured here.

# %%
import time

import matplotlib.pyplot as plt
import numpy as np

from eed import kinematics, states
from eed.gait.losses import ds_loss_spec
from eed.model.transition import TransitionModel
from eed.observation import LEFT
from eed.params import RobotParams
from eed.planner import fast
from eed.planner.losses import SaturatingLoss, expected_exp_abs, expected_loss
from eed.planner.pmpc import PMPC, PMPCOptions, objective_numpy
from eed.sim.env import WalkerEnv

from _figures import FAST, save
from _replica_data import train_and_test

rng = np.random.default_rng(6)

# %% [markdown]
# ## 1. The expected saturating loss
#
# Both immediate losses are sums of terms $-w\exp(-|a - c^\top x|)$: Eq. (21) with $c$ = ones on the four
# energies and $a = E^*$; Eq. (23) with two terms of weight 0.5 on $\phi_\mathrm{swg}$ and $\psi_\mathrm{swg} + \theta_T$. For
# $x \sim \mathcal N(\mu, \Sigma)$ the residual $r = a - c^\top x$ is $\mathcal N(m, v)$ with $m = a - c^\top\mu$, $v = c^\top\Sigma c$, and
#
# $$g(m, v) = \mathbb E[e^{-|r|}] = e^{v/2 - m}\,\Phi\!\left(\tfrac{m - v}{\sqrt v}\right) + e^{v/2 + m}\,\Phi\!\left(-\tfrac{m + v}{\sqrt v}\right)$$
#
# (split the integral at $r = 0$; $\Phi$ the normal CDF). `expected_exp_abs` returns $g$ and its derivatives.
# First a Monte Carlo check:

# %%
for m, v in ((0.0, 0.01), (0.5, 0.04), (-1.0, 0.5)):
    r = rng.normal(m, np.sqrt(v), 400_000)
    g, g_m, g_v = expected_exp_abs(m, v)
    mc = np.exp(-np.abs(r))
    print(f"m = {m:+.1f}, v = {v:.2f}: g = {float(g):.5f}, Monte Carlo {mc.mean():.5f} +- {mc.std() / np.sqrt(r.size):.5f}")
    assert abs(float(g) - mc.mean()) < 5 * mc.std() / np.sqrt(r.size)

# %% [markdown]
# Near the target the loss is a sharp peak, so uncertainty *costs*: a belief centred on the target
# with variance $v$ scores $g(0, v) < 1$. Far from the target, uncertainty helps a little (some of the
# probability reaches the peak). The planner therefore prefers controls that keep the predicted state
# both on target *and* certain — the risk sensitivity that PILCO-style planners get from propagating
# distributions rather than points.

# %%
m_grid = np.linspace(-3, 3, 301)
g_curves = {v: expected_exp_abs(m_grid, v)[0] for v in (1e-6, 0.1, 0.5, 2.0)}
print(f"at the target: g(0, v) = " + ", ".join(f"{float(c[150]):.3f} (v = {v:g})" for v, c in g_curves.items()))

# %% [markdown]
# ## 2. The gradient through the rollout, and the optimiser
#
# $\mathcal L(u)$ chains $H$ moment-matching steps; its gradient is the adjoint (reverse) pass through them
# (`eed.model.transition.step_backward`), written once readably (`objective_numpy`) and once compiled
# with numba (`eed.planner.fast`, used in the 40 Hz loop). Both must agree with each other and with a
# central finite difference. We use the energy-state model of the pumping replica (tutorials 04-05,
# `tutorials/_replica_data.py`); its control is the knee rate $\dot\phi$ of both legs.

# %%
env = WalkerEnv()
n_episodes, n_steps = (3, 160) if FAST else (6, 200)
(X_train, U_train, Xn_train), _ = train_and_test(env, n_episodes, n_steps)
model = TransitionModel(n_frequencies=50 if FAST else 100, seed=0).fit(X_train, U_train, Xn_train)
H = 3
mu0 = X_train[50]
S0 = np.diag((0.02 * X_train.std(axis=0)) ** 2)
E_target = float(mu0[5:].sum()) + 0.5
loss = ds_loss_spec(states.EnergyState, H, E_target)          # Eq. (21) with a target of our choice
print(f"loss rows: C = {loss.C[0]}, a = {loss.a[:, 0]}")

U_seq = rng.uniform(-0.8, 0.8, (H, 1))
value, grad, means, covs = objective_numpy(model.arrays, model.delta, mu0, S0, U_seq, loss)
value_fast, grad_fast = fast.value_and_grad(fast.pack(model.arrays, model.D), model.delta, mu0, S0, U_seq, loss)[:2]
h = 1e-6
grad_fd = np.zeros_like(U_seq)
for k in range(H):
    bump = np.zeros_like(U_seq)
    bump[k, 0] = h
    grad_fd[k, 0] = (objective_numpy(model.arrays, model.delta, mu0, S0, U_seq + bump, loss)[0]
                     - objective_numpy(model.arrays, model.delta, mu0, S0, U_seq - bump, loss)[0]) / (2 * h)
print(f"L(u) = {value:.6f} (numpy), {value_fast:.6f} (numba)")
print(f"dL/du adjoint {grad.ravel()}, finite difference {grad_fd.ravel()}")
assert abs(value - value_fast) < 1e-10 and np.allclose(grad, grad_fast, atol=1e-10)
assert np.allclose(grad, grad_fd, rtol=1e-5, atol=1e-8)

# %% [markdown]
# The optimiser is scipy's L-BFGS-B with the box $\mathbb U$ as bounds (per step: the state-aware control
# space of Eq. 24-30 plugs in here, tutorial 07), warm-started from the previous plan shifted by one
# step, and stopped by an evaluation cap (30) or a 20 ms deadline — whichever comes first, returning the
# best point seen. Here the box is the data's range, $\dot\phi \in [-0.8, 0.8]$ rad/s.

# %%
lo, hi = np.full((H, 1), -0.8), np.full((H, 1), 0.8)
planner = PMPC(model, PMPCOptions(H=H))
plan = planner.plan(mu0, S0, loss, lo, hi)
print(f"plan u = {plan.u.ravel()} rad/s, expected loss {plan.value:.4f} after {plan.evaluations} evaluations "
      f"({plan.status}, {plan.elapsed * 1e3:.1f} ms)")
print(f"predicted 1^T E over the horizon: {means[:, 5:].sum(axis=1)} (random u) -> "
      f"{plan.means[:, 5:].sum(axis=1)} (planned); target {E_target:.3f}")
assert plan.value <= value

# %% [markdown]
# ## 3. The ahead scheme and a closed loop on the replica
#
# Planning takes time, and a control computed from $x_t$ would arrive late. The ahead scheme
# (Sec. III-D, Fig. 4): at step $t$, while $u_t$ is being applied, predict $p(x_{t+1}) = f_M(p(x_t), u_t)$ with Eq. (1)
# and plan from *that*; the first planned control is applied at $t + 1$. `PMPC.plan_ahead` does exactly
# this. In the loop below the planner's $\dot\phi$ goes to the robot through the same mapping as the
# training data; the energy target is raised by 0.5 J, then lowered by 0.3 J.

# %%
n_loop = 80 if FAST else 160
frame = env.reset(seed=100)
theta_act0 = frame.theta_act.copy()
x = states.build_state("eed", frame, LEFT).to_vector()
E_start = float(x[5:].sum())
targets = np.where(np.arange(n_loop) < n_loop // 2, E_start + 0.5, E_start - 0.3)
S_obs = np.diag((0.01 * X_train.std(axis=0)) ** 2)          # a small belief around the measured state
planner.reset()
u_now, log = np.zeros(1), {"E": [E_start], "u": [], "ms": [], "target": []}
for k in range(n_loop):
    loss_k = ds_loss_spec(states.EnergyState, H, targets[k])
    result = planner.plan_ahead(x, S_obs, u_now, loss_k, lo, hi)        # plan for step k + 1 ...
    command = 10.0 * (theta_act0 - frame.theta_act)
    for leg in (0, 1):
        command[2 * leg:2 * leg + 2] += kinematics.local_rates_from_task(u_now[0], 0.0)
    frame = env.step(command)                                             # ... while u_k runs
    x = states.build_state("eed", frame, LEFT).to_vector()
    u_now = result.u[0].copy()
    log["E"].append(float(x[5:].sum()))
    log["u"].append(float(u_now[0]))
    log["ms"].append(result.elapsed * 1e3)
    log["target"].append(targets[k])
E_log, target_log = np.array(log["E"][1:]), np.array(log["target"])
settled = np.r_[np.arange(n_loop // 4, n_loop // 2), np.arange(3 * n_loop // 4, n_loop)]
err = np.abs(E_log[settled] - target_log[settled])
print(f"closed loop: median |1^T E - target| after settling {np.median(err):.3f} J (steps of 0.5 / 0.8 J); "
      f"plan time median {np.median(log['ms']):.1f} ms, max {np.max(log['ms']):.1f} ms")
assert np.median(err) < 0.15

# %% [markdown]
# The planner moves the energy sum to each new target within a few steps and holds it there — with a
# model learnt from 8 s (`EED_FAST`) to 25 s of random pumping and no hand-written controller. That is the DS half of the
# paper's walking controller in miniature: Eq. (21) asks for "energy $E^*$", and the model knows which
# knee motion supplies it.
#
# ## 4. Timing: why a 9-D state plans faster (Table II)
#
# One iteration (one $H$-step prediction with its gradient) costs $\mathcal O(H M^2 (E + D))$; the paper
# measured 0.58 / 0.83 / 0.99 ms for the energy / TDE2 / standard states ($D$ = 9 / 13 / 16) on an
# Apple M1 Max. The cost depends only on the sizes, so models fitted to random data of each size do
# (hyperparameter search cut short: it does not matter for timing). `eed bench pmpc` is the proper
# benchmark (fast and numpy paths side by side, JSON output); this is a quick look on this machine.

# %%
fast.warm_up()
repeats = 150 if FAST else 500
cases = []
for name, D in (("energy, Eq. (16)", 9), ("TDE2, Eq. (32)", 13), ("standard, Eq. (31)", 16)):
    Xr = rng.standard_normal((150, D))
    synthetic = TransitionModel(n_frequencies=100, seed=0, max_search_iterations=3).fit(
        Xr, rng.uniform(-1, 1, (150, 1)), Xr + 0.01 * rng.standard_normal(Xr.shape))
    C = np.zeros((1, D))
    C[0, -4:] = 1.0
    cases.append((name, D, PMPC(synthetic), SaturatingLoss(np.ones(1), C, np.full((H, 1), 0.3)), Xr))
times = {(D, path): [] for _, D, *_ in cases for path in ("numba", "numpy")}
u_rand = rng.uniform(-1, 1, (H, 1))
for i in range(repeats):                   # interleaved, so the three sizes see the same machine load
    for name, D, synthetic_planner, synthetic_loss, Xr in cases:
        args = (Xr[i % 150], 1e-4 * np.eye(D), u_rand, synthetic_loss)
        t0 = time.perf_counter()
        synthetic_planner.objective(*args)
        times[(D, "numba")].append(time.perf_counter() - t0)
        if i % 5 == 0:                     # the readable path is ~20x slower: sample it less often
            t0 = time.perf_counter()
            objective_numpy(synthetic_planner.model.arrays, True, *args)
            times[(D, "numpy")].append(time.perf_counter() - t0)
timing = {D: (name, 1e3 * np.median(times[(D, "numba")])) for name, D, *_ in cases}
timing_numpy = {D: 1e3 * np.median(times[(D, "numpy")]) for _, D, *_ in cases}
paper_ms = {9: 0.58, 13: 0.83, 16: 0.99}
for D, (name, ms) in timing.items():
    print(f"D = {D:2d} ({name:18s}): numba {ms:.3f} ms (x{timing[16][1] / ms:.2f} vs standard), "
          f"numpy {timing_numpy[D]:.3f} ms (x{timing_numpy[16] / timing_numpy[D]:.2f});  "
          f"paper {paper_ms[D]:.2f} ms (x{paper_ms[16] / paper_ms[D]:.2f})")

# %% [markdown]
# The absolute numbers depend on the machine (and on its load when this ran). The *ratio* is the
# interesting part. The paper states the cost as $\mathcal O(HDM^2)$, linear in $D$: that predicts
# $16/9 = 1.78\times$ between the standard and the energy state, and Table II measured $1.71\times$. This
# package shares one frequency matrix $\Omega$ (and one $\lambda$) across all outputs (`lgmff.py`'s
# `# Deviation:` and the design note), so the feature expectations $\mathbb E[\phi\phi^\top]$ — the $M^2$ work — are
# computed once per step for all $D$ outputs; only the $M^2 D$-sized products remain, and the measured
# ratio shrinks: we measured 1.1-1.2x between $D = 9$ and $D = 16$ on the compiled path (and none between
# 13 and 16), the numpy path's ratios being within the noise of this loaded machine. The energy state
# still plans fastest here; the dimension just matters less.
# (The compiled path's cost also depends a little on the predicted covariance: it picks the number of
# doubling steps of its cosh/sinh series from it. `eed bench pmpc` measures all of this properly.)

# %%
fig, (ax_g, ax_loop, ax_t) = plt.subplots(1, 3, figsize=(13, 3.8), gridspec_kw={"width_ratios": [1, 1.5, 0.9]})
for v, curve in g_curves.items():
    ax_g.plot(m_grid, -curve, label=f"v = {v:g}")
ax_g.set_xlabel(r"mean residual $m = a - c^\top\mu$")
ax_g.set_ylabel(r"expected loss $-g(m, v)$")
ax_g.set_title("saturating loss under uncertainty", fontsize=10)
ax_g.legend(fontsize=7)
steps = np.arange(n_loop) * RobotParams().dt
ax_loop.plot(steps, E_log, "C0", label=r"replica $\mathbf{1}^\top\mathbf{E}$")
ax_loop.plot(steps, target_log, "k--", lw=1, label="target (Eq. 21)")
ax_loop.set_xlabel("time (s)")
ax_loop.set_ylabel("energy sum (J)")
ax_u = ax_loop.twinx()
ax_u.plot(steps, log["u"], "C1", lw=0.8, alpha=0.8, label=r"planned $\dot\phi$")
ax_u.set_ylabel(r"$\dot\phi$ (rad/s)", color="C1")
ax_loop.set_title("ahead pMPC on the replica (toy model)", fontsize=10)
ax_loop.legend(fontsize=7, loc="lower left")
Ds = list(timing)
ax_t.bar(np.arange(3) - 0.2, [timing[D][1] for D in Ds], 0.4, label="this machine")
ax_t.bar(np.arange(3) + 0.2, [paper_ms[D] for D in Ds], 0.4, label="paper, Table II")
ax_t.set_xticks(np.arange(3), [f"D = {D}" for D in Ds])
ax_t.set_ylabel("ms per pMPC iteration")
ax_t.set_title("Table II", fontsize=10)
ax_t.legend(fontsize=7)
fig.tight_layout()
save(fig, "tutorial_06_pmpc")

# %% [markdown]
# ## Exercise
#
# A belief sits exactly on the target of Eq. (21) ($m = 0$) with variance $v = 0.2$ J². **Is its expected loss
# better or worse than the loss of its mean, $\ell(\mu) = -1$?** Compute the expected loss by hand from the
# formula of section 1 (use `scipy.special.ndtr` for $\Phi$), and check with the package's
# `expected_loss` on a one-entry state.

# %%
# --- your answer (solution filled in; cover it and try first) ---
from scipy.special import ndtr

v = 0.2
my_expected = -(np.exp(v / 2) * ndtr(-np.sqrt(v)) * 2)       # both terms are equal at m = 0
my_better_than_mean = my_expected < -1.0
# --- self-check ---
reference, _, _ = expected_loss(np.ones(1), np.ones((1, 1)), np.zeros(1), np.zeros(1), np.array([[v]]))
assert abs(my_expected - reference) < 1e-12, f"expected loss should be {reference:.6f}"
assert my_better_than_mean == (reference < -1.0)
print(f"E[l] = {my_expected:.4f} > -1: uncertainty makes it worse, so the planner avoids it: correct")
