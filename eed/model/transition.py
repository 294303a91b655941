"""State-transition model ``x_{t+1} = f(x_t, u_t) + eps`` on LGM-FF and its moment-matching rollout.

Implements Eq. (1) (``p(x_{t+1}) = f_M(p(x_t), u_t)``) and the H-step recursion used by Eq. (2), Sec. II.
Open-loop controls: ``z = [x; u]`` with ``u`` known, so ``S_z = blkdiag(S_x, 0)`` and
``q = Omega_x mu_x + Omega_u u - b``, ``P = Omega_x S_x Omega_x^T``.

Targets. By default the model learns DELTA targets ``y = x_{t+1} - x_t`` (``target="delta"``); the
next state is then ``mu' = mu_x + mu_f`` and ``S' = S_x + S_f + C + C^T`` with ``C = Cov[x, f]`` (the
state rows of the Stein input-output covariance; dropping ``C + C^T`` gave a 40 % error in the design
note). Why delta: at 40 Hz a state changes little in one 25 ms step, so the prior mean (f = 0) is
"the state stays", the targets have a small range, and the model spends its features on the change
(as PILCO does). ``target="absolute"`` learns ``y = x_{t+1}`` (``mu' = mu_f``, ``S' = S_f``), the literal
reading of Sec. II-A's targets. Every step is symmetrised.

``step_forward``/``step_backward`` are the readable numpy reference of one step and its adjoint (the
reverse pass of the planner); ``eed.planner.fast`` holds the compiled twin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eed.model.lgmff import LGMFF, LGMFFArrays, check_gaussian
from eed.model.moments import feature_moment_matrices, uncertainty_trace

TARGETS = ("delta", "absolute")


@dataclass(frozen=True)
class StepCache:
    """Intermediates of one moment-matching step kept for the reverse pass."""

    Sx: np.ndarray
    T: np.ndarray       # Omega_x S_x (M, D)
    kappa: np.ndarray
    c: np.ndarray
    s: np.ndarray
    Em: np.ndarray
    Ep: np.ndarray
    Ap: np.ndarray
    Am: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    m0: np.ndarray
    tau: float
    Gm: np.ndarray


def step_forward(a: LGMFFArrays, mx, Sx, u, delta: bool = True):
    """One step of Eq. (1): ``N(mx, Sx)`` and control ``u`` -> ``N(mu', S')`` and the cache for the adjoint.

    ``mu_f = y_mean + Wc^T(kappa c) + Ws^T(kappa s)``;
    ``S_f = alpha^T Ap alpha + beta^T Am beta - m0 m0^T + diag(noise_var (1 + tr(A^-1 Q)))``;
    ``C = (Omega_x S_x)^T G``; delta: ``mu' = mx + mu_f``, ``S' = Sx + S_f + C + C^T``.
    """
    D = mx.shape[0]
    Ox, Ou = a.Omega[:, :D], a.Omega[:, D:]
    q = Ox @ mx + Ou @ u - a.b
    T = Ox @ Sx
    P = T @ Ox.T
    kappa, c, s, Em, Ep = feature_moment_matrices(q, P)
    Ap, Am = 0.5 * (Em + Ep), 0.5 * (Em - Ep)
    m0 = a.Wc.T @ (kappa * c) + a.Ws.T @ (kappa * s)
    alpha = c[:, None] * a.Wc + s[:, None] * a.Ws
    beta = s[:, None] * a.Wc - c[:, None] * a.Ws
    tau = uncertainty_trace(c, s, Ap, Am, a.Bcc, a.Bss, a.Bsc)
    Sf = alpha.T @ Ap @ alpha + beta.T @ Am @ beta - np.outer(m0, m0) + np.diag(a.noise_var * (1.0 + tau))
    mu_f = a.y_mean + m0
    if delta:
        Gm = kappa[:, None] * (c[:, None] * a.Ws - s[:, None] * a.Wc)
        C = T.T @ Gm
        mu_next, S_next = mx + mu_f, Sx + Sf + C + C.T
    else:
        Gm = np.zeros_like(a.Wc)
        mu_next, S_next = mu_f, Sf
    cache = StepCache(Sx, T, kappa, c, s, Em, Ep, Ap, Am, alpha, beta, m0, tau, Gm)
    return mu_next, 0.5 * (S_next + S_next.T), cache


def step_backward(a: LGMFFArrays, cache: StepCache, g_mu, g_S, delta: bool = True):
    """Adjoint of :func:`step_forward`: ``(dJ/dmu', dJ/dS')`` -> ``(dJ/dmx, dJ/dSx, dJ/du)``.

    ``g_S`` must be symmetric; the returned ``dJ/dSx`` is symmetric (gradient over symmetric matrices
    in the convention ``dJ = sum_ij g_ij dS_ij``).
    """
    D = g_mu.shape[0]
    Ox, Ou = a.Omega[:, :D], a.Omega[:, D:]
    k, c, s = cache.kappa, cache.c, cache.s
    g_S = 0.5 * (g_S + g_S.T)
    g_mx = g_mu.copy() if delta else np.zeros(D)
    g_Sx = g_S.copy() if delta else np.zeros((D, D))
    g_m0 = g_mu.copy()
    # S_f = alpha^T Ap alpha + beta^T Am beta - m0 m0^T + diag(noise_var (1 + tau))
    g_alpha = 2.0 * cache.Ap @ cache.alpha @ g_S
    g_beta = 2.0 * cache.Am @ cache.beta @ g_S
    g_Ap = cache.alpha @ g_S @ cache.alpha.T
    g_Am = cache.beta @ g_S @ cache.beta.T
    g_m0 -= 2.0 * g_S @ cache.m0
    g_tau = float(np.diag(g_S) @ a.noise_var)
    # tau = sum Ap * Kp + Am * Km (Kp, Km of moments.uncertainty_trace)
    cc, ss, sc = np.outer(c, c), np.outer(s, s), np.outer(s, c)
    g_Ap += g_tau * (cc * a.Bcc + ss * a.Bss + 2.0 * sc * a.Bsc)
    g_Am += g_tau * (ss * a.Bcc + cc * a.Bss - 2.0 * sc.T * a.Bsc)
    ApB, AmB = cache.Ap * a.Bsc, cache.Am * a.Bsc          # elementwise, (i: sin row, j: cos column)
    g_c = g_tau * 2.0 * ((cache.Ap * a.Bcc) @ c + ApB.T @ s + (cache.Am * a.Bss) @ c - AmB @ s)
    g_s = g_tau * 2.0 * ((cache.Ap * a.Bss) @ s + ApB @ c + (cache.Am * a.Bcc) @ s - AmB.T @ c)
    # alpha = c*Wc + s*Ws, beta = s*Wc - c*Ws
    g_c += np.sum(g_alpha * a.Wc - g_beta * a.Ws, axis=1)
    g_s += np.sum(g_alpha * a.Ws + g_beta * a.Wc, axis=1)
    # m0 = Wc^T (kappa c) + Ws^T (kappa s)
    Wg_c, Wg_s = a.Wc @ g_m0, a.Ws @ g_m0
    g_kappa = c * Wg_c + s * Wg_s
    g_c += k * Wg_c
    g_s += k * Wg_s
    g_T = np.zeros_like(cache.T)
    if delta:
        # C = T^T Gm enters S' as C + C^T: g_C = 2 g_S; Gm = kappa (c Ws - s Wc)
        g_C = 2.0 * g_S
        g_T += cache.Gm @ g_C.T
        g_Gm = cache.T @ g_C
        g_kappa += np.sum(g_Gm * (c[:, None] * a.Ws - s[:, None] * a.Wc), axis=1)
        g_c += k * np.sum(g_Gm * a.Ws, axis=1)
        g_s -= k * np.sum(g_Gm * a.Wc, axis=1)
    # Ap = (Em + Ep)/2, Am = (Em - Ep)/2; Em = exp(P - (d_i + d_j)/2), Ep = exp(-P - (d_i + d_j)/2)
    gEm = 0.5 * (g_Ap + g_Am) * cache.Em
    gEp = 0.5 * (g_Ap - g_Am) * cache.Ep
    g_P = gEm - gEp
    g_d = -0.5 * (gEm.sum(1) + gEm.sum(0) + gEp.sum(1) + gEp.sum(0)) - 0.5 * k * g_kappa
    g_P[np.diag_indices_from(g_P)] += g_d
    # q = Ox mx + Ou u - b, with c = cos q, s = sin q
    g_q = -s * g_c + c * g_s
    g_mx += Ox.T @ g_q
    g_u = Ou.T @ g_q
    # P = T Ox^T, T = Ox Sx
    g_T += g_P @ Ox
    g_Sx_local = Ox.T @ g_T
    g_Sx += 0.5 * (g_Sx_local + g_Sx_local.T)
    return g_mx, g_Sx, g_u


class TransitionModel:
    """``x_{t+1} = f(x_t, u_t) + eps`` learnt with LGM-FF (delta targets by default), Eq. (1).

    ``fit(X, U, X_next)`` / ``update(X, U, X_next)`` with X, X_next (N, D) and U (N, U);
    ``step(mu, S, u) -> (mu', S')``; ``rollout(mu0, S0, U_seq) -> [(mu_1, S_1), ..., (mu_H, S_H)]``
    (the H predicted states after each control, without the initial one).
    """

    # Interpretation (deviations.md M1): Sec. II-A's targets are x_{t+1}; we default to deltas.
    def __init__(self, n_frequencies: int = 100, seed: int = 0, target: str = "delta", **lgmff_options):
        if target not in TARGETS:
            raise ValueError(f"target must be one of {TARGETS}, got {target!r}")
        self.target = target
        self.lgmff = LGMFF(n_frequencies, seed, **lgmff_options)

    @property
    def delta(self) -> bool:
        return self.target == "delta"

    def _samples(self, X, U, X_next):
        X, U, X_next = (np.asarray(v, dtype=float) for v in (X, U, X_next))
        if X.ndim != 2 or U.ndim != 2 or X_next.ndim != 2:
            raise ValueError(f"X, U and X_next must be 2-D arrays (N, D), (N, U), (N, D); got shapes "
                             f"{X.shape}, {U.shape}, {X_next.shape}")
        if X.shape != X_next.shape or X.shape[0] != U.shape[0]:
            raise ValueError(f"X {X.shape}, U {U.shape} and X_next {X_next.shape} do not match")
        Y = X_next - X if self.delta else X_next
        return np.hstack([X, U]), Y

    def fit(self, X, U, X_next) -> "TransitionModel":
        Z, Y = self._samples(X, U, X_next)
        self.D, self.U = X_next.shape[1], Z.shape[1] - np.asarray(X_next).shape[1]
        self.lgmff.fit(Z, Y)
        return self

    def update(self, X, U, X_next) -> "TransitionModel":
        self.lgmff.update(*self._samples(X, U, X_next))
        return self

    @property
    def arrays(self) -> LGMFFArrays:
        return self.lgmff.arrays

    def predict(self, X, U) -> tuple[np.ndarray, np.ndarray]:
        """Point prediction of x_{t+1}: mean (N, D), var (N, D) (noise included)."""
        X, U = np.atleast_2d(X), np.atleast_2d(U)
        mean, var = self.lgmff.predict(np.hstack([X, U]))
        return (X + mean if self.delta else mean), var

    def step(self, mu, S, u) -> tuple[np.ndarray, np.ndarray]:
        """Eq. (1): ``p(x_{t+1}) = f_M(N(mu, S), u)`` by exact moment matching."""
        mu, S = check_gaussian(mu, S, self.D)
        u = np.asarray(u, dtype=float)
        if u.shape != (self.U,) or not np.all(np.isfinite(u)):
            raise ValueError(f"u must be a finite array of shape ({self.U},), got {u.shape}")
        mu_next, S_next, _ = step_forward(self.arrays, mu, S, u, self.delta)
        return mu_next, S_next

    def rollout(self, mu0, S0, U_seq) -> list[tuple[np.ndarray, np.ndarray]]:
        """H-step recursion of Eq. (1) under the open-loop controls ``U_seq`` (H, U)."""
        U_seq = np.asarray(U_seq, dtype=float)
        if U_seq.ndim != 2 or U_seq.shape[1] != self.U:
            raise ValueError(f"U_seq must have shape (H, {self.U}), got {U_seq.shape}")
        out, (mu, S) = [], (mu0, S0)
        for u in U_seq:
            mu, S = self.step(mu, S, u)
            out.append((mu, S))
        return out

    def to_dict(self) -> dict[str, np.ndarray]:
        d = {"lgmff/" + k: v for k, v in self.lgmff.to_dict().items()}
        d.update(target=np.array(self.target), D=np.array(self.D), U=np.array(self.U))
        return d

    @classmethod
    def from_dict(cls, d) -> "TransitionModel":
        model = cls(target=str(d["target"]))
        model.lgmff = LGMFF.from_dict({k[len("lgmff/"):]: v for k, v in d.items() if k.startswith("lgmff/")})
        model.D, model.U = int(d["D"]), int(d["U"])
        return model
