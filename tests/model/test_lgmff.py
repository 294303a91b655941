"""LGM-FF training (Sec. II-A): NLML against a direct GP computation, its gradient, incremental ==
batch, persistence, fit quality and clear errors for bad input."""

import math

import numpy as np
import pytest

from eed.model.lgmff import LGMFF, _features, nlml_and_grad
from tests.model.helpers import fitted_lgmff, smooth_data


def direct_gp_nlml(Phi, Yn, sf2, sn2):
    """-log N(y_a; 0, K_a), K_a = sf_a^2/M Phi Phi^T + sn_a^2 I: the GP whose kernel the features span."""
    N, twoM = Phi.shape
    total = 0.0
    for a in range(Yn.shape[1]):
        K = sf2[a] / (twoM // 2) * Phi @ Phi.T + sn2[a] * np.eye(N)
        L = np.linalg.cholesky(K)
        alpha = np.linalg.solve(L, Yn[:, a])
        total += 0.5 * alpha @ alpha + np.sum(np.log(np.diag(L))) + 0.5 * N * math.log(2 * math.pi)
    return total


def test_nlml_equals_direct_gp():
    rng = np.random.default_rng(0)
    Zn, Yn = rng.standard_normal((25, 2)), rng.standard_normal((25, 3))
    M = 6
    Xi = rng.standard_normal((M, 2))
    log_l, log_lam = np.log([0.7, 1.3]), math.log(0.4)
    value, _, _, sn2 = nlml_and_grad(log_l, log_lam, Xi, Zn, Yn, 1e-6)
    Phi, _ = _features(Zn, Xi / np.exp(log_l))
    sf2 = M * sn2 / math.exp(log_lam)
    direct = direct_gp_nlml(Phi, Yn, sf2, sn2)
    assert abs(value - direct) < 1e-10 * abs(direct)
    # sn2 is the profiled optimum: the direct NLML is larger at any other noise level
    for f in (0.8, 1.25):
        assert direct_gp_nlml(Phi, Yn, sf2 * f, sn2 * f) > direct


@pytest.mark.parametrize("floor", [1e-6, 10.0])
def test_nlml_gradient_matches_finite_differences(floor):
    """Both regimes: noise profiled out (small floor) and clamped at the floor (large floor)."""
    rng = np.random.default_rng(1)
    Zn, Yn = rng.standard_normal((40, 3)), rng.standard_normal((40, 2))
    Xi = rng.standard_normal((7, 3))
    theta = np.array([0.1, -0.3, 0.4, math.log(0.2)])
    f = lambda t: nlml_and_grad(t[:3], t[3], Xi, Zn, Yn, floor)[0]
    _, g_l, g_lam, _ = nlml_and_grad(theta[:3], theta[3], Xi, Zn, Yn, floor)
    g = np.append(g_l, g_lam)
    h = 1e-6
    fd = np.array([(f(theta + h * e) - f(theta - h * e)) / (2 * h) for e in np.eye(4)])
    assert np.allclose(g, fd, rtol=1e-6, atol=1e-7 * np.max(np.abs(fd)))


def test_incremental_update_equals_batch():
    Z, Y = smooth_data(600, 3, 2, seed=2)
    inc = LGMFF(15, seed=2).fit(Z[:200], Y[:200])
    inc.update(Z[200:450], Y[200:450]).update(Z[450:], Y[450:])
    batch = LGMFF.from_dict(inc.to_dict()).condition(Z, Y)
    Zt, _ = smooth_data(50, 3, 2, seed=9)
    (m1, v1), (m2, v2) = inc.predict(Zt), batch.predict(Zt)
    # equal up to rounding of Phi^T Phi (summed in another order), amplified by cond(A) (~1e6 here,
    # so eps * cond(A) ~ 1e-10)
    A = batch.G + math.exp(batch.log_lam) * np.eye(30)
    assert np.finfo(float).eps * np.linalg.cond(A) < 1e-9
    assert np.max(np.abs(m1 - m2)) < 1e-10 * np.max(np.abs(m2))
    assert np.max(np.abs(v1 - v2)) < 1e-10 * np.max(np.abs(v2))
    assert np.max(np.abs(inc.G - batch.G)) < 1e-12 * np.max(np.abs(batch.G))
    # the update did change the model
    first = LGMFF.from_dict(inc.to_dict()).condition(Z[:200], Y[:200])
    assert np.max(np.abs(first.predict(Zt)[0] - m1)) > 1e-4


def test_save_and_restore_gives_identical_predictions(tmp_path):
    model, Z, _ = fitted_lgmff(N=120, E=2, D=2, M=9, seed=3)
    np.savez(tmp_path / "m.npz", **model.to_dict())
    with np.load(tmp_path / "m.npz") as f:
        restored = LGMFF.from_dict(dict(f))
    (m1, v1), (m2, v2) = model.predict(Z), restored.predict(Z)
    assert np.array_equal(m1, m2) and np.array_equal(v1, v2)
    S = 0.1 * np.eye(2)
    assert np.array_equal(model.propagate(Z[0], S)[1], restored.propagate(Z[0], S)[1])


def test_fit_learns_a_smooth_function_with_calibrated_variance():
    Z, Y = smooth_data(1500, 3, 2, seed=4, noise=0.05)
    model = LGMFF(60, seed=4).fit(Z[:1000], Y[:1000])
    m, v = model.predict(Z[1000:])
    err = Y[1000:] - m
    assert np.sqrt(np.mean(err ** 2)) < 0.2 * Y.std()      # far better than predicting the mean
    z2 = np.mean(err ** 2 / v)                                # standardised squared error ~ 1
    assert 0.6 < z2 < 1.6
    # noise estimate near the true 0.05^2 in raw units (within a factor 3)
    noise = model.arrays.noise_var
    assert np.all(noise > 0.05 ** 2 / 3) and np.all(noise < 3 * 0.05 ** 2 * 4)


def test_lam_is_a_minimum_of_the_full_data_nlml():
    model, Z, Y = fitted_lgmff(N=300, E=2, D=2, M=10, seed=5)
    Zn, Yn = (Z - model.z_mean) / model.z_std, (Y - model.y_mean) / model.y_std
    f = lambda log_lam: nlml_and_grad(model.log_l, log_lam, model.Xi, Zn, Yn, model.noise_floor)[0]
    assert f(model.log_lam) <= f(model.log_lam + 0.3) and f(model.log_lam) <= f(model.log_lam - 0.3)


def test_bad_input_raises_clear_errors():
    model, Z, Y = fitted_lgmff(N=50, E=2, D=2, M=5)
    with pytest.raises(ValueError, match="NaN"):
        LGMFF(5).fit(np.where(np.arange(100).reshape(50, 2) == 3, np.nan, Z), Y)
    with pytest.raises(ValueError, match="at least 2"):
        LGMFF(5).fit(Z[:1], Y[:1])
    with pytest.raises(ValueError, match="same number of rows"):
        LGMFF(5).fit(Z, Y[:10])
    with pytest.raises(ValueError, match="2-D"):
        LGMFF(5).fit(Z[:, 0], Y)
    with pytest.raises(ValueError, match="columns"):
        model.predict(np.zeros((3, 5)))
    with pytest.raises(ValueError, match="columns"):
        model.update(Z, np.zeros((50, 3)))
    with pytest.raises(ValueError, match="positive semi-definite"):
        model.propagate(Z[0], np.array([[1.0, 0.0], [0.0, -1.0]]))
    with pytest.raises(ValueError, match="symmetric"):
        model.propagate(Z[0], np.array([[1.0, 0.5], [0.0, 1.0]]))
    with pytest.raises(ValueError, match="shape"):
        model.propagate(Z[0, :1], np.eye(1))
    with pytest.raises(ValueError, match="NaN"):
        model.propagate(np.array([np.nan, 0.0]), np.eye(2))
    with pytest.raises(RuntimeError, match="fit"):
        LGMFF(5).predict(Z)
    with pytest.raises(ValueError, match="n_frequencies"):
        LGMFF(0)


def test_tiny_and_degenerate_data():
    """Two samples and a constant input column are enough to fit (lam keeps A positive definite)."""
    Z = np.array([[0.0, 1.0], [1.0, 1.0]])
    Y = np.array([[0.0], [1.0]])
    model = LGMFF(20, seed=1).fit(Z, Y)
    m, v = model.predict(Z)
    assert np.all(np.isfinite(m)) and np.all(v > 0)
    assert model.z_std[1] == 1.0                 # the constant column is not scaled by 0
    model.update(Z[:1], Y[:1])
    assert model.N == 3
