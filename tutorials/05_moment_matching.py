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
# # 05 · Moment matching: pushing a Gaussian through the model (Eq. 1), checked by Monte Carlo
#
# The planner (tutorial 06) does not predict one future state but a *distribution*: from the
# current belief $p(x_t) = \mathcal N(\mu, \Sigma)$ and a control $u_t$, Eq. (1) gives
#
# $$p(x_{t+1}) = f_M(p(x_t), u_t) = \int f(x_t, u_t)\,p(x_t)\,dx_t \approx \mathcal N(\mu_{t+1}, \Sigma_{t+1}),$$
#
# "obtained by exploiting moment matching" with analytic solutions for LGM-FF (Sec. II-A). This
# tutorial shows where those analytic moments come from and checks them against brute force.
#
# **You will learn**
#
# 1. the one identity behind it: $\mathbb E[\cos(\omega^\top z - b)] = e^{-\omega^\top\Sigma\omega/2}\cos(\omega^\top\mu - b)$ for $z \sim \mathcal N(\mu, \Sigma)$;
# 2. that `LGMFF.propagate` returns the *exact* mean and covariance of the model's output under a
#    Gaussian input — Monte Carlo converges to it as $1/\sqrt n$;
# 3. what moment matching gives up: the shape (a bimodal output becomes a Gaussian);
# 4. the delta model's step $x' = x + f(x, u)$ with its input-output covariance, and multi-step
#    rollouts on the replica's energy state against Monte Carlo.

# %%
import matplotlib.pyplot as plt
import numpy as np

from eed.model.lgmff import LGMFF
from eed.model.transition import TransitionModel
from eed.sim.env import WalkerEnv

from _figures import FAST, save
from _replica_data import train_and_test

rng = np.random.default_rng(5)

# %% [markdown]
# ## 1. The identity
#
# For a scalar $q = \omega^\top z - b$ with $z \sim \mathcal N(\mu, \Sigma)$, $q \sim \mathcal N(\omega^\top\mu - b,\ \omega^\top\Sigma\omega)$, and the characteristic
# function of a Gaussian gives $\mathbb E[e^{iq}] = e^{i\,\mathbb E q - \mathrm{Var}\,q/2}$. Its real and imaginary parts are
# $\mathbb E[\cos q] = \kappa\cos\bar q$ and $\mathbb E[\sin q] = \kappa\sin\bar q$ with $\kappa = e^{-\mathrm{Var}\,q/2}$: uncertainty *damps* each feature,
# the more the higher its frequency. Products of two features reduce to the same identity via
# $\cos a\cos b = \tfrac12[\cos(a-b) + \cos(a+b)]$, which gives the second moments (`eed/model/moments.py`).

# %%
omega, b, mu_z, var_z = 2.0, 0.3, 0.4, 0.25
z = rng.normal(mu_z, np.sqrt(var_z), 200_000)
closed = np.exp(-0.5 * omega**2 * var_z) * np.cos(omega * mu_z - b)
print(f"E[cos(2 z - 0.3)], z ~ N(0.4, 0.25): closed form {closed:.5f}, Monte Carlo {np.cos(omega * z - b).mean():.5f}")
assert abs(closed - np.cos(omega * z - b).mean()) < 5 * np.cos(omega * z - b).std() / np.sqrt(z.size)

# %% [markdown]
# ## 2. Through a fitted model, against Monte Carlo
#
# Fit a 1-D LGM-FF to $y = \sin 2x + 0.2x + \epsilon$ (as in tutorial 04), then push
# $x \sim \mathcal N(0.3, \sigma^2)$ through it. The Monte Carlo twin samples $x_i$, asks the model for its
# predictive mean and variance at each $x_i$ (`predict`: noise plus weight uncertainty) and combines them
# by the law of total variance, $\mathrm{Var}[y] = \mathrm{Var}_i[\mathbb E(y\mid x_i)] + \mathbb E_i[\mathrm{Var}(y\mid x_i)]$. That is the exact
# output distribution of the model, so the moments must agree up to Monte Carlo error.

# %%
x_train = rng.uniform(-3.0, 3.0, 200)
y_train = np.sin(2 * x_train) + 0.2 * x_train + 0.1 * rng.standard_normal(x_train.size)
toy = LGMFF(n_frequencies=100, seed=0).fit(x_train[:, None], y_train[:, None])


def monte_carlo_moments(model, mu, sigma, n, seed):
    """Mean and variance of the model's output for x ~ N(mu, sigma^2), from n samples, and the samples."""
    xs = np.random.default_rng(seed).normal(mu, sigma, n)
    mean_i, var_i = model.predict(xs[:, None])
    ys = mean_i[:, 0] + np.sqrt(var_i[:, 0]) * np.random.default_rng(seed + 1).standard_normal(n)
    return mean_i[:, 0].mean(), mean_i[:, 0].var() + var_i[:, 0].mean(), ys


n_mc = 20_000 if FAST else 200_000
results = {}
for sigma in (0.1, 0.5, 1.5):
    m_mm, S_mm, C_mm = toy.propagate(np.array([0.3]), np.array([[sigma**2]]))
    m_mc, v_mc, ys = monte_carlo_moments(toy, 0.3, sigma, n_mc, seed=11)
    results[sigma] = (m_mm[0], S_mm[0, 0], ys)
    se_mean = np.sqrt(v_mc / n_mc)
    print(f"sigma = {sigma}: mean MM {m_mm[0]:+.4f} vs MC {m_mc:+.4f} (+- {se_mean:.4f}); "
          f"var MM {S_mm[0, 0]:.4f} vs MC {v_mc:.4f}")
    assert abs(m_mm[0] - m_mc) < 5 * se_mean
    assert abs(S_mm[0, 0] - v_mc) < 0.05 * v_mc

# %% [markdown]
# How fast does Monte Carlo get there? Its RMS error in the mean (over 10 seeds, 6 under `EED_FAST`) falls like $1/\sqrt n$; the analytic moments
# cost one evaluation — $\mathcal O(M^2(E + D))$, independent of the number of training samples.

# %%
m_exact = toy.propagate(np.array([0.3]), np.array([[0.5**2]]))[0][0]
n_list = np.array([100, 300, 1000, 3000, 10_000] + ([] if FAST else [30_000, 100_000]))
mc_error = np.array([np.sqrt(np.mean([(monte_carlo_moments(toy, 0.3, 0.5, n, seed)[0] - m_exact) ** 2
                                      for seed in range(0, 12 if FAST else 20, 2)])) for n in n_list])
slope = np.polyfit(np.log(n_list), np.log(mc_error), 1)[0]
print(f"Monte Carlo error of the mean ~ n^{slope:.2f} (expected -0.5)")
assert -0.7 < slope < -0.3

# %% [markdown]
# ## 3. The delta model and its input-output covariance
#
# `TransitionModel` learns the change, $x_{t+1} = x_t + f(x_t, u_t)$. The mean is simply $\mu + \mathbb E[f]$, but the
# covariance needs the cross term:
#
# $$\Sigma_{t+1} = \Sigma + \mathrm{Var}[f] + \mathrm{Cov}[x, f] + \mathrm{Cov}[x, f]^\top,$$
#
# and `propagate` returns $\mathrm{Cov}[z, f]$ in closed form (Stein's lemma: $\Sigma\,\Omega^\top G$). Leaving it out is
# not a small error: the design note measured 40 % on its test. Here a 1-D system with
# $x' = x + 0.2\sin(2x)$ (which pulls states together near the fixed point at $\pi/2$):

# %%
x1 = rng.uniform(-1.0, 3.0, 300)
u1 = np.zeros((x1.size, 1))
x1_next = x1 + 0.2 * np.sin(2 * x1) + 0.01 * rng.standard_normal(x1.size)
contracting = TransitionModel(n_frequencies=60, seed=0).fit(x1[:, None], u1, x1_next[:, None])
mu0, S0 = np.array([1.2]), np.array([[0.3**2]])
mu1, S1 = contracting.step(mu0, S0, np.zeros(1))
m_f, S_f, C_zf = contracting.lgmff.propagate(np.append(mu0, 0.0), np.diag([S0[0, 0], 0.0]))
xs = rng.normal(mu0[0], np.sqrt(S0[0, 0]), n_mc)
mean_next, var_next = contracting.predict(xs[:, None], np.zeros((n_mc, 1)))
print(f"Var[x'] with the cross term   : {S0[0, 0] + S_f[0, 0] + 2 * C_zf[0, 0]:.5f}  (TransitionModel.step: {S1[0, 0]:.5f})")
print(f"Var[x'] without the cross term: {S0[0, 0] + S_f[0, 0]:.5f}")
print(f"Monte Carlo                   : {mean_next[:, 0].var() + var_next[:, 0].mean():.5f}")
assert abs(S1[0, 0] - (mean_next[:, 0].var() + var_next[:, 0].mean())) < 0.05 * S1[0, 0]

# %% [markdown]
# ## 4. Multi-step rollouts on the replica's energy state
#
# The planner chains Eq. (1) over its horizon ($H = 3$, Sec. III-D): each step's Gaussian is the
# next step's input. Monte Carlo instead carries the actual (non-Gaussian) cloud of samples. On the
# 9-D energy state of the pumping replica (data as in tutorial 04) we start from a test state with a
# small uncertainty, apply the recorded controls, and compare.

# %%
env = WalkerEnv()
n_episodes, n_steps = (3, 160) if FAST else (6, 200)
(X_train, U_train, Xn_train), (X_test, U_test, Xn_test) = train_and_test(env, n_episodes, n_steps)
dynamics = TransitionModel(n_frequencies=50 if FAST else 100, seed=0).fit(X_train, U_train, Xn_train)

H_long = 12
t0 = 40
mu_start = X_test[t0]
S_start = np.diag((0.05 * X_train.std(axis=0)) ** 2)
rollout = dynamics.rollout(mu_start, S_start, U_test[t0:t0 + H_long])
mm_mean = np.array([mu_start] + [m for m, _ in rollout])
mm_std = np.array([np.sqrt(np.diag(S_start))] + [np.sqrt(np.diag(S)) for _, S in rollout])

n_cloud = 5_000 if FAST else 20_000
cloud = np.random.default_rng(3).multivariate_normal(mu_start, S_start, n_cloud)
mc_mean, mc_std = [cloud.mean(axis=0)], [cloud.std(axis=0)]
noise = np.random.default_rng(4)
for u in U_test[t0:t0 + H_long]:
    mean_i, var_i = dynamics.predict(cloud, np.repeat(u[None, :], n_cloud, axis=0))
    cloud = mean_i + np.sqrt(var_i) * noise.standard_normal(cloud.shape)
    mc_mean.append(cloud.mean(axis=0))
    mc_std.append(cloud.std(axis=0))
mc_mean, mc_std = np.array(mc_mean), np.array(mc_std)

names = ["phi_swg", "psi_swg", "phi_sup", "psi_sup", "theta_T", "E_g", "E_R", "E_T", "E_S"]
for h in (1, 3, H_long):
    rel = np.abs(mm_mean[h] - mc_mean[h]) / mc_std[h]
    ratio = mm_std[h] / mc_std[h]
    print(f"step {h:2d}: |mean MM - MC| / std_MC max {rel.max():.3f}; std MM / std MC in [{ratio.min():.2f}, {ratio.max():.2f}]")
h3 = 3
assert np.all(np.abs(mm_mean[h3] - mc_mean[h3]) < 0.2 * mc_std[h3] + 1e-9)
assert np.all(np.abs(mm_std[h3] / mc_std[h3] - 1.0) < 0.1)

# %% [markdown]
# Over the planner's three steps the Gaussian of Eq. (1) and the Monte Carlo cloud agree closely
# (we measured: means within 0.03 standard deviations, standard deviations within 3 %). Further out
# the cloud stops being Gaussian and moment matching *under-estimates* its spread — at 12 steps we
# measured standard-deviation ratios down to about 0.4 on some entries (right panel: the dotted Monte
# Carlo band opens wider than the green one). One more reason for a short horizon with re-planning at
# every step (Eq. 2's receding horizon).

# %%
fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
ax = axes[0]
x_grid = np.linspace(-3, 3, 300)
f_mean = toy.predict(x_grid[:, None])[0][:, 0]
ax.plot(x_grid, f_mean, "k", lw=1.5, label="model mean")
for sigma, color in ((0.5, "C0"), (1.5, "C3")):
    ax.plot(x_grid, np.exp(-0.5 * (x_grid - 0.3) ** 2 / sigma**2) - 2.2, color=color,
            label=rf"input $\mathcal{{N}}(0.3, {sigma}^2)$ (scaled)")
ax.set_xlabel("x")
ax.set_ylabel("y")
ax.set_title("1-D model and two input beliefs", fontsize=10)
ax.legend(fontsize=7, loc="upper left")
ax = axes[1]
y_axis = np.linspace(-2.5, 2.5, 400)
for sigma, color in ((0.5, "C0"), (1.5, "C3")):
    m, v, ys = results[sigma]
    ax.hist(ys, bins=120, range=(-2.5, 2.5), density=True, color=color, alpha=0.35, label=f"Monte Carlo, sigma = {sigma}")
    ax.plot(y_axis, np.exp(-0.5 * (y_axis - m) ** 2 / v) / np.sqrt(2 * np.pi * v), color=color, lw=2,
            label="moment-matched Gaussian")
ax.set_xlabel("y")
ax.set_title("same mean and variance, not the same shape", fontsize=10)
ax.legend(fontsize=7)
ax = axes[2]
i_g = names.index("E_g")
steps = np.arange(H_long + 1)
ax.fill_between(steps, mm_mean[:, i_g] - 2 * mm_std[:, i_g], mm_mean[:, i_g] + 2 * mm_std[:, i_g],
                color="C2", alpha=0.3, label=r"Eq. (1) rollout $\pm 2\sigma$")
ax.plot(steps, mc_mean[:, i_g] - 2 * mc_std[:, i_g], "k:", lw=1, label=r"Monte Carlo $\pm 2\sigma$")
ax.plot(steps, mc_mean[:, i_g] + 2 * mc_std[:, i_g], "k:", lw=1)
ax.plot(steps, mm_mean[:, i_g], "C2", lw=1.5)
ax.plot(steps, Xn_test[t0 - 1:t0 + H_long, i_g], "k.-", lw=0.8, label="replica")
ax.axvline(3, color="0.6", lw=0.8)
ax.set_xlabel("prediction step (25 ms); planner horizon H = 3")
ax.set_ylabel(r"$E_g$ (J)")
ax.set_title("replica energy state: rollout vs Monte Carlo", fontsize=10)
ax.legend(fontsize=7)
fig.tight_layout()
save(fig, "tutorial_05_moment_matching")

# %% [markdown]
# ## Exercise
#
# Using only `contracting.lgmff.propagate` (the moments of $f$) and the formulas of section 3, **compute
# the mean and variance of $x_{t+1}$ for $x_t \sim \mathcal N(0.0, 0.2^2)$** by hand. Then say whether the model
# contracts the belief here (is $\mathrm{Var}[x_{t+1}] < \mathrm{Var}[x_t]$?). The check is `TransitionModel.step`.

# %%
# --- your answer (solution filled in; cover it and try first) ---
my_mu, my_var = 0.0, 0.2**2
f_mean, f_cov, zf_cov = contracting.lgmff.propagate(np.array([my_mu, 0.0]), np.diag([my_var, 0.0]))
my_next_mean = my_mu + f_mean[0]
my_next_var = my_var + f_cov[0, 0] + 2 * zf_cov[0, 0]
my_contracts = my_next_var < my_var
# --- self-check ---
ref_mean, ref_cov = contracting.step(np.array([my_mu]), np.array([[my_var]]), np.zeros(1))
assert abs(my_next_mean - ref_mean[0]) < 1e-10 and abs(my_next_var - ref_cov[0, 0]) < 1e-10
assert my_contracts == (ref_cov[0, 0] < my_var)
print(f"x' ~ N({my_next_mean:.4f}, {my_next_var:.5f}); contracts: {my_contracts}: correct")
