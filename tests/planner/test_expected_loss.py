"""Closed-form expected saturating loss (Eq. 21, 23 under Eq. 2) against numerical integration and
finite differences."""

import math

import numpy as np
import pytest
from scipy import integrate

from eed.planner.losses import SaturatingLoss, expected_exp_abs, expected_loss


def quad_g(m, v):
    s = math.sqrt(v)
    f = lambda r: math.exp(-abs(r)) * math.exp(-0.5 * (r - m) ** 2 / v) / (s * math.sqrt(2 * math.pi))
    lo, hi = m - 40 * s, m + 40 * s
    parts = [(lo, 0.0), (0.0, hi)] if lo < 0.0 < hi else [(lo, hi)]
    return sum(integrate.quad(f, a, b, epsabs=0, epsrel=1e-13, limit=200)[0] for a, b in parts)


@pytest.mark.parametrize("m,v", [(0.0, 1.0), (0.3, 0.01), (-2.0, 0.5), (5.0, 4.0), (-0.05, 1e-4),
                                 (10.0, 0.2), (0.7, 30.0)])
def test_g_matches_quadrature(m, v):
    g, _, _ = expected_exp_abs(m, v)
    assert abs(g - quad_g(m, v)) < 1e-10 * max(quad_g(m, v), 1e-300)


def test_g_limits():
    # v -> 0: the deterministic loss exp(-|m|)
    for m in (-1.0, 0.0, 0.4):
        assert abs(expected_exp_abs(m, 0.0)[0] - math.exp(-abs(m))) < 1e-6
    # extreme arguments stay finite and in (0, 1]
    g, gm, gv = expected_exp_abs(np.array([-60.0, 60.0, 0.0, 1e3]), np.array([1e-12, 1e-12, 1e4, 1e-6]))
    assert np.all(np.isfinite(g)) and np.all(np.isfinite(gm)) and np.all(np.isfinite(gv))
    assert np.all((g >= 0) & (g <= 1))
    assert abs(g[0] - math.exp(-60.0)) < 1e-12 * math.exp(-60.0)   # exp(-1000) underflows to 0: fine


@pytest.mark.parametrize("m,v", [(0.2, 0.3), (-1.5, 0.05), (3.0, 2.0), (0.0, 0.7)])
def test_g_gradients_match_finite_differences(m, v):
    _, gm, gv = expected_exp_abs(m, v)
    h = 1e-6
    fd_m = (expected_exp_abs(m + h, v)[0] - expected_exp_abs(m - h, v)[0]) / (2 * h)
    fd_v = (expected_exp_abs(m, v + h)[0] - expected_exp_abs(m, v - h)[0]) / (2 * h)
    assert abs(gm - fd_m) < 1e-6 * max(1.0, abs(fd_m))
    assert abs(gv - fd_v) < 1e-6 * max(1.0, abs(fd_v))


def test_weighted_sum_gradients_wrt_mu_and_S():
    rng = np.random.default_rng(0)
    D = 4
    w, C, a = np.array([0.5, 0.5]), rng.standard_normal((2, D)), rng.standard_normal(2)
    mu = rng.standard_normal(D)
    L = rng.standard_normal((D, D))
    S = 0.1 * L @ L.T
    value, g_mu, g_S = expected_loss(w, C, a, mu, S)
    # linearity: the sum of the two one-term losses
    v1 = expected_loss(w[:1], C[:1], a[:1], mu, S)[0] + expected_loss(w[1:], C[1:], a[1:], mu, S)[0]
    assert abs(value - v1) < 1e-14
    h = 1e-6
    fd_mu = [(expected_loss(w, C, a, mu + h * e, S)[0] - expected_loss(w, C, a, mu - h * e, S)[0]) / (2 * h)
             for e in np.eye(D)]
    assert np.allclose(g_mu, fd_mu, rtol=1e-6, atol=1e-9)
    for i, j in [(0, 0), (1, 3), (2, 2)]:
        E = np.zeros((D, D))
        E[i, j] = E[j, i] = h
        fd = (expected_loss(w, C, a, mu, S + E)[0] - expected_loss(w, C, a, mu, S - E)[0]) / (2 * h)
        assert abs(g_S[i, j] * (1 if i == j else 2) - fd) < 1e-6 * max(1.0, abs(fd))


def test_monte_carlo_anchor_for_eq21_form():
    """Eq. (21): one term, c = ones on 'energy' entries; check against sampling (|z| < 5)."""
    rng = np.random.default_rng(1)
    D = 5
    C = np.array([[0, 1.0, 1.0, 1.0, 0]])
    mu, S = rng.standard_normal(D), 0.2 * np.eye(D)
    value = expected_loss(np.ones(1), C, np.array([0.5]), mu, S)[0]
    x = rng.multivariate_normal(mu, S, 400_000)
    samples = -np.exp(-np.abs(0.5 - x @ C[0]))
    assert abs(value - samples.mean()) / (samples.std() / math.sqrt(len(samples))) < 5


def test_loss_validation():
    with pytest.raises(ValueError, match="weights"):
        SaturatingLoss(np.ones(2), np.ones((1, 3)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="NaN"):
        SaturatingLoss(np.ones(1), np.ones((1, 3)), np.full((3, 1), np.nan))
    loss = SaturatingLoss(np.ones(1), np.ones((1, 3)), np.zeros((4, 1)))
    assert loss.H == 4 and loss.D == 3
