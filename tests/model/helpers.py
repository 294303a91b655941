"""Shared test helpers: small fitted models and tensor Gauss-Hermite quadrature for N(mu, S)."""

from __future__ import annotations

import itertools

import numpy as np
from numpy.polynomial.hermite_e import hermegauss

from eed.model.lgmff import LGMFF
from eed.model.transition import TransitionModel


def smooth_data(N, E, D, seed=0, noise=0.05):
    rng = np.random.default_rng(seed)
    Z = rng.standard_normal((N, E))
    A = rng.standard_normal((E, D))
    Y = np.sin(Z @ A) + 0.3 * np.cos(Z[:, :1]) + noise * rng.standard_normal((N, D))
    return Z, Y


def fitted_lgmff(N=200, E=2, D=2, M=12, seed=0):
    Z, Y = smooth_data(N, E, D, seed)
    return LGMFF(M, seed=seed).fit(Z, Y), Z, Y


def fitted_transition(D=2, U=1, M=12, N=300, target="delta", seed=0):
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((N, D))
    Uc = rng.standard_normal((N, U))
    A = rng.standard_normal((D + U, D))
    X_next = X + 0.3 * np.sin(np.hstack([X, Uc]) @ A) + 0.02 * rng.standard_normal((N, D))
    return TransitionModel(M, seed=seed, target=target).fit(X, Uc, X_next)


def gauss_hermite(mu, S, n=40):
    """Nodes (K, E) and weights (K,) of the tensor Gauss-Hermite rule for N(mu, S) (S full rank)."""
    x, w = hermegauss(n)
    w = w / np.sqrt(2 * np.pi)
    E = len(mu)
    L = np.linalg.cholesky(S)
    xi = np.array(list(itertools.product(x, repeat=E)))
    wk = np.prod(np.array(list(itertools.product(w, repeat=E))), axis=1)
    return mu + xi @ L.T, wk


def random_spd(E, scale, rng):
    A = rng.standard_normal((E, E))
    return scale * (A @ A.T / E + 0.2 * np.eye(E))
