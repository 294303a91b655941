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
# # 04 · LGM-FF: random Fourier features and Bayesian linear regression
#
# The paper's dynamics model is the Fourier-featured linear Gaussian model, LGM-FF (Sec. II-A, its
# ref. [18]): a Gaussian process approximated by a *linear* model on random Fourier features, so that
# training and, above all, moment matching (tutorial 05) cost $\mathcal O(DM^2)$ — independent of the number
# of samples $N$, which is what makes 40 Hz planning possible.
#
# **You will learn**
#
# 1. how random Fourier features approximate the squared-exponential kernel (Bochner's theorem);
# 2. the Bayesian linear regression behind `eed.model.lgmff.LGMFF`: prior, posterior, predictive
#    mean and variance, and the hyperparameters fitted by the marginal likelihood;
# 3. that the model converges to the exact GP as $M$ grows (an independent twin in a few lines of numpy);
# 4. why its cost does not depend on $N$ (`update` adds data in $\mathcal O(M^2)$ per sample);
# 5. how it does on the replica: one-step prediction of the 9-D energy state (Eq. 16).

# %%
import time

import matplotlib.pyplot as plt
import numpy as np

from eed import states
from eed.model.lgmff import LGMFF
from eed.model.transition import TransitionModel
from eed.sim.env import WalkerEnv

from _figures import FAST, save
from _replica_data import train_and_test

rng = np.random.default_rng(0)

# %% [markdown]
# ## 1. Random Fourier features
#
# A GP with the squared-exponential kernel $k(z, z') = s_f^2\exp(-\|z - z'\|^2 / 2l^2)$ is a distribution over
# functions. Bochner's theorem writes a stationary kernel as an expectation over frequencies: with
# $\omega \sim \mathcal N(0, l^{-2})$,
#
# $$k(z, z') = s_f^2\,\mathbb E_\omega[\cos(\omega^\top(z - z'))] \approx \frac{s_f^2}{M}\sum_{i=1}^M \cos(\omega_i^\top(z - z'))
# = \frac{s_f^2}{M}\,\phi(z)^\top\phi(z'),\qquad \phi(z) = [\cos(\Omega z);\ \sin(\Omega z)],$$
#
# using $\cos(a - b) = \cos a\cos b + \sin a\sin b$. So a *linear* model $f(z) = w^\top\phi(z)$ with prior
# $w \sim \mathcal N(0, \tfrac{s_f^2}{M} I)$ has (approximately) that GP's kernel. `LGMFF` draws
# $\Xi \in \mathbb R^{M\times E}$ i.i.d. $\mathcal N(0, 1)$ once from its seed and sets $\Omega = \Xi\,\mathrm{diag}(l)^{-1}$
# (one lengthscale per input: ARD). How good is the Monte Carlo sum for a few $M$?

# %%
delta = np.linspace(-4.0, 4.0, 401)                     # z - z' in lengthscales
exact_kernel = np.exp(-0.5 * delta**2)
rff_kernels = {}
for M in (10, 100, 1000):
    omega = np.random.default_rng(M).standard_normal(M)   # Xi for a 1-D input, l = 1
    rff_kernels[M] = np.cos(np.outer(delta, omega)).mean(axis=1)
    print(f"M = {M:4d}: max |k_RFF - k| = {np.abs(rff_kernels[M] - exact_kernel).max():.3f}"
          f"   (Monte Carlo error ~ 1/sqrt(M) = {1 / np.sqrt(M):.3f})")

# %% [markdown]
# ## 2. Bayesian linear regression on the features
#
# For each output $a$ with noise $\epsilon_a \sim \mathcal N(0, s_{n,a}^2)$ and $N$ training rows stacked in $\Phi \in \mathbb R^{N\times 2M}$,
# the posterior over the weights is Gaussian (the formulas of `eed/model/lgmff.py`'s docstring):
#
# $$\lambda = M s_n^2 / s_f^2,\quad A = \Phi^\top\Phi + \lambda I,\quad m_a = A^{-1}\Phi^\top y_a,\quad \Sigma_a = s_n^2 A^{-1},$$
#
# and the prediction at a new $z$ is $\mathbb E[y_a] = m_a^\top\phi(z)$, $\mathrm{Var}[y_a] = s_n^2(1 + \phi(z)^\top A^{-1}\phi(z))$: the
# noise plus the model's own uncertainty, which grows away from the data. The hyperparameters
# $(l, \lambda, s_n)$ minimise the negative log marginal likelihood
# $\tfrac{1}{2s_n^2}(y^\top y - b^\top m) + \tfrac12\log|A| - M\log\lambda + \tfrac N2\log(2\pi s_n^2)$, $b = \Phi^\top y$, with analytic
# gradients and L-BFGS-B. (The package shares $\lambda$ across outputs — a marked `# Deviation:` in
# `lgmff.py` — so that $A$ is one matrix for all $D$ outputs.)
#
# A 1-D toy: $y = \sin 2x + 0.2x + \epsilon$, $s_n = 0.1$, with a gap in the data.

# %%
noise_std = 0.1
x_train = np.concatenate([rng.uniform(-3.0, 0.3, 120), rng.uniform(1.7, 3.0, 60)])
y_train = np.sin(2 * x_train) + 0.2 * x_train + noise_std * rng.standard_normal(x_train.size)
x_grid = np.linspace(-4.5, 4.5, 400)

toy = LGMFF(n_frequencies=100, seed=0).fit(x_train[:, None], y_train[:, None])
mean, var = toy.predict(x_grid[:, None])
mean, std = mean[:, 0], np.sqrt(var[:, 0])
l_raw = toy.lengthscales[0] * toy.z_std[0]                    # lengthscale in x units
print(f"fitted: lengthscale {l_raw:.3f} (x units), signal std {np.sqrt(toy.signal_var[0]) * toy.y_std[0]:.3f}, "
      f"noise std {np.sqrt(toy.arrays.noise_var[0]):.4f} (true {noise_std})")
in_gap, in_data = (x_grid > 0.6) & (x_grid < 1.4), (x_grid > -2.5) & (x_grid < 0.0)
print(f"predictive std: {std[in_data].mean():.3f} among the data, {std[in_gap].max():.3f} in the gap")
assert abs(np.sqrt(toy.arrays.noise_var[0]) - noise_std) < 0.3 * noise_std
assert std[in_gap].max() > 1.5 * std[in_data].mean()

# %% [markdown]
# ## 3. An independent twin: the exact GP
#
# With the *same* hyperparameters, the exact GP posterior mean is
# $\mathbb E[f_*] = k_*^\top(K + s_n^2 I)^{-1}y$. Computed directly (normalised units, as the model stores them), it
# should agree with LGM-FF better as $M$ grows. Each model is compared with the GP of *its own* fitted
# hyperparameters, so that only the feature approximation differs; we take the median over five
# feature draws (seeds) per $M$ (three, and M up to 200, under `EED_FAST`).

# %%
def exact_gp_mean(model, x_train, y_train, x_test):
    """Exact GP posterior mean with the model's own lengthscale, signal and noise variances."""
    zt, zs = (x_train - model.z_mean[0]) / model.z_std[0], (x_test - model.z_mean[0]) / model.z_std[0]
    yn = (y_train - model.y_mean[0]) / model.y_std[0]
    ell, sf2, sn2 = model.lengthscales[0], model.signal_var[0], model.sn2[0]
    K = sf2 * np.exp(-0.5 * (zt[:, None] - zt[None, :]) ** 2 / ell**2)
    Ks = sf2 * np.exp(-0.5 * (zs[:, None] - zt[None, :]) ** 2 / ell**2)
    return model.y_mean[0] + model.y_std[0] * (Ks @ np.linalg.solve(K + sn2 * np.eye(zt.size), yn))


gp_gap, fitted_l = {}, {}
M_list, n_draws = ((10, 30, 100, 200), 3) if FAST else ((10, 30, 100, 300), 5)
for M in M_list:
    gaps, ells = [], []
    for seed in range(n_draws):                            # several feature draws per M
        model_M = LGMFF(n_frequencies=M, seed=seed).fit(x_train[:, None], y_train[:, None])
        diff = model_M.predict(x_grid[:, None])[0][:, 0] - exact_gp_mean(model_M, x_train, y_train, x_grid)
        gaps.append(np.sqrt(np.mean(diff[np.abs(x_grid) < 3] ** 2)))
        ells.append(model_M.lengthscales[0] * model_M.z_std[0])
    gp_gap[M], fitted_l[M] = np.median(gaps), (min(ells), max(ells))
    print(f"M = {M:3d}: median RMS |LGM-FF mean - exact GP mean| on [-3, 3] = {gp_gap[M]:.4f}; "
          f"fitted lengthscales {fitted_l[M][0]:.2f}-{fitted_l[M][1]:.2f}")
gp_mean = exact_gp_mean(toy, x_train, y_train, x_grid)
assert gp_gap[M_list[-1]] < 0.5 * gp_gap[10]

# %% [markdown]
# With a few hundred features the feature model is within ~0.02 of the exact GP (the noise is 0.1).
# The spread of the fitted lengthscales is a lesson too: with random features the marginal likelihood
# has several local optima, and which one L-BFGS-B finds depends on the feature draw; the noise level
# comes out consistently.

# %% [markdown]
# ## 4. The cost does not depend on $N$
#
# The model keeps only $\Phi^\top\Phi$ ($2M\times2M$) and $\Phi^\top Y$ ($2M\times D$): adding samples is a sum, and
# predicting or moment matching never touches the $N$ rows again. `update` (fixed hyperparameters)
# must therefore equal conditioning on all the data at once:

# %%
half = x_train.size // 2
incremental = LGMFF(n_frequencies=100, seed=0).fit(x_train[:half, None], y_train[:half, None])
batch = LGMFF(n_frequencies=100, seed=0).fit(x_train[:half, None], y_train[:half, None])
incremental.update(x_train[half:, None], y_train[half:, None])
batch.condition(x_train[:, None], y_train[:, None])
gap_update = np.abs(incremental.predict(x_grid[:, None])[0] - batch.predict(x_grid[:, None])[0]).max()
print(f"update() vs condition() on all data: max difference {gap_update:.1e}")
print(f"stored: Phi^T Phi {incremental.G.shape}, Phi^T Y {incremental.B.shape} after N = {incremental.N} samples")
assert gap_update < 1e-9

# %% [markdown]
# ## 5. On the replica: one-step prediction of the energy state
#
# The learner's data are transitions $(x_t, u_t) \to x_{t+1}$ at 40 Hz. Here we collect them from the replica
# standing in double support while both knees are pumped with random velocities
# $\dot\phi \in [-0.8, 0.8]$ rad/s (held 0.1 s each; the actuators are otherwise pulled back to their start),
# and record the 9-D energy state of Eq. (16) with the rear (left) leg as support.
# `TransitionModel` learns the *change* $x_{t+1} - x_t$ with one LGM-FF (inputs $[x_t, u_t] \in \mathbb R^{10}$).
# This is a teaching dataset (`tutorials/_replica_data.py`) — a stand-in for the MBRL loop's data
# (tutorial 08), not the paper's.

# %%
env = WalkerEnv()
n_episodes, n_steps = (3, 160) if FAST else (6, 200)
(X_train, U_train, Xn_train), (X_test, U_test, Xn_test) = train_and_test(env, n_episodes, n_steps)
names = states.EnergyState.names()
print(f"{len(X_train)} training and {len(X_test)} test transitions of the {len(names)}-D energy state")

start = time.perf_counter()
dynamics = TransitionModel(n_frequencies=50 if FAST else 100, seed=0).fit(X_train, U_train, Xn_train)
print(f"fit (hyperparameters by NLML, M = {dynamics.lgmff.M}) in {time.perf_counter() - start:.1f} s")

pred_mean, pred_var = dynamics.predict(X_test, U_test)
rmse = np.sqrt(np.mean((pred_mean - Xn_test) ** 2, axis=0))
stay = np.sqrt(np.mean((X_test - Xn_test) ** 2, axis=0))      # "the state stays" baseline
calib = np.sqrt(np.mean(pred_var, axis=0)) / rmse
print(f"{'entry':8s} {'RMSE':>9s} {'stays':>9s} {'ratio':>6s} {'pred.std/RMSE':>14s}")
for i, name in enumerate(names):
    print(f"{name:8s} {rmse[i]:9.5f} {stay[i]:9.5f} {rmse[i] / stay[i]:6.2f} {calib[i]:14.2f}")
assert np.all(rmse < stay)            # the model beats "nothing changes" on every entry

# %% [markdown]
# The model beats "the state stays" on every entry (ratio < 1). With the full dataset (not
# `EED_FAST`: 1000 training transitions, M = 100) we measured ratios 0.14-0.32 and a predicted standard
# deviation 1.0-1.3 times the actual error: the uncertainty the planner propagates (tutorial 05) means
# something. With `EED_FAST`'s 320 transitions and M = 50 the ratios are 0.4-0.85 and the model is
# over-confident by about 2x on the held-out episode — more data is the cure, which is what the MBRL
# loop collects trial after trial.

# %%
fig, (ax_k, ax_t, ax_r) = plt.subplots(1, 3, figsize=(13, 3.8))
ax_k.plot(delta, exact_kernel, "k", lw=2, label="SE kernel")
for M, k_M in rff_kernels.items():
    ax_k.plot(delta, k_M, lw=1, label=f"RFF, M = {M}")
ax_k.set_xlabel(r"$(z - z')/l$")
ax_k.set_title("random Fourier features", fontsize=10)
ax_k.legend(fontsize=7)
ax_t.fill_between(x_grid, mean - 2 * std, mean + 2 * std, color="C0", alpha=0.25, label=r"LGM-FF $\pm 2\sigma$")
ax_t.plot(x_grid, mean, "C0", label="LGM-FF mean (M = 100)")
ax_t.plot(x_grid, gp_mean, "k--", lw=1, label="exact GP mean")
ax_t.plot(x_train, y_train, ".", color="0.3", ms=3, label="data")
ax_t.set_ylim(-3, 3)
ax_t.set_xlabel("x")
ax_t.set_title("1-D toy: posterior and uncertainty", fontsize=10)
ax_t.legend(fontsize=7, loc="lower right")
i_S = names.index("E_S")
steps = np.arange(len(X_test))
ax_r.fill_between(steps, pred_mean[:, i_S] - 2 * np.sqrt(pred_var[:, i_S]),
                  pred_mean[:, i_S] + 2 * np.sqrt(pred_var[:, i_S]), color="C1", alpha=0.3, label=r"one-step $\pm 2\sigma$")
ax_r.plot(steps, Xn_test[:, i_S], "k", lw=1, label=r"replica $E_S$")
ax_r.set_xlabel("test step (25 ms)")
ax_r.set_ylabel("J")
ax_r.set_title(r"replica: one-step prediction of $E_S$", fontsize=10)
ax_r.legend(fontsize=7)
fig.tight_layout()
save(fig, "tutorial_04_lgmff")

# %% [markdown]
# ## Exercise
#
# The model works in *normalised* inputs: `toy.lengthscales` is in units of the input's standard
# deviation. **Convert the fitted lengthscale to $x$ units** and use it to predict the value of the model's
# own random-feature kernel, $\frac1M\sum_i\cos(\Omega_i\,\Delta)$, at $\Delta$ = one lengthscale: it should be close to the SE
# kernel's $e^{-1/2}$, within the Monte Carlo error $\approx 3/\sqrt M$. The check uses the model's raw-space
# frequencies `toy.arrays.Omega`.

# %%
# --- your answer (solution filled in; cover it and try first) ---
my_lengthscale_x = toy.lengthscales[0] * toy.z_std[0]
my_kernel_value = np.exp(-0.5)
# --- self-check ---
rff_at_l = np.cos(toy.arrays.Omega[:, 0] * my_lengthscale_x).mean()
print(f"lengthscale {my_lengthscale_x:.3f}; RFF kernel there {rff_at_l:.3f}, SE kernel {my_kernel_value:.3f}")
assert abs(rff_at_l - my_kernel_value) < 3 / np.sqrt(toy.M), "is the lengthscale in x units?"
