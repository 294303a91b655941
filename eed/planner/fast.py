"""Compiled (numba) twin of the pMPC objective: value and gradient of Eq. (2) through Eq. (1).

Implements the same mathematics as :func:`eed.planner.pmpc.objective_numpy` (forward moment matching,
``eed.model.transition.step_forward``; adjoint, ``step_backward``; expected loss,
``eed.planner.losses.expected_loss``) for the 40 Hz loop. Differences are only in *how*:

* no per-pair libm call: ``Ap = kappa_i kappa_j cosh P_ij``, ``Am = kappa_i kappa_j sinh P_ij`` by a
  Taylor series plus doublings (:func:`_pairs_forward`), so the pair loops vectorise;
* the model-uncertainty term ``tau = tr(A^-1 Q)`` (``eed.model.moments.uncertainty_trace``) and its
  adjoint are done in the forward pair pass, with these identities (``Bsc`` the sin-row/cos-column block
  of ``A^-1``, ``Bcc``, ``Bss`` symmetrised, ``c = cos q``, ``s = sin q``)::

      gamma_c,i = (dtau/dc_i)/2 = sum_j c_j (Ap Bcc + Am Bss)_ij + s_j (Ap Bsc^T - Am Bsc)_ij
      gamma_s,i = (dtau/ds_i)/2 = sum_j s_j (Ap Bss + Am Bcc)_ij + c_j (Ap Bsc - Am Bsc^T)_ij
      tau = sum_i c_i gamma_c,i + s_i gamma_s,i,      dtau/dd_i = -(c_i gamma_c,i + s_i gamma_s,i)

  (the last because ``kappa_i kappa_j = exp(-(d_i + d_j)/2)`` and Ap, Am are symmetric), and
  ``Z = dtau/dP = Kp * Am + Km * Ap`` symmetrised (``Kp``, ``Km`` of ``uncertainty_trace``; only the
  symmetric part of dL/dP reaches dL/dS_x, since ``P = Omega_x S_x Omega_x^T``), so the reverse pair
  pass is ``g_P = g_Ap * Am + g_Am * Ap + g_tau Z`` (:func:`_pairs_backward`);
* per-feature arrays are stored transposed, (D, M) with the M features contiguous, and every
  (M, M) x (M, D) product is formed as ``(D, M) x (M, M)`` (``Ap`` and ``g_P`` are symmetric): OpenBLAS
  handles an (M, M) x (M, 13) product slower than (M, M) x (M, 16), and a transposed view operand
  slower than a contiguous one (``eed bench pmpc --profile`` measures both);
* matrix products go to BLAS through ``np.dot(a, b, out)`` into buffers allocated once per
  (M, D, H) and thread.

Tests hold it equal to the reference to 1e-10 (values and gradients). Compiled with ``cache=True``;
the first call in a fresh environment compiles (a few seconds), :func:`warm_up` does that explicitly.

Same numbers in every process. With the ``reassoc`` flag, kernels JIT-compiled in a process round
differently (in the last bits) from the same kernels loaded from numba's cache by a later process
(measured: the value and gradient of one objective differ in their last 2-3 bits, and a learning run
then diverges from its second trial on). So the first run on a cold cache would not repeat. Every
process therefore runs the *cached* kernels: :func:`warm_up` (called before the first evaluation)
has a child process compile them into the cache when this process has not loaded them yet, then
loads them. Without ``reassoc`` the two agree, but an evaluation is 1.3-1.8x slower.
"""

from __future__ import annotations

import math
import threading
from typing import NamedTuple

import numba
import numpy as np

from eed.model.lgmff import LGMFFArrays

_FLAGS = {"contract", "reassoc", "nsz", "arcp"}   # no 'nnan'/'ninf': NaN must stay visible to the caller
_SQRT2 = math.sqrt(2.0)
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)
_V_MIN = 1e-12   # = eed.planner.losses.V_MIN


class Packed(NamedTuple):
    """Contiguous arrays of a fitted model: state/control columns of ``Omega``, features along rows of
    the transposed (D, M) / (U, M) arrays, and the blocks of ``A^-1`` in the form the pair pass uses."""

    Ox: np.ndarray     # (M, D) state columns of Omega
    OxT: np.ndarray    # (D, M)
    OuT: np.ndarray    # (U, M) control columns of Omega, transposed
    b: np.ndarray      # (M,)
    WcT: np.ndarray    # (D, M)
    WsT: np.ndarray    # (D, M)
    y_mean: np.ndarray
    noise_var: np.ndarray
    Bcc: np.ndarray    # (M, M) symmetric part of the cos-cos block of A^-1
    Bss: np.ndarray    # (M, M) symmetric part of the sin-sin block
    Bsc: np.ndarray    # (M, M) sin-row, cos-column block
    BscT: np.ndarray   # (M, M) its transpose


def pack(a: LGMFFArrays, D: int) -> Packed:
    """Split ``Omega`` into the state (first D) and control columns; all arrays C-contiguous float64."""
    c = np.ascontiguousarray
    return Packed(c(a.Omega[:, :D]), c(a.Omega[:, :D].T), c(a.Omega[:, D:].T), c(a.b), c(a.Wc.T), c(a.Ws.T),
                  c(a.y_mean), c(a.noise_var), c(0.5 * (a.Bcc + a.Bcc.T)), c(0.5 * (a.Bss + a.Bss.T)),
                  c(a.Bsc), c(a.Bsc.T))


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


@numba.njit(cache=True, fastmath=_FLAGS)
def _pairs_forward(P, dmax, kap, Ap, Am):
    """``Ap = kappa_i kappa_j cosh P_ij``, ``Am = kappa_i kappa_j sinh P_ij`` with no libm call or division
    (the loops vectorise). Needs ``kappa_i kappa_j > _KK_MIN``.

    ``|P_ij| <= (d_i + d_j)/2 <= dmax``: Taylor series at ``P / 2^n`` (``dmax / 2^n <= 0.27``), then n
    doublings ``cosh 2y = cosh^2 y + sinh^2 y``, ``sinh 2y = 2 sinh y cosh y`` (relative error ~ 2^n eps),
    then the factor ``kappa_i kappa_j``.
    """
    M = P.shape[0]
    n = 0
    scale = 1.0
    while dmax * scale > _R_MAX:
        n += 1
        scale *= 0.5
    if n == 0:
        for i in range(M):
            ki = kap[i]
            for j in range(M):
                kk = ki * kap[j]
                ch, sh = _cosh_sinh_taylor(P[i, j])
                Ap[i, j] = kk * ch
                Am[i, j] = kk * sh
        return
    for i in range(M):                 # row by row, so that the doublings run on a row in L1 cache
        for j in range(M):
            Ap[i, j], Am[i, j] = _cosh_sinh_taylor(P[i, j] * scale)
        for _ in range(n):
            for j in range(M):
                ch = Ap[i, j]
                sh = Am[i, j]
                Ap[i, j] = ch * ch + sh * sh
                Am[i, j] = 2.0 * sh * ch
        ki = kap[i]
        for j in range(M):
            kk = ki * kap[j]
            Ap[i, j] *= kk
            Am[i, j] *= kk


_LOG_FLUSH = -575.0
"""``exp(x)`` for ``x < _LOG_FLUSH`` (``< 1e-249``) is set to 0 by :func:`_exp_vector`."""
_LN2_HI = 6.93147180369123816490e-01   # ln 2 = _LN2_HI + _LN2_LO, _LN2_HI with trailing zero bits (fdlibm)
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e+00
_EXP_MAX = 700.0


@numba.njit(cache=True, fastmath={"contract"})
def _exp_vector(x, bits, out):
    """``out = exp(x)`` elementwise (1-D), in loops that vectorise (libm's exp does not), to ~1 ulp.

    ``exp(x) = 2^k e^r`` with ``k = round(x / ln 2)``, ``r = x - k ln 2`` (two-part ln 2, |r| <= 0.347),
    ``e^r`` by its Taylor series to degree 14 (truncation < 1e-17), ``2^k`` built from its exponent bits.
    ``exp(x) < 1e-249`` (``x < _LOG_FLUSH``) is set to 0: otherwise subnormal numbers (< 2.2e-308) appear
    in Ap, Am and their products, and each operation on one costs ~100 cycles (the 3-step rollouts of a
    learnt 9-D model spent most of their time there); next to ``Ap_ii >= 1/2`` the change is far below
    the rounding of every result. NaN stays NaN and ``x > 700`` goes to libm (neither occurs for a
    positive semi-definite S). No 'reassoc' flag here: it would undo the two-part reduction.
    """
    n = x.shape[0]
    for j in range(n):
        xc = min(max(x[j], _LOG_FLUSH), _EXP_MAX)
        k = math.floor(xc * _INV_LN2 + 0.5)
        r = (xc - k * _LN2_HI) - k * _LN2_LO
        out[j] = 1.0 + r * (1.0 + r * (1.0 / 2.0 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (
            1.0 / 720.0 + r * (1.0 / 5040.0 + r * (1.0 / 40320.0 + r * (1.0 / 362880.0 + r * (1.0 / 3628800.0 + r * (
                1.0 / 39916800.0 + r * (1.0 / 479001600.0 + r * (1.0 / 6227020800.0 + r * (1.0 / 87178291200.0))))))))))))))
        bits[j] = np.int64(k + 1023.0) << 52
    scale = bits.view(np.float64)
    for j in range(n):
        out[j] = 0.0 if x[j] < _LOG_FLUSH else out[j] * scale[j]
    for j in range(n):
        if not x[j] <= _EXP_MAX:          # NaN or huge: rare, left to libm
            out[j] = math.exp(x[j])


@numba.njit(cache=True, fastmath=_FLAGS)
def _pairs_forward_safe(P, d, Ap, Am):
    """As :func:`_pairs_forward` with ``Em = exp(P - (d_i + d_j)/2)``, ``Ep = exp(-P - (d_i + d_j)/2)``
    (:func:`_exp_vector`, terms below 1e-249 set to 0), ``Ap = (Em + Ep)/2``, ``Am = (Em - Ep)/2``: for
    very uncertain inputs, where kappa_i kappa_j underflows."""
    M = P.shape[0]
    xm, xp, em, ep = np.empty(M), np.empty(M), np.empty(M), np.empty(M)
    bits = np.empty(M, np.int64)
    for i in range(M):
        for j in range(M):
            h = 0.5 * (d[i] + d[j])
            xm[j] = P[i, j] - h
            xp[j] = -P[i, j] - h
        _exp_vector(xm, bits, em)
        _exp_vector(xp, bits, ep)
        for j in range(M):
            Ap[i, j] = 0.5 * (em[j] + ep[j])
            Am[i, j] = 0.5 * (em[j] - ep[j])


@numba.njit(cache=True, fastmath=_FLAGS)
def _trace_pass(Ap, Am, c, s, Bcc, Bss, Bsc, BscT, Z, gam_c, gam_s):
    """The trace's ``gamma_c``, ``gamma_s`` (M,) and ``Z = dtau/dP`` (M, M) of the module docstring;
    returns ``tau = tr(A^-1 Q)``.

    With (elementwise) ``G1 = Ap Bcc + Am Bss``, ``G2 = Ap Bss + Am Bcc``, ``Hm = Ap Bsc^T - Am Bsc``,
    ``Hp = Ap Bsc - Am Bsc^T``: ``gamma_c,i = sum_j c_j G1 + s_j Hm``, ``gamma_s,i = sum_j s_j G2 + c_j Hp``,
    ``Z_ij = c_i (c_j G2 - s_j Hp) + s_i (s_j G1 - c_j Hm)`` (symmetric).
    """
    M = Ap.shape[0]
    tau = 0.0
    for i in range(M):
        ci = c[i]
        si = s[i]
        gci = 0.0
        gsi = 0.0
        for j in range(M):
            ap = Ap[i, j]
            am = Am[i, j]
            bcc = Bcc[i, j]
            bss = Bss[i, j]
            bsc = Bsc[i, j]
            bcs = BscT[i, j]
            g1 = ap * bcc + am * bss
            g2 = ap * bss + am * bcc
            hm = ap * bcs - am * bsc
            hp = ap * bsc - am * bcs
            cj = c[j]
            sj = s[j]
            gci += cj * g1 + sj * hm
            gsi += sj * g2 + cj * hp
            Z[i, j] = ci * (cj * g2 - sj * hp) + si * (sj * g1 - cj * hm)
        gam_c[i] = gci
        gam_s[i] = gsi
        tau += ci * gci + si * gsi
    return tau


@numba.njit(cache=True, fastmath=_FLAGS)
def _pairs_backward(g_Ap, g_Am, g_tau, Ap, Am, Z, g_d):
    """Adjoint of the pair pass, in place: ``g_Ap <- g_P = g_Ap * Am + g_Am * Ap + g_tau Z``
    (``dAp/dP = Am``, ``dAm/dP = Ap``), and ``g_d_i = -sum_j (g_Ap Ap + g_Am Am)_ij`` (``kappa_i kappa_j =
    exp(-(d_i + d_j)/2)``; g_Ap, g_Am symmetric). The trace's own d-term is added by the caller."""
    M = Ap.shape[0]
    for i in range(M):
        r = 0.0
        for j in range(M):
            gap = g_Ap[i, j]
            gam = g_Am[i, j]
            ap = Ap[i, j]
            am = Am[i, j]
            g_Ap[i, j] = gap * am + gam * ap + g_tau * Z[i, j]
            r += gap * ap + gam * am
        g_d[i] = -r


@numba.njit(cache=True, fastmath=_FLAGS)
def _phases(OxT, OuT, b, TT, mx, u, q, d, kap, c, s):
    """``q = Omega_x mx + Omega_u u - b``, ``d_i = P_ii = (T Omega_x^T)_ii``, ``kappa = exp(-d/2)``,
    ``c = cos q``, ``s = sin q`` (M,); returns ``(max d, min kappa)``."""
    D, M = OxT.shape
    for i in range(M):
        q[i] = -b[i]
        d[i] = 0.0
    for e in range(D):
        for i in range(M):
            q[i] += OxT[e, i] * mx[e]
            d[i] += TT[e, i] * OxT[e, i]
    for e in range(OuT.shape[0]):
        for i in range(M):
            q[i] += OuT[e, i] * u[e]
    dmax = 0.0
    kmin = 1.0
    for i in range(M):
        kap[i] = math.exp(-0.5 * d[i])
        c[i] = math.cos(q[i])
        s[i] = math.sin(q[i])
        dmax = max(dmax, d[i])
        kmin = min(kmin, kap[i])
    return dmax, kmin


@numba.njit(cache=True, fastmath=_FLAGS)
def _rotated_weights(WcT, WsT, kap, c, s, alT, beT, GmT, m0):
    """``alpha = c*Wc + s*Ws``, ``beta = s*Wc - c*Ws``, ``G = kappa*(c*Ws - s*Wc)`` (stored (D, M)) and
    ``m0 = Wc^T (kappa c) + Ws^T (kappa s) = alpha^T kappa``."""
    D, M = WcT.shape
    for a in range(D):
        acc = 0.0
        for i in range(M):
            wc = WcT[a, i]
            ws = WsT[a, i]
            al = c[i] * wc + s[i] * ws
            alT[a, i] = al
            beT[a, i] = s[i] * wc - c[i] * ws
            GmT[a, i] = kap[i] * (c[i] * ws - s[i] * wc)
            acc += kap[i] * al
        m0[a] = acc


@numba.njit(cache=True, fastmath=_FLAGS)
def _rotated_weights_backward(WcT, WsT, kap, c, s, g_alT, g_beT, g_m0, g_GmT, delta, g_c, g_s, g_kap):
    """Adjoint of :func:`_rotated_weights` (and of ``C = T^T G`` when ``delta``): adds into g_c, g_s and
    writes g_kap. ``g_alT``, ``g_beT`` are half the gradients of alpha, beta; ``g_GmT`` that of G."""
    D, M = WcT.shape
    for i in range(M):
        g_kap[i] = 0.0
    for a in range(D):
        gm = g_m0[a]
        for i in range(M):
            wc = WcT[a, i]
            ws = WsT[a, i]
            ga = g_alT[a, i]
            gb = g_beT[a, i]
            g_c[i] += 2.0 * (ga * wc - gb * ws) + kap[i] * wc * gm
            g_s[i] += 2.0 * (ga * ws + gb * wc) + kap[i] * ws * gm
            g_kap[i] += (c[i] * wc + s[i] * ws) * gm
    if delta:
        for a in range(D):
            for i in range(M):
                wc = WcT[a, i]
                ws = WsT[a, i]
                gg = g_GmT[a, i]
                g_kap[i] += gg * (c[i] * ws - s[i] * wc)
                g_c[i] += kap[i] * gg * ws
                g_s[i] -= kap[i] * gg * wc


SLOT_NAMES = ("Ap_", "Am_", "Z_", "P", "g_Am", "TT_", "alT_", "beT_", "GmT_", "ApalT_", "AmbeT_", "XT", "YT",
              "g_alT", "g_beT", "g_GmT", "g_TT", "kap_", "c_", "s_", "gc_", "gs_", "q", "d", "g_c", "g_s", "g_kap",
              "g_d", "g_q")
"""Names of the views :func:`_slots` returns (a trailing ``_``: one per horizon step, indexed [k])."""


@numba.njit(cache=True)
def _slots(Wmm, Wdm, Wm, H):
    """Views into the workspace of :func:`_workspace`, in the order of ``SLOT_NAMES``: (M, M) per step
    Ap, Am, Z, then P (reused as g_P) and g_Am; (D, M) per step T^T, alpha^T, beta^T, G^T, (Ap alpha)^T,
    (Am beta)^T, then the reverse pass's (D, M) arrays; (M,) per step kappa, c, s, gamma_c, gamma_s,
    then q, d and the reverse pass's (M,) arrays."""
    return (Wmm[0:H], Wmm[H:2 * H], Wmm[2 * H:3 * H], Wmm[3 * H], Wmm[3 * H + 1],
            Wdm[0:H], Wdm[H:2 * H], Wdm[2 * H:3 * H], Wdm[3 * H:4 * H], Wdm[4 * H:5 * H], Wdm[5 * H:6 * H],
            Wdm[6 * H], Wdm[6 * H + 1], Wdm[6 * H + 2], Wdm[6 * H + 3], Wdm[6 * H + 4], Wdm[6 * H + 5],
            Wm[0:H], Wm[H:2 * H], Wm[2 * H:3 * H], Wm[3 * H:4 * H], Wm[4 * H:5 * H],
            Wm[5 * H], Wm[5 * H + 1], Wm[5 * H + 2], Wm[5 * H + 3], Wm[5 * H + 4], Wm[5 * H + 5], Wm[5 * H + 6])


@numba.njit(cache=True, fastmath=_FLAGS, nogil=True)  # nogil: a robot's plan thread leaves the loop the GIL
def _value_and_grad(Ox, OxT, OuT, b, WcT, WsT, y_mean, noise_var, Bcc, Bss, Bsc, BscT, delta,
                    mu0, S0, U_seq, weights, C, A_targets, Wmm, Wdm, Wm):
    M, D = Ox.shape
    H, U = U_seq.shape
    means = np.empty((H + 1, D))
    covs = np.empty((H + 1, D, D))
    means[0] = mu0
    covs[0] = S0
    (Ap_, Am_, Z_, P, g_Am, TT_, alT_, beT_, GmT_, ApalT_, AmbeT_, XT, YT, g_alT, g_beT, g_GmT, g_TT,
     kap_, c_, s_, gc_, gs_, q, d, g_c, g_s, g_kap, g_d, g_q) = _slots(Wmm, Wdm, Wm, H)
    m0_ = np.empty((H, D))
    lg_mu = np.zeros((H, D))
    lg_S = np.zeros((H, D, D))
    Sf = np.empty((D, D))
    Sb = np.empty((D, D))
    value = 0.0
    for k in range(H):
        mx = means[k]
        Sx = covs[k]
        kap, c, s = kap_[k], c_[k], s_[k]
        Ap, Am, Z = Ap_[k], Am_[k], Z_[k]
        TT, alT, beT, GmT = TT_[k], alT_[k], beT_[k], GmT_[k]
        m0 = m0_[k]
        # T = Ox Sx (stored T^T = Sx Ox^T, Sx symmetric); q, d = diag(P), kappa, c, s; P = T Ox^T
        np.dot(Sx, OxT, TT)
        dmax, kmin = _phases(OxT, OuT, b, TT, mx, U_seq[k], q, d, kap, c, s)
        np.dot(TT.T, OxT, P)
        if kmin * kmin > _KK_MIN:
            _pairs_forward(P, dmax, kap, Ap, Am)
        else:
            _pairs_forward_safe(P, d, Ap, Am)
        tau = _trace_pass(Ap, Am, c, s, Bcc, Bss, Bsc, BscT, Z, gc_[k], gs_[k])
        _rotated_weights(WcT, WsT, kap, c, s, alT, beT, GmT, m0)
        # (Ap alpha)^T = alpha^T Ap (Ap symmetric); S_f = alpha^T Ap alpha + beta^T Am beta
        np.dot(alT, Ap, ApalT_[k])
        np.dot(beT, Am, AmbeT_[k])
        np.dot(ApalT_[k], alT.T, Sf)
        np.dot(AmbeT_[k], beT.T, Sb)
        mu_n = means[k + 1]
        S_n = covs[k + 1]
        if delta:
            Cxf = np.dot(TT, GmT.T)                   # C = T^T G
            for a in range(D):
                mu_n[a] = mx[a] + y_mean[a] + m0[a]
                for e in range(D):
                    S_n[a, e] = Sx[a, e] + Sf[a, e] + Sb[a, e] - m0[a] * m0[e] + Cxf[a, e] + Cxf[e, a]
        else:
            for a in range(D):
                mu_n[a] = y_mean[a] + m0[a]
                for e in range(D):
                    S_n[a, e] = Sf[a, e] + Sb[a, e] - m0[a] * m0[e]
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
    g_m0 = np.empty(D)
    g_loc = np.empty((D, D))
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
        kap, c, s = kap_[k], c_[k], s_[k]
        Ap, Am = Ap_[k], Am_[k]
        alT, beT, TT = alT_[k], beT_[k], TT_[k]
        m0 = m0_[k]
        # g_alpha = 2 Ap alpha g_S, g_beta = 2 Am beta g_S (halves, transposed); g_Ap = alpha g_S alpha^T,
        # g_Am = beta g_S beta^T (g_Ap is written into P's buffer, which becomes g_P)
        np.dot(g_S, ApalT_[k], g_alT)
        np.dot(g_S, AmbeT_[k], g_beT)
        np.dot(g_S, alT, XT)
        np.dot(g_S, beT, YT)
        g_P = P
        np.dot(XT.T, alT, g_P)
        np.dot(YT.T, beT, g_Am)
        g_tau = 0.0
        for a in range(D):
            acc = 0.0
            for e in range(D):
                acc += g_S[a, e] * m0[e]
            g_m0[a] = g_mu[a] - 2.0 * acc
            g_tau += g_S[a, a] * noise_var[a]
        _pairs_backward(g_P, g_Am, g_tau, Ap, Am, Z_[k], g_d)
        gam_c, gam_s = gc_[k], gs_[k]
        for i in range(M):
            g_c[i] = 2.0 * g_tau * gam_c[i]
            g_s[i] = 2.0 * g_tau * gam_s[i]
            g_d[i] -= g_tau * (c[i] * gam_c[i] + s[i] * gam_s[i])
        if delta:
            # C = T^T G enters S' as C + C^T: g_C = 2 g_S; g_T = 2 G g_S, g_G = 2 T g_S
            np.dot(g_S, TT, g_GmT)
            for a in range(D):
                for i in range(M):
                    g_GmT[a, i] *= 2.0
        _rotated_weights_backward(WcT, WsT, kap, c, s, g_alT, g_beT, g_m0, g_GmT, delta, g_c, g_s, g_kap)
        # kappa = exp(-d/2), d = diag(P); c = cos q, s = sin q
        for i in range(M):
            g_P[i, i] += g_d[i] - 0.5 * kap[i] * g_kap[i]
            g_q[i] = -s[i] * g_c[i] + c[i] * g_s[i]
        # q = Ox mx + Ou u - b
        for e in range(U):
            acc = 0.0
            for i in range(M):
                acc += OuT[e, i] * g_q[i]
            grad[k, e] = acc
        # P = T Ox^T, T = Ox Sx: g_T = g_P Ox (+ 2 G g_S), stored transposed (g_P symmetric); g_Sx = Ox^T g_T
        np.dot(OxT, g_P, g_TT)
        if delta:
            g_TT += 2.0 * np.dot(g_S, GmT_[k])
        np.dot(g_TT, Ox, g_loc)
        for a in range(D):
            acc = 0.0
            for i in range(M):
                acc += OxT[a, i] * g_q[i]
            g_mu[a] = acc + (g_mu[a] if delta else 0.0)
        for a in range(D):
            for e in range(a, D):
                g_Sx_ae = 0.5 * (g_loc[a, e] + g_loc[e, a]) + (g_S[a, e] if delta else 0.0)
                g_S[a, e] = g_Sx_ae
                g_S[e, a] = g_Sx_ae
    return value, grad, means, covs


_LOCAL = threading.local()


def _workspace(M: int, D: int, H: int):
    """Buffers ``(M, M)``, ``(D, M)``, ``(M,)`` for the kernel, allocated once per (M, D, H) and thread
    (fresh 0.5 MB allocations per call cost page faults; a few shapes are kept, so that models of
    different D used in turn do not reallocate; one set per thread keeps threads apart)."""
    key = (M, D, H)
    cache = getattr(_LOCAL, "workspaces", None)
    if cache is None:
        cache = _LOCAL.workspaces = {}
    if key not in cache:
        if len(cache) >= 4:
            cache.pop(next(iter(cache)))
        cache[key] = (np.empty((3 * H + 2, M, M)), np.empty((6 * H + 6, D, M)), np.empty((5 * H + 7, M)))
    return cache[key]


def value_and_grad(p: Packed, delta: bool, mu0, S0, U_seq, loss):
    """``(L, dL/du (H, U), means (H+1, D), covs (H+1, D, D))``: the compiled objective of Eq. (2)."""
    if not _READY:
        warm_up()
    # One array type for every argument (C-contiguous, writeable float64): numba compiles one
    # specialisation per type, and a read-only loss matrix once compiled a second one inside the 40 Hz
    # loop (a 4-5 s stall on the first plan, measured on the emulator).
    def arr(x):
        return np.require(x, dtype=float, requirements=("C", "W"))

    U_seq = arr(U_seq)
    return _value_and_grad(*p, bool(delta), arr(mu0), arr(S0), U_seq, arr(loss.weights), arr(loss.C),
                           arr(loss.a), *_workspace(p.Ox.shape[0], p.Ox.shape[1], U_seq.shape[0]))


_READY = False
"""Whether this process has loaded the kernels (:func:`warm_up`)."""
_WARM_LOCK = threading.Lock()


def warm_up() -> None:
    """Load the kernels from numba's cache, once per process, having a child process compile them
    into it first (module docstring: JIT-compiled and cached kernels round differently)."""
    global _READY
    with _WARM_LOCK:
        if _READY:
            return
        import subprocess
        import sys

        # the child compiles what the cache lacks (or just loads it: ~1-2 s); its failure is not fatal,
        # this process then compiles in-process (its numbers may then differ from a cached run's)
        subprocess.run([sys.executable, "-c", "from eed.planner import fast; fast._run_kernels()"],
                       check=False, stdout=subprocess.DEVNULL)
        _run_kernels()
        _READY = True
        if not kernels_from_cache():
            import warnings

            warnings.warn("the pMPC kernels were compiled in this process (numba's cache is not usable: "
                          "set NUMBA_CACHE_DIR to a writable directory); its runs round differently from "
                          "those of processes that load the kernels from a cache", RuntimeWarning, stacklevel=2)


def kernels_from_cache() -> bool:
    """Whether every kernel this process has loaded came from numba's cache (no JIT compile here)."""
    dispatchers = [v for v in globals().values() if isinstance(v, numba.core.registry.CPUDispatcher)]
    return all(not d.stats.cache_misses for d in dispatchers) and any(d.stats.cache_hits for d in dispatchers)


def _run_kernels() -> None:
    """Evaluate the objective once per specialisation the loop uses, on a tiny random model."""
    global _READY
    _READY = True  # value_and_grad below must not re-enter warm_up
    rng = np.random.default_rng(0)
    M, D, U, H = 3, 2, 1, 2
    a = LGMFFArrays(Omega=rng.standard_normal((M, D + U)), b=rng.standard_normal(M),
                    Wc=rng.standard_normal((M, D)), Ws=rng.standard_normal((M, D)), y_mean=np.zeros(D),
                    noise_var=np.ones(D), Bcc=np.eye(M), Bss=np.eye(M), Bsc=np.zeros((M, M)))
    from eed.planner.losses import SaturatingLoss
    loss = SaturatingLoss(np.ones(1), np.ones((1, D)), np.zeros((H, 1)))
    try:
        for delta in (True, False):
            value_and_grad(pack(a, D), delta, np.zeros(D), 0.1 * np.eye(D), np.zeros((H, U)), loss)
    except BaseException:
        _READY = False
        raise
