"""The compiled objective (eed.planner.fast) equals the readable numpy reference to 1e-10."""

import numpy as np
import pytest
from scipy.special import log_ndtr as scipy_log_ndtr

from eed.model.lgmff import LGMFFArrays
from eed.planner.losses import SaturatingLoss
from eed.planner.pmpc import objective_numpy
from tests.model.helpers import fitted_transition, random_spd


def random_arrays(D, U, M, rng, omega_scale=1.0):
    B = rng.standard_normal((2 * M, 2 * M))
    Ainv = B @ B.T / (2 * M) + 0.1 * np.eye(2 * M)
    return LGMFFArrays(Omega=omega_scale * rng.standard_normal((M, D + U)), b=rng.standard_normal(M),
                       Wc=rng.standard_normal((M, D)) / M, Ws=rng.standard_normal((M, D)) / M,
                       y_mean=0.1 * rng.standard_normal(D), noise_var=rng.uniform(1e-4, 1e-2, D),
                       Bcc=Ainv[:M, :M].copy(), Bss=Ainv[M:, M:].copy(), Bsc=Ainv[M:, :M].copy())


def random_loss(D, H, rng, n=2):
    return SaturatingLoss(rng.uniform(0.1, 1.0, n), rng.standard_normal((n, D)), rng.standard_normal((H, n)))


def assert_same(fast_kernels, a, delta, mu, S, U_seq, loss):
    v, g, m, c = objective_numpy(a, delta, mu, S, U_seq, loss)
    vf, gf, mf, cf = fast_kernels.value_and_grad(fast_kernels.pack(a, len(mu)), delta, mu, S, U_seq, loss)
    scale = lambda x: max(1.0, np.max(np.abs(x)))
    assert abs(v - vf) <= 1e-10 * scale(v)
    assert np.max(np.abs(g - gf)) <= 1e-10 * scale(g)
    assert np.max(np.abs(m - mf)) <= 1e-10 * scale(m)
    assert np.max(np.abs(c - cf)) <= 1e-10 * scale(c)
    return g


@pytest.mark.parametrize("D,U,M,H,delta", [(1, 1, 1, 1, True), (3, 2, 7, 3, True), (3, 2, 7, 3, False),
                                           (9, 2, 20, 3, True), (4, 1, 5, 4, False)])
def test_fast_equals_readable_on_random_models(fast_kernels, D, U, M, H, delta):
    rng = np.random.default_rng(D * 100 + M)
    a = random_arrays(D, U, M, rng)
    g = assert_same(fast_kernels, a, delta, 0.3 * rng.standard_normal(D), random_spd(D, 0.05, rng),
                    rng.standard_normal((H, U)), random_loss(D, H, rng))
    assert np.max(np.abs(g)) > 1e-6           # a non-trivial gradient was compared


def test_fast_equals_readable_on_a_fitted_model_and_with_huge_covariance(fast_kernels):
    model = fitted_transition(D=3, U=2, M=10, seed=7)
    rng = np.random.default_rng(7)
    loss = random_loss(3, 3, rng)
    U_seq = rng.standard_normal((3, 2))
    assert_same(fast_kernels, model.arrays, True, np.zeros(3), random_spd(3, 0.1, rng), U_seq, loss)
    # exponent -(d_i + d_j)/2 below -276: the two-exp branch of the fast pair loop
    assert_same(fast_kernels, model.arrays, True, np.zeros(3), 1e4 * np.eye(3), U_seq, loss)
    assert_same(fast_kernels, model.arrays, True, np.zeros(3), np.zeros((3, 3)), U_seq, loss)


def test_fast_gradient_matches_finite_differences(fast_kernels):
    rng = np.random.default_rng(8)
    a = random_arrays(4, 2, 6, rng)
    p = fast_kernels.pack(a, 4)
    mu, S, loss = np.zeros(4), random_spd(4, 0.1, rng), random_loss(4, 3, rng)
    U_seq = rng.standard_normal((3, 2))
    _, g, _, _ = fast_kernels.value_and_grad(p, True, mu, S, U_seq, loss)
    h = 1e-6
    for i, j in [(0, 0), (1, 1), (2, 0)]:
        E = np.zeros_like(U_seq)
        E[i, j] = h
        fd = (fast_kernels.value_and_grad(p, True, mu, S, U_seq + E, loss)[0]
              - fast_kernels.value_and_grad(p, True, mu, S, U_seq - E, loss)[0]) / (2 * h)
        assert abs(g[i, j] - fd) < 1e-6 * max(1.0, abs(fd))


def test_log_ndtr_matches_scipy(fast_kernels):
    x = np.concatenate([np.linspace(-45, 10, 2001), [-20.0, -20.000001, -19.999999, 0.0, 37.0]])
    ours = np.array([fast_kernels.log_ndtr(v) for v in x])
    ref = scipy_log_ndtr(x)
    assert np.all(np.abs(ours - ref) <= 1e-12 * np.maximum(1.0, np.abs(ref)))
