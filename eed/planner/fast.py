"""Compiled (numba) twin of the pMPC objective: value and gradient of Eq. (2) through Eq. (1).

Implements the same mathematics as :func:`eed.planner.pmpc.objective_numpy` (forward moment matching,
``eed.model.transition.step_forward``; adjoint, ``step_backward``; expected loss,
``eed.planner.losses.expected_loss``) for the 40 Hz loop. Differences are only in *how*:
the exponentials are computed once per unordered pair (i, j), the elementwise work of the trace
``tr(A^-1 Q)`` and its adjoint is fused into one loop over (i, j), matrix products go to BLAS through
``np.dot``, and all buffers are allocated once per call. Tests hold it equal to the reference to 1e-10
(values and gradients). Compiled with ``cache=True``; the first call in a fresh environment compiles
(a few seconds), :func:`warm_up` does that explicitly.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from eed.model.lgmff import LGMFFArrays

_FLAGS = {"contract", "reassoc", "nsz", "arcp"}   # no 'nnan'/'ninf': NaN must stay visible to the caller
_SQRT2 = math.sqrt(2.0)
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)
_V_MIN = 1e-12   # = eed.planner.losses.V_MIN


class Packed(NamedTuple):
    """Contiguous arrays of a fitted model, split into state and control columns."""

    Ox: np.ndarray
    Ou: np.ndarray
    b: np.ndarray
    Wc: np.ndarray
    Ws: np.ndarray
    y_mean: np.ndarray
    noise_var: np.ndarray
    Bcc: np.ndarray
    Bss: np.ndarray
    Bsc: np.ndarray
    BscT: np.ndarray


def pack(a: LGMFFArrays, D: int) -> Packed:
    """Split ``Omega`` into the state (first D) and control columns, all C-contiguous float64."""
    c = np.ascontiguousarray
    return Packed(c(a.Omega[:, :D]), c(a.Omega[:, D:]), c(a.b), c(a.Wc), c(a.Ws), c(a.y_mean),
                  c(a.noise_var), c(a.Bcc), c(a.Bss), c(a.Bsc), c(a.Bsc.T))


@numba.njit(cache=True)
def log_ndtr(x: float) -> float:
    """log Phi(x): erfc in the body, the asymptotic series below x = -20 (relative error < 1e-13)."""
    if x > 0.0:
        return math.log1p(-0.5 * math.erfc(x / _SQRT2))
    if x > -20.0:
        return math.log(0.5 * math.erfc(-x / _SQRT2))
    r = 1.0 / (x * x)
    series = 1.0 + r * (-1.0 + r * (3.0 + r * (-15.0 + r * (105.0 + r * (-945.0 + r * 10395.0)))))
    return -0.5 * x * x - math.log(-x) - _LOG_SQRT_2PI + math.log(series)


@numba.njit(cache=True, fastmath=_FLAGS)
def _loss_step(weights, C, a_k, mu, S, g_mu, g_S):
    """Expected loss at one step; adds its gradients into g_mu (D,), g_S (D, D); returns the value."""
    n, D = C.shape
    value = 0.0
    for j in range(n):
        m = a_k[j]
        for d in range(D):
            m -= C[j, d] * mu[d]
        v = 0.0
        for d in range(D):
            acc = 0.0
            for e in range(D):
                acc += S[d, e] * C[j, e]
            v += C[j, d] * acc
        if v < _V_MIN:
            v = _V_MIN
        sv = math.sqrt(v)
        T1 = math.exp(0.5 * v - m + log_ndtr((m - v) / sv))
        T2 = math.exp(0.5 * v + m + log_ndtr(-(m + v) / sv))
        g = T1 + T2
        g_m = T2 - T1
        g_v = 0.5 * g - math.exp(-0.5 * m * m / v - 0.5 * math.log(v) - _LOG_SQRT_2PI)
        w = weights[j]
        value -= w * g
        for d in range(D):
            g_mu[d] += w * g_m * C[j, d]
            for e in range(D):
                g_S[d, e] -= w * g_v * C[j, d] * C[j, e]
    return value


@numba.njit(cache=True, fastmath=_FLAGS)
def _value_and_grad(Ox, Ou, b, Wc, Ws, y_mean, noise_var, Bcc, Bss, Bsc, BscT, delta,
                    mu0, S0, U_seq, weights, C, A_targets):
    M, D = Ox.shape
    H, U = U_seq.shape
    means = np.empty((H + 1, D))
    covs = np.empty((H + 1, D, D))
    means[0] = mu0
    covs[0] = S0
    # caches per step
    T_ = np.empty((H, M, D))
    kap_ = np.empty((H, M))
    c_ = np.empty((H, M))
    s_ = np.empty((H, M))
    Ap_ = np.empty((H, M, M))
    Am_ = np.empty((H, M, M))
    al_ = np.empty((H, M, D))
    be_ = np.empty((H, M, D))
    Apal_ = np.empty((H, M, D))
    Ambe_ = np.empty((H, M, D))
    m0_ = np.empty((H, D))
    Gm_ = np.empty((H, M, D))
    lg_mu = np.zeros((H, D))
    lg_S = np.zeros((H, D, D))
    q = np.empty(M)
    d = np.empty(M)
    Sf = np.empty((D, D))
    Cxf = np.empty((D, D))
    value = 0.0
    for k in range(H):
        mx = means[k]
        Sx = covs[k]
        T = T_[k]
        kap = kap_[k]
        c = c_[k]
        s = s_[k]
        Ap = Ap_[k]
        Am = Am_[k]
        for i in range(M):
            acc = -b[i]
            for e in range(D):
                acc += Ox[i, e] * mx[e]
            for e in range(U):
                acc += Ou[i, e] * U_seq[k, e]
            q[i] = acc
            c[i] = math.cos(acc)
            s[i] = math.sin(acc)
            for e in range(D):
                t = 0.0
                for f in range(D):
                    t += Ox[i, f] * Sx[f, e]
                T[i, e] = t
            di = 0.0
            for e in range(D):
                di += T[i, e] * Ox[i, e]
            d[i] = di
            kap[i] = math.exp(-0.5 * di)
        # one pass over the pairs i <= j: P_ij, the exponentials, Ap, Am and tr(A^-1 Q)
        tau = 0.0
        for i in range(M):
            ci = c[i]
            si = s[i]
            for j in range(i, M):
                p = 0.0
                for e in range(D):
                    p += T[i, e] * Ox[j, e]
                kk = kap[i] * kap[j]
                if kk > 1e-120:                      # exp(p) <= exp((d_i + d_j)/2) < 1e277: no overflow
                    ex = math.exp(p)
                    em = kk * ex
                    ep = kk / ex
                else:
                    h = 0.5 * (d[i] + d[j])
                    em = math.exp(p - h)
                    ep = math.exp(-p - h)
                ap = 0.5 * (em + ep)
                am = 0.5 * (em - ep)
                Ap[i, j] = ap
                Ap[j, i] = ap
                Am[i, j] = am
                Am[j, i] = am
                cj = c[j]
                sj = s[j]
                bsc = Bsc[i, j]
                bcs = BscT[i, j]
                term = ap * (ci * cj * Bcc[i, j] + si * sj * Bss[i, j] + si * cj * bsc + sj * ci * bcs) \
                    + am * (si * sj * Bcc[i, j] + ci * cj * Bss[i, j] - ci * sj * bsc - cj * si * bcs)
                tau += term if j == i else 2.0 * term
        al = al_[k]
        be = be_[k]
        Gm = Gm_[k]
        m0 = m0_[k]
        for a in range(D):
            m0[a] = 0.0
        for i in range(M):
            kc = kap[i] * c[i]
            ks = kap[i] * s[i]
            for a in range(D):
                al[i, a] = c[i] * Wc[i, a] + s[i] * Ws[i, a]
                be[i, a] = s[i] * Wc[i, a] - c[i] * Ws[i, a]
                Gm[i, a] = kap[i] * (c[i] * Ws[i, a] - s[i] * Wc[i, a])
                m0[a] += Wc[i, a] * kc + Ws[i, a] * ks
        Apal = np.dot(Ap, al)
        Ambe = np.dot(Am, be)
        Apal_[k] = Apal
        Ambe_[k] = Ambe
        for a in range(D):
            for e in range(D):
                Sf[a, e] = 0.0
                Cxf[a, e] = 0.0
        for i in range(M):
            for a in range(D):
                x1 = al[i, a]
                x2 = be[i, a]
                x3 = T[i, a]
                for e in range(D):
                    Sf[a, e] += x1 * Apal[i, e] + x2 * Ambe[i, e]
                    Cxf[a, e] += x3 * Gm[i, e]
        mu_n = means[k + 1]
        S_n = covs[k + 1]
        for a in range(D):
            mu_n[a] = y_mean[a] + m0[a] + (mx[a] if delta else 0.0)
        for a in range(D):
            for e in range(D):
                val = Sf[a, e] - m0[a] * m0[e]
                if delta:
                    val += Sx[a, e] + Cxf[a, e] + Cxf[e, a]
                S_n[a, e] = val
            S_n[a, a] += noise_var[a] * (1.0 + tau)
        for a in range(D):
            for e in range(a + 1, D):
                sym = 0.5 * (S_n[a, e] + S_n[e, a])
                S_n[a, e] = sym
                S_n[e, a] = sym
        value += _loss_step(weights, C, A_targets[k], mu_n, S_n, lg_mu[k], lg_S[k])
    # ------------------------------------------------------------------ reverse pass
    grad = np.zeros((H, U))
    g_mu = np.zeros(D)
    g_S = np.zeros((D, D))
    g_mx = np.zeros(D)
    g_Sx = np.zeros((D, D))
    g_c = np.empty(M)
    g_s = np.empty(M)
    g_kap = np.empty(M)
    g_d = np.empty(M)
    g_q = np.empty(M)
    g_P = np.empty((M, M))
    X = np.empty((M, D))
    Y = np.empty((M, D))
    g_al = np.empty((M, D))
    g_be = np.empty((M, D))
    g_m0 = np.empty(D)
    g_T = np.empty((M, D))
    for k in range(H - 1, -1, -1):
        for a in range(D):
            g_mu[a] += lg_mu[k, a]
            for e in range(D):
                g_S[a, e] += lg_S[k, a, e]
        for a in range(D):
            for e in range(a + 1, D):
                sym = 0.5 * (g_S[a, e] + g_S[e, a])
                g_S[a, e] = sym
                g_S[e, a] = sym
        c = c_[k]
        s = s_[k]
        kap = kap_[k]
        al = al_[k]
        be = be_[k]
        Gm = Gm_[k]
        m0 = m0_[k]
        T = T_[k]
        Ap = Ap_[k]
        Am = Am_[k]
        Apal = Apal_[k]
        Ambe = Ambe_[k]
        # X = alpha g_S, Y = beta g_S; g_alpha = 2 Ap alpha g_S, g_beta = 2 Am beta g_S
        for i in range(M):
            for e in range(D):
                x = 0.0
                y = 0.0
                ga = 0.0
                gb = 0.0
                for a in range(D):
                    g = g_S[a, e]
                    x += al[i, a] * g
                    y += be[i, a] * g
                    ga += Apal[i, a] * g
                    gb += Ambe[i, a] * g
                X[i, e] = x
                Y[i, e] = y
                g_al[i, e] = 2.0 * ga
                g_be[i, e] = 2.0 * gb
        for a in range(D):
            acc = 0.0
            for e in range(D):
                acc += g_S[a, e] * m0[e]
            g_m0[a] = g_mu[a] - 2.0 * acc
        g_tau = 0.0
        for a in range(D):
            g_tau += g_S[a, a] * noise_var[a]
        for i in range(M):
            g_c[i] = 0.0
            g_s[i] = 0.0
            g_d[i] = 0.0
        # fused pass over the pairs i <= j: g_Ap = alpha g_S alpha^T, g_Am = beta g_S beta^T, the
        # symmetrised adjoint of tr(A^-1 Q), then through Ap = (Em + Ep)/2, Am = (Em - Ep)/2 to P and d
        two_gt = 2.0 * g_tau
        for i in range(M):
            ci = c[i]
            si = s[i]
            for j in range(i, M):
                cj = c[j]
                sj = s[j]
                gap = 0.0
                gam = 0.0
                for a in range(D):
                    gap += X[i, a] * al[j, a]
                    gam += Y[i, a] * be[j, a]
                bcc = Bcc[i, j]
                bss = Bss[i, j]
                bsc = Bsc[i, j]
                bcs = BscT[i, j]
                gap += g_tau * (ci * cj * bcc + si * sj * bss + si * cj * bsc + sj * ci * bcs)
                gam += g_tau * (si * sj * bcc + ci * cj * bss - ci * sj * bsc - cj * si * bcs)
                ap = Ap[i, j]
                am = Am[i, j]
                g_c[i] += two_gt * (ap * (cj * bcc + sj * bcs) + am * (cj * bss - sj * bsc))
                g_s[i] += two_gt * (ap * (sj * bss + cj * bsc) + am * (sj * bcc - cj * bcs))
                gem = 0.5 * (gap + gam) * (ap + am)
                gep = 0.5 * (gap - gam) * (ap - am)
                gpd = gem - gep
                g_P[i, j] = gpd
                g_P[j, i] = gpd
                g_d[i] -= gem + gep
                if j != i:
                    g_d[j] -= gem + gep
                    g_c[j] += two_gt * (ap * (ci * bcc + si * bsc) + am * (ci * bss - si * bcs))
                    g_s[j] += two_gt * (ap * (si * bss + ci * bcs) + am * (si * bcc - ci * bsc))
        for i in range(M):
            gk = 0.0
            for a in range(D):
                g_c[i] += g_al[i, a] * Wc[i, a] - g_be[i, a] * Ws[i, a]
                g_s[i] += g_al[i, a] * Ws[i, a] + g_be[i, a] * Wc[i, a]
                wgc = Wc[i, a] * g_m0[a]
                wgs = Ws[i, a] * g_m0[a]
                gk += c[i] * wgc + s[i] * wgs
                g_c[i] += kap[i] * wgc
                g_s[i] += kap[i] * wgs
            g_kap[i] = gk
        if delta:
            for a in range(D):
                g_mx[a] = g_mu[a]
                for e in range(D):
                    g_Sx[a, e] = g_S[a, e]
            # C = T^T Gm enters S' as C + C^T: g_C = 2 g_S; g_T = Gm g_C^T, g_Gm = T g_C
            for i in range(M):
                acc_k = 0.0
                acc_c = 0.0
                acc_s = 0.0
                for a in range(D):
                    gt = 0.0
                    ggm = 0.0
                    for e in range(D):
                        gt += Gm[i, e] * g_S[a, e]
                        ggm += T[i, e] * g_S[e, a]
                    g_T[i, a] = 2.0 * gt
                    ggm *= 2.0
                    acc_k += ggm * (c[i] * Ws[i, a] - s[i] * Wc[i, a])
                    acc_c += ggm * Ws[i, a]
                    acc_s += ggm * Wc[i, a]
                g_kap[i] += acc_k
                g_c[i] += kap[i] * acc_c
                g_s[i] -= kap[i] * acc_s
        else:
            for a in range(D):
                g_mx[a] = 0.0
                for e in range(D):
                    g_Sx[a, e] = 0.0
            for i in range(M):
                for a in range(D):
                    g_T[i, a] = 0.0
        for i in range(M):
            g_P[i, i] += g_d[i] - 0.5 * kap[i] * g_kap[i]
            g_q[i] = -s[i] * g_c[i] + c[i] * g_s[i]
        for a in range(D):
            acc = 0.0
            for i in range(M):
                acc += Ox[i, a] * g_q[i]
            g_mx[a] += acc
        for e in range(U):
            acc = 0.0
            for i in range(M):
                acc += Ou[i, e] * g_q[i]
            grad[k, e] = acc
        g_T += np.dot(g_P, Ox)
        for a in range(D):
            for e in range(a, D):
                acc = 0.0
                for i in range(M):
                    acc += Ox[i, a] * g_T[i, e] + Ox[i, e] * g_T[i, a]
                g_Sx[a, e] += 0.5 * acc
                if e != a:
                    g_Sx[e, a] = g_Sx[a, e]
        for a in range(D):
            g_mu[a] = g_mx[a]
            for e in range(D):
                g_S[a, e] = g_Sx[a, e]
    return value, grad, means, covs


def value_and_grad(p: Packed, delta: bool, mu0, S0, U_seq, loss):
    """``(L, dL/du (H, U), means (H+1, D), covs (H+1, D, D))``: the compiled objective of Eq. (2)."""
    return _value_and_grad(p.Ox, p.Ou, p.b, p.Wc, p.Ws, p.y_mean, p.noise_var, p.Bcc, p.Bss, p.Bsc, p.BscT,
                           bool(delta), np.ascontiguousarray(mu0, dtype=float),
                           np.ascontiguousarray(S0, dtype=float), np.ascontiguousarray(U_seq, dtype=float),
                           loss.weights, loss.C, loss.a)


def warm_up() -> None:
    """Compile (or load from the cache) the kernels once, on a tiny random model."""
    rng = np.random.default_rng(0)
    M, D, U, H = 3, 2, 1, 2
    a = LGMFFArrays(Omega=rng.standard_normal((M, D + U)), b=rng.standard_normal(M),
                    Wc=rng.standard_normal((M, D)), Ws=rng.standard_normal((M, D)), y_mean=np.zeros(D),
                    noise_var=np.ones(D), Bcc=np.eye(M), Bss=np.eye(M), Bsc=np.zeros((M, M)))
    from eed.planner.losses import SaturatingLoss
    loss = SaturatingLoss(np.ones(1), np.ones((1, D)), np.zeros((H, 1)))
    for delta in (True, False):
        value_and_grad(pack(a, D), delta, np.zeros(D), 0.1 * np.eye(D), np.zeros((H, U)), loss)
