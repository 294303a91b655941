"""The state-transition model (Eq. 1) and its H-step rollout: exactness against quadrature over the
state, delta vs absolute targets, the adjoint against finite differences, persistence, errors."""

import numpy as np
import pytest

from eed.model.transition import TransitionModel, step_backward, step_forward
from tests.model.helpers import fitted_transition, gauss_hermite, random_spd


@pytest.mark.parametrize("target", ["delta", "absolute"])
def test_step_matches_gauss_hermite_over_the_state(target):
    model = fitted_transition(D=2, U=1, M=10, target=target, seed=1)
    rng = np.random.default_rng(1)
    mu, S, u = 0.3 * rng.standard_normal(2), random_spd(2, 0.2, rng), np.array([0.4])
    mu1, S1 = model.step(mu, S, u)
    x, w = gauss_hermite(mu, S, 40)
    m, v = model.predict(x, np.tile(u, (len(x), 1)))       # x_{t+1} mean and var at each node
    Ex = w @ m
    dev = m - Ex
    cov = (dev * w[:, None]).T @ dev + np.diag(w @ v)
    assert np.max(np.abs(mu1 - Ex)) < 1e-10 * np.max(np.abs(Ex))
    assert np.max(np.abs(S1 - cov)) < 1e-10 * np.max(np.abs(cov))


def test_delta_cross_covariance_term_matters():
    """S' = S_x + S_f + C + C^T: without C + C^T the covariance is clearly wrong (design note: 40 %)."""
    model = fitted_transition(D=2, U=1, M=10, target="delta", seed=2)
    rng = np.random.default_rng(2)
    mu, S, u = np.zeros(2), random_spd(2, 0.3, rng), np.array([0.1])
    mu1, S1, cache = step_forward(model.arrays, mu, S, u, True)
    C = cache.T.T @ cache.Gm
    assert np.max(np.abs(C + C.T)) > 0.01 * np.max(np.abs(S1))


def test_rollout_is_the_repeated_step_and_grows_uncertainty():
    model = fitted_transition(D=3, U=2, M=12, seed=3)
    mu0, S0 = np.zeros(3), 1e-4 * np.eye(3)
    U_seq = np.array([[0.1, -0.2], [0.3, 0.0], [-0.1, 0.2]])
    out = model.rollout(mu0, S0, U_seq)
    assert len(out) == 3
    mu, S = mu0, S0
    for (m_k, S_k), u in zip(out, U_seq):
        mu, S = model.step(mu, S, u)
        assert np.array_equal(m_k, mu) and np.array_equal(S_k, S)
    traces = [np.trace(S0)] + [np.trace(S_k) for _, S_k in out]
    assert all(b > a for a, b in zip(traces, traces[1:]))


@pytest.mark.parametrize("delta", [True, False])
def test_step_adjoint_matches_finite_differences(delta):
    """J = w^T mu' + tr(G^T S') through one step: its gradients wrt mx, Sx and u."""
    model = fitted_transition(D=3, U=2, M=9, target="delta" if delta else "absolute", seed=4)
    a = model.arrays
    rng = np.random.default_rng(4)
    mx, Sx, u = 0.2 * rng.standard_normal(3), random_spd(3, 0.1, rng), rng.standard_normal(2)
    w = rng.standard_normal(3)
    G = rng.standard_normal((3, 3))
    G = G + G.T

    def J(mx, Sx, u):
        m1, S1, _ = step_forward(a, mx, Sx, u, delta)
        return w @ m1 + np.sum(G * S1)

    _, _, cache = step_forward(a, mx, Sx, u, delta)
    g_mx, g_Sx, g_u = step_backward(a, cache, w, G, delta)
    h = 1e-6
    fd_mx = [(J(mx + h * e, Sx, u) - J(mx - h * e, Sx, u)) / (2 * h) for e in np.eye(3)]
    fd_u = [(J(mx, Sx, u + h * e) - J(mx, Sx, u - h * e)) / (2 * h) for e in np.eye(2)]
    fd_S = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            E = np.zeros((3, 3))
            E[i, j] = E[j, i] = h
            fd_S[i, j] = (J(mx, Sx + E, u) - J(mx, Sx - E, u)) / (2 * h) / (1 if i == j else 2)
    assert np.allclose(g_mx, fd_mx, rtol=1e-6, atol=1e-8)
    assert np.allclose(g_u, fd_u, rtol=1e-6, atol=1e-8)
    assert np.allclose(g_Sx, fd_S, rtol=1e-6, atol=1e-8)


def test_save_restore_and_errors(tmp_path):
    model = fitted_transition(D=2, U=1, M=6, seed=5)
    np.savez(tmp_path / "t.npz", **model.to_dict())
    with np.load(tmp_path / "t.npz") as f:
        restored = TransitionModel.from_dict(dict(f))
    S = 0.01 * np.eye(2)
    assert restored.target == "delta"
    assert np.array_equal(model.step(np.zeros(2), S, [0.2])[1], restored.step(np.zeros(2), S, [0.2])[1])
    with pytest.raises(ValueError, match="target"):
        TransitionModel(target="relative")
    with pytest.raises(ValueError, match="u must"):
        model.step(np.zeros(2), S, [0.2, 0.1])
    with pytest.raises(ValueError, match="U_seq"):
        model.rollout(np.zeros(2), S, np.zeros(3))
    with pytest.raises(ValueError, match="positive semi-definite"):
        model.step(np.zeros(2), -S, [0.0])
    with pytest.raises(ValueError, match="2-D"):
        TransitionModel(5).fit(np.zeros(10), np.zeros((10, 1)), np.zeros(10))
    with pytest.raises(ValueError, match="do not match"):
        TransitionModel(5).fit(np.zeros((10, 2)), np.zeros((9, 1)), np.zeros((10, 2)))
