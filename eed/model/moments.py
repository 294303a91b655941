"""Exact moments of Fourier features under a Gaussian input: the analytic solution behind Eq. (1).

Implements the moment matching of Sec. II-A (Eq. 1) for the LGM-FF model of ref. [18], following
``shared/design/lgmff-moment-matching.md`` Sec. 2. For ``z ~ N(mu, S)`` and features
``phi(z) = [cos(Omega z - b); sin(Omega z - b)]`` (M frequencies, 2M features):

* ``q = Omega mu - b``, ``P = Omega S Omega^T``, ``d = diag(P)``, ``kappa = exp(-d/2)``;
* first moments ``E[cos] = kappa * cos q``, ``E[sin] = kappa * sin q``;
* second moments with ``E-_ij = exp(P_ij - (d_i + d_j)/2)`` and ``E+_ij = exp(-P_ij - (d_i + d_j)/2)``
  (each one ``exp`` of a non-positive exponent, so nothing overflows). Writing
  ``Ap = (E- + E+)/2`` and ``Am = (E- - E+)/2`` and ``c = cos q``, ``s = sin q``::

      E[cos_i cos_j] = c_i c_j Ap_ij + s_i s_j Am_ij
      E[sin_i sin_j] = s_i s_j Ap_ij + c_i c_j Am_ij
      E[sin_i cos_j] = s_i c_j Ap_ij - c_i s_j Am_ij

  (the design note's ``Qcc, Qss, Qsc`` rewritten with ``cos(q_i -+ q_j)`` expanded);
* outputs ``f = y_mean + Wc^T cos + Ws^T sin``: ``E[f] = y_mean + Wc^T (kappa c) + Ws^T (kappa s)``, and
  ``W^T Q W = alpha^T Ap alpha + beta^T Am beta`` with ``alpha = c*Wc + s*Ws``, ``beta = s*Wc - c*Ws``
  (rows scaled), an M x M form of the 2M x 2M product;
* the model-uncertainty term ``tr(A^-1 Q)`` and the Stein input-output covariance
  ``Cov[z, f] = S Omega^T G``, ``G = kappa * (c * Ws - s * Wc)``.

All functions are pure and work on plain arrays; :class:`eed.model.lgmff.LGMFF` supplies the arrays.
"""

from __future__ import annotations

import numpy as np


def feature_moment_matrices(q: np.ndarray, P: np.ndarray):
    """The ingredients of E[phi] and E[phi phi^T] for phases ``q`` (M,) and ``P = Omega S Omega^T`` (M, M).

    Returns ``(kappa, c, s, Em, Ep)`` with ``kappa = exp(-diag(P)/2)``, ``c = cos q``, ``s = sin q``,
    ``Em = exp(P - (d_i + d_j)/2)`` and ``Ep = exp(-P - (d_i + d_j)/2)``.
    """
    d = np.diag(P)
    half_sum = 0.5 * (d[:, None] + d[None, :])
    Em = np.exp(P - half_sum)
    Ep = np.exp(-P - half_sum)
    return np.exp(-0.5 * d), np.cos(q), np.sin(q), Em, Ep


def second_moment(c, s, Ap, Am) -> np.ndarray:
    """Q = E[phi phi^T] (2M, 2M) from ``c = cos q``, ``s = sin q``, ``Ap = (E-+E+)/2``, ``Am = (E- - E+)/2``.

    Only for reading and testing: the planner never forms Q (it works with the M x M blocks).
    """
    Qcc = np.outer(c, c) * Ap + np.outer(s, s) * Am
    Qss = np.outer(s, s) * Ap + np.outer(c, c) * Am
    Qsc = np.outer(s, c) * Ap - np.outer(c, s) * Am
    return np.block([[Qcc, Qsc.T], [Qsc, Qss]])


def uncertainty_trace(c, s, Ap, Am, Bcc, Bss, Bsc) -> float:
    """tr(A^-1 Q) = E[phi^T A^-1 phi] with ``A^-1 = [[Bcc, Bsc^T], [Bsc, Bss]]`` (Bsc: sin rows, cos columns).

    ``= sum_ij Ap_ij (c_i c_j Bcc + s_i s_j Bss + 2 s_i c_j Bsc)_ij
        + Am_ij (s_i s_j Bcc + c_i c_j Bss - 2 c_i s_j Bsc)_ij``.
    """
    cc, ss, sc = np.outer(c, c), np.outer(s, s), np.outer(s, c)
    Kp = cc * Bcc + ss * Bss + 2.0 * sc * Bsc
    Km = ss * Bcc + cc * Bss - 2.0 * sc.T * Bsc
    return float(np.sum(Ap * Kp) + np.sum(Am * Km))


def output_moments(mu, S, Omega, b, Wc, Ws, y_mean, noise_var, Bcc, Bss, Bsc):
    """Exact mean (D,), covariance (D, D) and input-output covariance (E, D) of ``y = f(z) + eps``.

    ``z ~ N(mu, S)`` with ``S`` (E, E) positive semi-definite; ``f(z) = y_mean + Wc^T cos(Omega z - b) +
    Ws^T sin(Omega z - b)``; ``eps ~ N(0, diag(noise_var (1 + ...)))``: the predictive variance of output a
    at a point is ``noise_var_a (1 + phi^T A^-1 phi)``, whose expectation is
    ``noise_var_a (1 + tr(A^-1 Q))``. So::

        mean   = y_mean + Wc^T (kappa c) + Ws^T (kappa s)
        cov    = alpha^T Ap alpha + beta^T Am beta - m0 m0^T + diag(noise_var (1 + tr(A^-1 Q)))
        cov_zy = S Omega^T (kappa * (c * Ws - s * Wc))

    with ``m0 = mean - y_mean``. At ``S = 0`` this is the point prediction (diagonal cov = predictive var).
    """
    q = Omega @ mu - b
    P = Omega @ S @ Omega.T
    kappa, c, s, Em, Ep = feature_moment_matrices(q, P)
    Ap, Am = 0.5 * (Em + Ep), 0.5 * (Em - Ep)
    m0 = Wc.T @ (kappa * c) + Ws.T @ (kappa * s)
    alpha = c[:, None] * Wc + s[:, None] * Ws
    beta = s[:, None] * Wc - c[:, None] * Ws
    tau = uncertainty_trace(c, s, Ap, Am, Bcc, Bss, Bsc)
    cov = alpha.T @ Ap @ alpha + beta.T @ Am @ beta - np.outer(m0, m0) + np.diag(noise_var * (1.0 + tau))
    G = kappa[:, None] * (c[:, None] * Ws - s[:, None] * Wc)
    cov_zy = S @ Omega.T @ G
    return y_mean + m0, 0.5 * (cov + cov.T), cov_zy
