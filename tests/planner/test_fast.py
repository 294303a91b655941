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


# ---------------------------------------------------------------- the regimes of the pair pass

from hypothesis import given, strategies as st  # noqa: E402

from eed.model import moments  # noqa: E402


def spd_with_d_max(fast_kernels, a, D, d_max, rng):
    """A random covariance S scaled so that max_i (Omega_x S Omega_x^T)_ii = d_max."""
    p = fast_kernels.pack(a, D)
    S = random_spd(D, 1.0, rng)
    return S * (d_max / np.max(np.einsum("ie,ef,if->i", p.Ox, S, p.Ox)))


@pytest.mark.parametrize("d_max,expect", [(1e-300, "taylor"), (1e-3, "taylor"), (20.0, "doublings"),
                                           (5e3, "safe")])
def test_fast_equals_readable_in_each_pair_regime(fast_kernels, d_max, expect):
    """Taylor series only, n >= 3 doublings, and the libm branch with terms flushed below 1e-249
    (``d_max`` = max_i (Omega_x S Omega_x^T)_ii at the first step)."""
    rng = np.random.default_rng(11)
    D, U, M, H = 4, 2, 12, 3
    a = random_arrays(D, U, M, rng)
    S = spd_with_d_max(fast_kernels, a, D, d_max, rng)
    p = fast_kernels.pack(a, D)
    P = p.Ox @ S @ p.Ox.T
    d = np.diag(P)
    safe = np.exp(-d.max()) <= fast_kernels._KK_MIN
    n = int(np.ceil(np.log2(d.max() / fast_kernels._R_MAX))) if d.max() > fast_kernels._R_MAX else 0
    assert {"taylor": n == 0 and not safe, "doublings": n >= 3 and not safe, "safe": safe}[expect]
    if expect == "safe":   # some exp(P - (d_i + d_j)/2) really are below the flush threshold 1e-249
        assert np.min(P - 0.5 * (d[:, None] + d[None, :])) < fast_kernels._LOG_FLUSH
    mu, U_seq = 0.3 * rng.standard_normal(D), rng.standard_normal((H, U))
    assert_same(fast_kernels, a, True, mu, S, U_seq, random_loss(D, H, rng))
    assert_same(fast_kernels, a, False, mu, S, U_seq, random_loss(D, H, rng))


@given(log_S=st.floats(-12.0, 4.0), log_mu=st.floats(-3.0, 3.0), seed=st.integers(0, 2**16),
       delta=st.booleans())
def test_fast_equals_readable_over_input_scales(fast_kernels, log_S, log_mu, seed, delta):
    """Property: any covariance scale 1e-12..1e4 (every branch of the pair pass) and mean scale 1e-3..1e3
    (|q| up to ~1e3: cos, sin of large phases) give the readable path's value, gradient and moments."""
    rng = np.random.default_rng(seed)
    D, U, M, H = 3, 2, 9, 3
    a = random_arrays(D, U, M, rng)
    assert_same(fast_kernels, a, delta, 10.0 ** log_mu * rng.standard_normal(D),
                10.0 ** log_S * random_spd(D, 1.0, rng), rng.standard_normal((H, U)), random_loss(D, H, rng))


def test_trace_pass_identities(fast_kernels):
    """tau, gamma = (dtau/dc, dtau/ds)/2 and Z = dtau/dP (symmetrised) of ``fast._trace_pass`` against
    ``moments.uncertainty_trace`` and its central differences."""
    rng = np.random.default_rng(12)
    M = 6
    a = random_arrays(2, 1, M, rng)
    q = rng.uniform(-3, 3, M)
    c, s = np.cos(q), np.sin(q)
    X = rng.standard_normal((M, 2))
    P = 0.3 * X @ X.T
    d = np.diag(P)

    def ap_am(P):
        h = 0.5 * (d[:, None] + d[None, :])        # kappa_i kappa_j held fixed: Z is the P_ij derivative
        return np.exp(-h) * np.cosh(P), np.exp(-h) * np.sinh(P)

    def tau(c, s, P):
        return moments.uncertainty_trace(c, s, *ap_am(P), a.Bcc, a.Bss, a.Bsc)

    p = fast_kernels.pack(a, 2)
    Ap, Am = ap_am(P)
    Z, gc, gs = np.empty((M, M)), np.empty(M), np.empty(M)
    t = fast_kernels._trace_pass(Ap, Am, c, s, p.Bcc, p.Bss, p.Bsc, p.BscT, Z, gc, gs)
    assert abs(t - tau(c, s, P)) <= 1e-13 * abs(t)
    h = 1e-6
    for i in range(M):
        e = np.zeros(M)
        e[i] = h
        assert abs(2 * gc[i] - (tau(c + e, s, P) - tau(c - e, s, P)) / (2 * h)) < 1e-7
        assert abs(2 * gs[i] - (tau(c, s + e, P) - tau(c, s - e, P)) / (2 * h)) < 1e-7
    assert np.allclose(Z, Z.T, rtol=0, atol=1e-14)
    for i, j in [(0, 0), (1, 3), (5, 2)]:
        E = np.zeros((M, M))
        E[i, j] = E[j, i] = h
        fd = (tau(c, s, P + E) - tau(c, s, P - E)) / (2 * h)
        assert abs((Z[i, j] + Z[j, i] if i != j else Z[i, i]) - fd) < 1e-7
    # dtau/dd_i = -(c_i gamma_c,i + s_i gamma_s,i): the kappa factors, at fixed P_ij off the diagonal
    for i in range(M):
        def tau_d(di):
            dd = d.copy()
            dd[i] = di
            h2 = 0.5 * (dd[:, None] + dd[None, :])
            return moments.uncertainty_trace(c, s, np.exp(-h2) * np.cosh(P), np.exp(-h2) * np.sinh(P),
                                             a.Bcc, a.Bss, a.Bsc)
        fd = (tau_d(d[i] + h) - tau_d(d[i] - h)) / (2 * h)
        assert abs(-(c[i] * gc[i] + s[i] * gs[i]) - fd) < 1e-7


def test_vector_exp_is_accurate_flushes_and_keeps_nan(fast_kernels):
    x = np.concatenate([-np.linspace(0.0, 600.0, 20001), -np.geomspace(1e-300, 1.0, 200),
                        [0.0, 1e-13, 0.3, 5.0, 699.0, 700.5, 710.0, -574.9, -575.1, -800.0, -np.inf, np.inf, np.nan]])
    out = np.empty_like(x)
    fast_kernels._exp_vector(x, np.empty(x.size, np.int64), out)
    with np.errstate(over="ignore"):
        ref = np.exp(x)
    keep = (x >= fast_kernels._LOG_FLUSH) & np.isfinite(ref)
    assert np.max(np.abs(out[keep] - ref[keep]) / ref[keep]) <= 2.5e-16           # ~1 ulp
    assert np.all(out[x < fast_kernels._LOG_FLUSH] == 0.0)                          # flushed, no subnormals
    assert np.all(out[keep] > 1e-250)
    assert np.isnan(out[-1]) and out[-2] == np.inf and out[x == 710.0][0] == np.inf


@pytest.mark.parametrize("d_max", [1e-3, 20.0, 5e3])
def test_fast_path_keeps_nan_visible(fast_kernels, d_max):
    """A NaN in the model reaches the value in every branch of the pair pass (never flushed to 0)."""
    rng = np.random.default_rng(13)
    D, U, M, H = 3, 1, 8, 2
    a = random_arrays(D, U, M, rng)
    S = spd_with_d_max(fast_kernels, a, D, d_max, rng)
    a.Omega[2, 0] = np.nan
    v, g, _, _ = fast_kernels.value_and_grad(fast_kernels.pack(a, D), True, np.zeros(D), S,
                                             np.zeros((H, U)), random_loss(D, H, rng))
    assert np.isnan(v) and np.any(np.isnan(g))


def test_warm_up_covers_the_loops_array_types_no_compile_inside_the_loop():
    """A read-only or non-contiguous argument must not make numba compile a second specialisation
    inside the 40 Hz loop (it once stalled the first plan for 4-5 s on the emulator)."""
    import numba

    from eed.planner import fast

    fast.warm_up()
    before = {k: len(v.signatures) for k, v in vars(fast).items() if isinstance(v, numba.core.registry.CPUDispatcher)}
    rng = np.random.default_rng(3)
    M, D, U, H = 7, 3, 2, 3
    a = LGMFFArrays(Omega=rng.standard_normal((M, D + U)), b=rng.standard_normal(M),
                    Wc=rng.standard_normal((M, D)), Ws=rng.standard_normal((M, D)), y_mean=np.zeros(D),
                    noise_var=np.ones(D), Bcc=np.eye(M), Bss=np.eye(M), Bsc=np.zeros((M, M)))
    C = np.ones((1, D))
    C.flags.writeable = False
    weights, targets = np.ones(1), np.zeros((H + 2, 1))[1:-1]   # a view
    weights.flags.writeable = False
    S = np.asfortranarray(0.1 * np.eye(D))
    fast.value_and_grad(fast.pack(a, D), True, np.zeros(D), S, np.zeros((H, U))[:, ::1], SaturatingLoss(weights, C, targets))
    after = {k: len(v.signatures) for k, v in vars(fast).items() if isinstance(v, numba.core.registry.CPUDispatcher)}
    assert after == before


_PROBE = """
import json, numpy as np
from eed.planner import fast
from eed.model.lgmff import LGMFFArrays
from eed.planner.losses import SaturatingLoss
rng = np.random.default_rng(1)
M, D, U, H = 40, 9, 1, 3
A = rng.standard_normal((M, M)) * 0.01
a = LGMFFArrays(Omega=rng.standard_normal((M, D + U)), b=rng.uniform(0, 6, M), Wc=0.1 * rng.standard_normal((M, D)),
                Ws=0.1 * rng.standard_normal((M, D)), y_mean=np.zeros(D), noise_var=0.01 * np.ones(D),
                Bcc=A @ A.T + 0.1 * np.eye(M), Bss=A @ A.T + 0.1 * np.eye(M), Bsc=0.001 * rng.standard_normal((M, M)))
loss = SaturatingLoss(np.ones(1), rng.standard_normal((1, D)), np.zeros((H, 1)))
v, g, mu, S = fast.value_and_grad(fast.pack(a, D), True, 0.1 * rng.standard_normal(D), 0.01 * np.eye(D),
                                  0.1 * rng.standard_normal((H, U)), loss)
print(json.dumps({"bits": [float(x).hex() for x in [v, *g.ravel(), *mu.ravel(), *S.ravel()]],
                  "from_cache": fast.kernels_from_cache()}))
"""


def test_a_cold_cache_run_gives_the_numbers_of_a_warm_cache_run(tmp_path):
    """JIT-compiled and cache-loaded kernels round differently (the ``reassoc`` flag), so the first
    process on a cold numba cache would not repeat; every process must run the cached kernels."""
    import json
    import os
    import subprocess
    import sys

    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba"), "OMP_NUM_THREADS": "1",
           "OPENBLAS_NUM_THREADS": "1"}
    runs = [json.loads(subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True,
                                      check=True).stdout.strip().splitlines()[-1]) for _ in range(2)]
    assert any((tmp_path / "numba").rglob("*.nbc"))          # the first run filled the cold cache
    assert runs[0]["from_cache"] and runs[1]["from_cache"]
    assert runs[0]["bits"] == runs[1]["bits"]


def test_warm_up_warns_when_the_kernels_could_not_come_from_a_cache(monkeypatch):
    import subprocess

    from eed.planner import fast

    calls = []
    monkeypatch.setattr(fast, "_READY", False)
    monkeypatch.setattr(subprocess, "run", lambda *a, **k: calls.append(a))
    monkeypatch.setattr(fast, "kernels_from_cache", lambda: False)
    with pytest.warns(RuntimeWarning, match="NUMBA_CACHE_DIR"):
        fast.warm_up()
    assert len(calls) == 1 and fast._READY
    fast.warm_up()          # once per process: no second child, no second warning
    assert len(calls) == 1
