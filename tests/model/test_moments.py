"""Exact moment matching (Eq. 1) of LGM-FF against independent twins: Gauss-Hermite quadrature,
Monte Carlo, the S -> 0 limit and the explicit 2M x 2M second-moment matrix."""

import numpy as np
import pytest

from eed.model import moments
from tests.model.helpers import fitted_lgmff, gauss_hermite, random_spd


def quadrature_moments(model, mu, S, n=40):
    nodes, w = gauss_hermite(mu, S, n)
    mean_z, var_z = model.predict(nodes)
    Ey = w @ mean_z
    dev = mean_z - Ey
    cov = (dev * w[:, None]).T @ dev + np.diag(w @ var_z)
    cov_zy = ((nodes - mu) * w[:, None]).T @ dev
    return Ey, cov, cov_zy


def rel_err(a, b):
    return np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300)


@pytest.mark.parametrize("E,D,seed", [(1, 2, 0), (2, 2, 1), (3, 2, 2)])
def test_propagate_matches_gauss_hermite(E, D, seed):
    model, Z, _ = fitted_lgmff(N=150, E=E, D=D, M=10, seed=seed)
    rng = np.random.default_rng(seed)
    mu = Z.mean(0) + 0.3 * rng.standard_normal(E)
    S = random_spd(E, 0.15, rng)
    mean, cov, cov_zy = model.propagate(mu, S)
    Ey, C, Czy = quadrature_moments(model, mu, S, n=40 if E < 3 else 30)
    assert rel_err(mean, Ey) < 1e-10
    assert rel_err(cov, C) < 1e-10
    assert rel_err(cov_zy, Czy) < 1e-10
    # the moments are not trivially small: the input uncertainty does change them
    mean0, cov0, _ = model.propagate(mu, np.zeros((E, E)))
    assert np.max(np.abs(cov - cov0)) > 1e-3


def test_propagate_matches_monte_carlo_high_dimensional():
    """E = 11, D = 9 (the energy-state model's sizes): every |analytic - MC| / SE < 5."""
    model, Z, _ = fitted_lgmff(N=400, E=11, D=9, M=20, seed=3)
    rng = np.random.default_rng(3)
    mu = Z.mean(0) + 0.2 * rng.standard_normal(11)
    S = random_spd(11, 0.3, rng)
    mean, cov, cov_zy = model.propagate(mu, S)
    n = 100_000
    z = rng.multivariate_normal(mu, S, size=n)
    m, v = model.predict(z)
    y = m + np.sqrt(v) * rng.standard_normal(m.shape)
    y_mc = y.mean(0)
    se_mean = y.std(0) / np.sqrt(n)
    dy, dz = y - y_mc, z - z.mean(0)
    prod = np.einsum("na,nb->nab", dy, dy)
    cov_mc, se_cov = prod.mean(0), prod.std(0) / np.sqrt(n)
    prod_zy = np.einsum("ne,na->nea", dz, dy)
    czy_mc, se_czy = prod_zy.mean(0), prod_zy.std(0) / np.sqrt(n)
    assert np.max(np.abs(mean - y_mc) / se_mean) < 5
    assert np.max(np.abs(cov - cov_mc) / se_cov) < 5
    assert np.max(np.abs(cov_zy - czy_mc) / se_czy) < 5
    # and the check has power: the S = 0 prediction at mu fails it
    mean0, cov0, _ = model.propagate(mu, np.zeros((11, 11)))
    assert np.max(np.abs(cov0 - cov_mc) / se_cov) > 5


def test_zero_covariance_is_the_point_prediction():
    model, Z, _ = fitted_lgmff(N=200, E=3, D=2, M=15, seed=4)
    mu = Z[7]
    mean, cov, cov_zy = model.propagate(mu, np.zeros((3, 3)))
    m, v = model.predict(mu[None])
    assert np.max(np.abs(mean - m[0])) < 1e-12
    assert np.max(np.abs(np.diag(cov) - v[0])) < 1e-12
    assert np.max(np.abs(cov - np.diag(np.diag(cov)))) < 1e-12
    assert np.max(np.abs(cov_zy)) == 0.0
    # continuity: a tiny S gives (nearly) the same moments
    mean_t, cov_t, _ = model.propagate(mu, 1e-14 * np.eye(3))
    assert np.max(np.abs(mean_t - m[0])) < 1e-12
    assert np.max(np.abs(cov_t - cov)) < 1e-12


def test_m_by_m_forms_equal_the_explicit_second_moment():
    """W^T Q W = alpha^T Ap alpha + beta^T Am beta and tr(A^-1 Q) from the M x M blocks."""
    model, Z, _ = fitted_lgmff(N=100, E=2, D=3, M=8, seed=5)
    a = model.arrays
    rng = np.random.default_rng(5)
    mu, S = Z[0], random_spd(2, 0.5, rng)
    q = a.Omega @ mu - a.b
    P = a.Omega @ S @ a.Omega.T
    kappa, c, s, Em, Ep = moments.feature_moment_matrices(q, P)
    Ap, Am = 0.5 * (Em + Ep), 0.5 * (Em - Ep)
    Q = moments.second_moment(c, s, Ap, Am)
    W = np.vstack([a.Wc, a.Ws])
    alpha = c[:, None] * a.Wc + s[:, None] * a.Ws
    beta = s[:, None] * a.Wc - c[:, None] * a.Ws
    assert np.allclose(W.T @ Q @ W, alpha.T @ Ap @ alpha + beta.T @ Am @ beta, rtol=1e-12, atol=1e-13)
    Ainv = np.block([[a.Bcc, a.Bsc.T], [a.Bsc, a.Bss]])
    assert abs(np.sum(Ainv * Q) - moments.uncertainty_trace(c, s, Ap, Am, a.Bcc, a.Bss, a.Bsc)) < 1e-12
    # Q is a second moment: symmetric PSD, and E[phi] phi-consistent at S = 0
    assert np.allclose(Q, Q.T) and np.linalg.eigvalsh(Q)[0] > -1e-12


def test_huge_input_covariance_does_not_overflow():
    model, Z, _ = fitted_lgmff(N=100, E=2, D=2, M=8, seed=6)
    mean, cov, cov_zy = model.propagate(Z[0], 1e6 * np.eye(2))
    assert np.all(np.isfinite(mean)) and np.all(np.isfinite(cov)) and np.all(np.isfinite(cov_zy))
    # all features average out: the mean tends to y_mean and cov to the prior-ish noise level
    assert np.max(np.abs(mean - model.y_mean)) < 1e-6
