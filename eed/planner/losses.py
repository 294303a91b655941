"""Closed-form expected saturating losses for Gaussian states: the immediate loss of Eq. (2).

Implements ``E[l(x)]`` for ``l(x) = -sum_j w_j exp(-|a_j - c_j^T x|)`` and ``x ~ N(mu, S)``, the form of the
DS loss Eq. (21) (one term: ``c`` = ones on the energy entries, ``a = E*``) and the SS loss Eq. (23)
(two terms, weights 0.5: ``phi_swg`` and ``psi_swg + theta_T`` against per-step references). See
``shared/design/lgmff-moment-matching.md`` Sec. 3.

For ``r = a - c^T x ~ N(m, v)`` with ``m = a - c^T mu`` and ``v = c^T S c``::

    g(m, v) = E[exp(-|r|)] = exp(v/2 - m) Phi((m - v)/sqrt v) + exp(v/2 + m) Phi(-(m + v)/sqrt v)
    dg/dm = T2 - T1,   dg/dv = g/2 - N(m; 0, v)

(``T1``, ``T2`` the two terms, each evaluated as ``exp(v/2 -+ m + log_ndtr(...))``; ``v`` clamped at
``V_MIN``). Because the expectation is linear, a weighted sum of terms needs only each term's (m, v):
correlations between terms do not matter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import log_ndtr

V_MIN = 1e-12
"""Variance clamp for ``v = c^T S c`` (chosen here: the design note's value; keeps 1/sqrt(v) finite)."""

_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


def expected_exp_abs(m, v):
    """``g(m, v) = E[exp(-|r|)]`` for ``r ~ N(m, v)``, with ``dg/dm`` and ``dg/dv`` (arrays broadcast)."""
    m = np.asarray(m, dtype=float)
    v = np.maximum(np.asarray(v, dtype=float), V_MIN)
    sv = np.sqrt(v)
    T1 = np.exp(0.5 * v - m + log_ndtr((m - v) / sv))
    T2 = np.exp(0.5 * v + m + log_ndtr(-(m + v) / sv))
    g = T1 + T2
    density = np.exp(-0.5 * m * m / v - 0.5 * np.log(v) - _LOG_SQRT_2PI)
    return g, T2 - T1, 0.5 * g - density


@dataclass(frozen=True)
class SaturatingLoss:
    """``l_k(x) = -sum_j weights_j exp(-|a_kj - C_j^T x|)`` at horizon step k (Eq. 21, 23).

    ``weights`` (n,), ``C`` (n, D), ``a`` (H, n): one row of targets per predicted step k = 2..H+1.
    """

    weights: np.ndarray
    C: np.ndarray
    a: np.ndarray

    def __post_init__(self):
        w = np.asarray(self.weights, dtype=float)
        C = np.atleast_2d(np.asarray(self.C, dtype=float))
        a = np.atleast_2d(np.asarray(self.a, dtype=float))
        if w.ndim != 1 or C.shape[0] != w.shape[0] or a.shape[1] != w.shape[0]:
            raise ValueError(f"weights (n,), C (n, D), a (H, n) expected; got {w.shape}, {C.shape}, {a.shape}")
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(C)) and np.all(np.isfinite(a))):
            raise ValueError("loss weights, C or targets contain NaN or inf")
        object.__setattr__(self, "weights", w)
        object.__setattr__(self, "C", np.ascontiguousarray(C))
        object.__setattr__(self, "a", np.ascontiguousarray(a))

    @property
    def H(self) -> int:
        return self.a.shape[0]

    @property
    def D(self) -> int:
        return self.C.shape[1]

    def expected(self, k: int, mu, S):
        """``E[l_k(x)]`` for ``x ~ N(mu, S)`` and its gradients ``(value, d/dmu (D,), d/dS (D, D))``."""
        return expected_loss(self.weights, self.C, self.a[k], mu, S)


def expected_loss(weights, C, a, mu, S):
    """``E[-sum_j w_j exp(-|a_j - C_j^T x|)]``, x ~ N(mu, S), with gradients wrt mu (D,) and S (D, D).

    ``dE/dmu = sum_j w_j g_m,j C_j`` (since m_j = a_j - C_j^T mu) and ``dE/dS = -sum_j w_j g_v,j C_j C_j^T``.
    """
    m = a - C @ mu
    v = np.einsum("jd,de,je->j", C, S, C)
    g, g_m, g_v = expected_exp_abs(m, v)
    value = -float(weights @ g)
    grad_mu = C.T @ (weights * g_m)
    grad_S = -(C.T * (weights * g_v)) @ C
    return value, grad_mu, grad_S
