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


_KK_MIN = 1e-120
"""Below this kappa_i kappa_j the pair pass switches to libm exponentials (cosh P could overflow)."""
_R_MAX = 0.27
"""Largest |argument| of the Taylor series in :func:`_pairs_forward` (truncation error < 1e-17)."""


@numba.njit(cache=True, fastmath=_FLAGS, inline="always")
def _cosh_sinh_taylor(r):
    """Taylor series of (cosh r, sinh r) to degree 13 (truncation < 1e-17 for |r| <= 0.27)."""
    r2 = r * r
    ch = 1.0 + r2 * (1.0 / 2.0 + r2 * (1.0 / 24.0 + r2 * (1.0 / 720.0 + r2 * (
        1.0 / 40320.0 + r2 * (1.0 / 3628800.0 + r2 * (1.0 / 479001600.0))))))
    sh = r * (1.0 + r2 * (1.0 / 6.0 + r2 * (1.0 / 120.0 + r2 * (1.0 / 5040.0 + r2 * (
        1.0 / 362880.0 + r2 * (1.0 / 39916800.0 + r2 * (1.0 / 6227020800.0)))))))
    return ch, sh


@numba.njit(cache=True, fastmath=_FLAGS, inline="always")
def _trace_term(ap, am, ci, si, cj, sj, bcc, bss, bsc):
    """``Ap_ij Kp_ij + Am_ij Km_ij``, the (i, j) term of tr(A^-1 Q) (``eed.model.moments.uncertainty_trace``)."""
    return ap * (ci * cj * bcc + si * sj * bss + 2.0 * si * cj * bsc) \
        + am * (si * sj * bcc + ci * cj * bss - 2.0 * ci * sj * bsc)


@numba.njit(cache=True, fastmath=_FLAGS)
def _pairs_forward(P, kap, dmax, c, s, Bcc, Bss, Bsc, Ap, Am):
    """``Ap = (Em + Ep)/2 = kappa_i kappa_j cosh P_ij``, ``Am = (Em - Ep)/2 = kappa_i kappa_j sinh P_ij``
    and ``tau = tr(A^-1 Q)``, with no libm call or division so that the loops vectorise.

    ``|P_ij| <= (d_i + d_j)/2 <= dmax``: cosh, sinh by their Taylor series at ``P / 2^n``
    (``dmax / 2^n <= 0.27``), then n doublings ``cosh 2y = cosh^2 y + sinh^2 y``,
    ``sinh 2y = 2 sinh y cosh y`` (relative error ~ 2^n eps). Needs ``kappa_i kappa_j > _KK_MIN``.
    """
    M = P.shape[0]
    n = 0
    scale = 1.0
    while dmax * scale > _R_MAX:
        n += 1
        scale *= 0.5
    for i in range(M):
        for j in range(M):
            Ap[i, j], Am[i, j] = _cosh_sinh_taylor(P[i, j] * scale)
    for _ in range(n):
        for i in range(M):
            for j in range(M):
                ch = Ap[i, j]
                sh = Am[i, j]
                Ap[i, j] = ch * ch + sh * sh
                Am[i, j] = 2.0 * sh * ch
    return _scale_and_trace(Ap, Am, kap, c, s, Bcc, Bss, Bsc)


@numba.njit(cache=True, fastmath=_FLAGS)
def _scale_and_trace(Ap, Am, kap, c, s, Bcc, Bss, Bsc):
    """``Ap *= kappa_i kappa_j``, ``Am *= kappa_i kappa_j``; returns ``tau = tr(A^-1 Q)``."""
    M = Ap.shape[0]
    tau = 0.0
    for i in range(M):
        ki = kap[i]
        ci = c[i]
        si = s[i]
        for j in range(M):
            kk = ki * kap[j]
            ap = kk * Ap[i, j]
            am = kk * Am[i, j]
            Ap[i, j] = ap
            Am[i, j] = am
            tau += _trace_term(ap, am, ci, si, c[j], s[j], Bcc[i, j], Bss[i, j], Bsc[i, j])
    return tau


@numba.njit(cache=True, fastmath=_FLAGS)
def _pairs_forward_safe(P, d, c, s, Bcc, Bss, Bsc, Ap, Am):
    """As :func:`_pairs_forward` with ``Em = exp(P - (d_i + d_j)/2)``, ``Ep = exp(-P - (d_i + d_j)/2)``
    by libm (for very uncertain inputs, where kappa_i kappa_j underflows)."""
    M = P.shape[0]
    for i in range(M):
        for j in range(M):
            h = 0.5 * (d[i] + d[j])
            em = math.exp(P[i, j] - h)
            ep = math.exp(-P[i, j] - h)
            Ap[i, j] = 0.5 * (em + ep)
            Am[i, j] = 0.5 * (em - ep)
    return _scale_and_trace(Ap, Am, np.ones(M), c, s, Bcc, Bss, Bsc)


@numba.njit(cache=True, fastmath=_FLAGS)
def _pairs_backward(g_Ap, g_Am, g_tau, Ap, Am, c, s, Bcc, Bss, Bsc, BscT, g_P, g_c, g_s, g_d):
    """Adjoint of the pair pass: adds the trace terms to g_Ap, g_Am, then through ``Em = Ap + Am``,
    ``Ep = Ap - Am`` (``dEm/dP = Em``, ``dEp/dP = -Ep``, both ``-1/2`` per d_i, d_j): writes g_P and adds
    into g_c, g_s, g_d."""
    M = Ap.shape[0]
    two_gt = 2.0 * g_tau
    for i in range(M):
        ci = c[i]
        si = s[i]
        gci = 0.0
        gsi = 0.0
        gdi = 0.0
        for j in range(M):
            cj = c[j]
            sj = s[j]
            bcc = Bcc[i, j]
            bss = Bss[i, j]
            bsc = Bsc[i, j]
            bcs = BscT[i, j]
            ap = Ap[i, j]
            am = Am[i, j]
            gap = g_Ap[i, j] + g_tau * (ci * cj * bcc + si * sj * bss + 2.0 * si * cj * bsc)
            gam = g_Am[i, j] + g_tau * (si * sj * bcc + ci * cj * bss - 2.0 * ci * sj * bsc)
            gci += ap * (cj * bcc + sj * bcs) + am * (cj * bss - sj * bsc)
            gsi += ap * (sj * bss + cj * bsc) + am * (sj * bcc - cj * bcs)
            gem = 0.5 * (gap + gam) * (ap + am)
            gep = 0.5 * (gap - gam) * (ap - am)
            g_P[i, j] = gem - gep
            hd = 0.5 * (gem + gep)
            gdi -= hd
            g_d[j] -= hd
        g_c[i] += two_gt * gci
        g_s[i] += two_gt * gsi
        g_d[i] += gdi


@numba.njit(cache=True, fastmath=_FLAGS)
def _value_and_grad(Ox, Ou, b, Wc, Ws, y_mean, noise_var, Bcc, Bss, Bsc, BscT, delta,
                    mu0, S0, U_seq, weights, C, A_targets, Ap_, Am_, g_P):
    M, D = Ox.shape
    H, U = U_seq.shape
    means = np.empty((H + 1, D))
    covs = np.empty((H + 1, D, D))
    means[0] = mu0
    covs[0] = S0
    # per-step caches for the reverse pass
    T_ = np.empty((H, M, D))
    kap_ = np.empty((H, M))
    c_ = np.empty((H, M))
    s_ = np.empty((H, M))
    al_ = np.empty((H, M, D))
    be_ = np.empty((H, M, D))
    Apal_ = np.empty((H, M, D))
    Ambe_ = np.empty((H, M, D))
    m0_ = np.empty((H, D))
    Gm_ = np.empty((H, M, D))
    lg_mu = np.zeros((H, D))
    lg_S = np.zeros((H, D, D))
    d = np.empty(M)
    value = 0.0
    for k in range(H):
        mx = means[k]
        Sx = covs[k]
        kap = kap_[k]
        c = c_[k]
        s = s_[k]
        Ap = Ap_[k]
        Am = Am_[k]
        # q = Ox mx + Ou u - b, T = Ox Sx, d = diag(T Ox^T), kappa = exp(-d/2)
        q = np.dot(Ox, mx) + np.dot(Ou, U_seq[k]) - b
        T = np.dot(Ox, Sx)
        T_[k] = T
        dmax = 0.0
        kmin = 1.0
        for i in range(M):
            di = 0.0
            for e in range(D):
                di += T[i, e] * Ox[i, e]
            d[i] = di
            kap[i] = math.exp(-0.5 * di)
            c[i] = math.cos(q[i])
            s[i] = math.sin(q[i])
            dmax = max(dmax, di)
            kmin = min(kmin, kap[i])
        P = np.dot(T, Ox.T)
        if kmin * kmin > _KK_MIN:
            tau = _pairs_forward(P, kap, dmax, c, s, Bcc, Bss, Bsc, Ap, Am)
        else:
            tau = _pairs_forward_safe(P, d, c, s, Bcc, Bss, Bsc, Ap, Am)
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
        # S_f = alpha^T Ap alpha + beta^T Am beta - m0 m0^T + diag(noise_var (1 + tau)); C = T^T Gm
        Sf = np.dot(al.T, Apal) + np.dot(be.T, Ambe)
        mu_n = means[k + 1]
        S_n = covs[k + 1]
        if delta:
            Cxf = np.dot(T.T, Gm)
            for a in range(D):
                mu_n[a] = mx[a] + y_mean[a] + m0[a]
                for e in range(D):
                    S_n[a, e] = Sx[a, e] + Sf[a, e] - m0[a] * m0[e] + Cxf[a, e] + Cxf[e, a]
        else:
            for a in range(D):
                mu_n[a] = y_mean[a] + m0[a]
                for e in range(D):
                    S_n[a, e] = Sf[a, e] - m0[a] * m0[e]
        for a in range(D):
            S_n[a, a] += noise_var[a] * (1.0 + tau)
            for e in range(a + 1, D):
                sym = 0.5 * (S_n[a, e] + S_n[e, a])
                S_n[a, e] = sym
                S_n[e, a] = sym
        value += _loss_step(weights, C, A_targets[k], mu_n, S_n, lg_mu[k], lg_S[k])
    # ------------------------------------------------------------------ reverse pass
    grad = np.zeros((H, U))
    g_mu = np.zeros(D)
    g_S = np.zeros((D, D))
    g_c = np.empty(M)
    g_s = np.empty(M)
    g_kap = np.empty(M)
    g_d = np.empty(M)
    g_q = np.empty(M)
    g_m0 = np.empty(D)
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
        # g_alpha = 2 Ap alpha g_S, g_beta = 2 Am beta g_S, g_Ap = alpha g_S alpha^T, g_Am = beta g_S beta^T
        g_al = np.dot(Apal_[k], g_S)
        g_be = np.dot(Ambe_[k], g_S)
        g_Ap = np.dot(np.dot(al, g_S), al.T)
        g_Am = np.dot(np.dot(be, g_S), be.T)
        g_tau = 0.0
        for a in range(D):
            acc = 0.0
            for e in range(D):
                acc += g_S[a, e] * m0[e]
            g_m0[a] = g_mu[a] - 2.0 * acc
            g_tau += g_S[a, a] * noise_var[a]
        for i in range(M):
            g_c[i] = 0.0
            g_s[i] = 0.0
            g_d[i] = 0.0
        _pairs_backward(g_Ap, g_Am, g_tau, Ap_[k], Am_[k], c, s, Bcc, Bss, Bsc, BscT, g_P, g_c, g_s, g_d)
        # alpha = c Wc + s Ws, beta = s Wc - c Ws; m0 = Wc^T (kappa c) + Ws^T (kappa s)
        for i in range(M):
            gk = 0.0
            gc = 0.0
            gs = 0.0
            for a in range(D):
                wc = Wc[i, a]
                ws = Ws[i, a]
                gc += 2.0 * (g_al[i, a] * wc - g_be[i, a] * ws) + kap[i] * wc * g_m0[a]
                gs += 2.0 * (g_al[i, a] * ws + g_be[i, a] * wc) + kap[i] * ws * g_m0[a]
                gk += (c[i] * wc + s[i] * ws) * g_m0[a]
            g_c[i] += gc
            g_s[i] += gs
            g_kap[i] = gk
        if delta:
            # C = T^T Gm enters S' as C + C^T: g_C = 2 g_S; g_T = Gm g_C^T, g_Gm = T g_C
            g_T = 2.0 * np.dot(Gm, g_S)
            g_Gm = np.dot(T, g_S)
            for i in range(M):
                acc_k = 0.0
                acc_c = 0.0
                acc_s = 0.0
                for a in range(D):
                    ggm = 2.0 * g_Gm[i, a]
                    acc_k += ggm * (c[i] * Ws[i, a] - s[i] * Wc[i, a])
                    acc_c += ggm * Ws[i, a]
                    acc_s += ggm * Wc[i, a]
                g_kap[i] += acc_k
                g_c[i] += kap[i] * acc_c
                g_s[i] -= kap[i] * acc_s
        else:
            g_T = np.zeros((M, D))
        # kappa = exp(-d/2), d = diag(P); c = cos q, s = sin q
        for i in range(M):
            g_P[i, i] += g_d[i] - 0.5 * kap[i] * g_kap[i]
            g_q[i] = -s[i] * g_c[i] + c[i] * g_s[i]
        # q = Ox mx + Ou u - b; P = T Ox^T, T = Ox Sx
        g_x = np.dot(Ox.T, g_q)
        g_u = np.dot(Ou.T, g_q)
        for e in range(U):
            grad[k, e] = g_u[e]
        g_T += np.dot(g_P, Ox)
        g_loc = np.dot(Ox.T, g_T)
        for a in range(D):
            g_mu[a] = g_x[a] + (g_mu[a] if delta else 0.0)
            for e in range(a, D):
                g_Sx_ae = 0.5 * (g_loc[a, e] + g_loc[e, a]) + (g_S[a, e] if delta else 0.0)
                g_S[a, e] = g_Sx_ae
                g_S[e, a] = g_Sx_ae
    return value, grad, means, covs


_WORKSPACE: dict = {}


def _workspace(M: int, H: int):
    """The (H, M, M) buffers, allocated once per (M, H) (fresh 0.5 MB allocations per call cost page faults)."""
    key = (M, H)
    if key not in _WORKSPACE:
        _WORKSPACE.clear()
        _WORKSPACE[key] = (np.empty((H, M, M)), np.empty((H, M, M)), np.empty((M, M)))
    return _WORKSPACE[key]


def value_and_grad(p: Packed, delta: bool, mu0, S0, U_seq, loss):
    """``(L, dL/du (H, U), means (H+1, D), covs (H+1, D, D))``: the compiled objective of Eq. (2)."""
    U_seq = np.ascontiguousarray(U_seq, dtype=float)
    return _value_and_grad(p.Ox, p.Ou, p.b, p.Wc, p.Ws, p.y_mean, p.noise_var, p.Bcc, p.Bss, p.Bsc, p.BscT,
                           bool(delta), np.ascontiguousarray(mu0, dtype=float),
                           np.ascontiguousarray(S0, dtype=float), U_seq,
                           loss.weights, loss.C, loss.a, *_workspace(p.Ox.shape[0], U_seq.shape[0]))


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
