"""LGM-FF: a linear Gaussian model on random Fourier features (Sec. II-A, ref. [18]).

Implements the dynamics model behind Eq. (1): for each output ``a`` of ``y = f(z) + eps`` (z in R^E,
y in R^D), ``f_a(z) = w_a^T phi(z)`` with ``phi(z) = [cos(Omega z); sin(Omega z)]``, ``Omega = Xi diag(l)^-1``
(``Xi`` (M x E) i.i.d. N(0, 1), drawn once from ``seed``), prior ``w_a ~ N(0, sf_a^2/M I)`` and noise
``eps_a ~ N(0, sn_a^2)``. Math, checks and timings: ``shared/design/lgmff-moment-matching.md``.

* Inputs and targets are normalised with constants fixed at :meth:`LGMFF.fit`; the moments are mapped
  back exactly (the normalisation is folded into raw-space frequencies ``Omega / z_std`` and phases ``b``).
* One ``Omega`` (one ARD lengthscale vector ``l``) is shared by all outputs, so ``E[phi phi^T]`` is
  computed once per moment-matching step: cost O(M^2 (E + D)), independent of the number of samples N.
* Posterior with ``lam = M sn_a^2 / sf_a^2``: ``A = Phi^T Phi + lam I``, ``m_a = A^-1 Phi^T y_a``,
  ``Sigma_a = sn_a^2 A^-1``; prediction ``mean = m_a^T phi``, ``var = sn_a^2 (1 + phi^T A^-1 phi)``.
* Hyperparameters by the negative log marginal likelihood
  ``NLML_a = (y_a'y_a - b_a'm_a)/(2 sn_a^2) + 1/2 log|A| - M log lam + N/2 log(2 pi sn_a^2)``
  with analytic gradients and L-BFGS-B.

Interpretation (deviations.md M2; the design note has one ratio per output, the paper does not say): the ratio
``lam = M sn_a^2 / sf_a^2`` is shared by all outputs (``sf_a`` and ``sn_a`` are still per output: the
matrix-normal Bayesian multivariate regression). Then ``A`` is one matrix instead of D, the
uncertainty term ``tr(A^-1 Q)`` of the moments is computed once per step instead of D times (a D-fold
saving in the 40 Hz planner, and D x 2M x 2M doubles less to stream from memory), and for fixed ``l``
and ``lam`` the optimal ``sn_a^2 = (y_a'y_a - b_a'm_a)/N`` is closed-form (profiled out, with a floor).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.optimize

from eed.model import moments


@dataclass(frozen=True)
class LGMFFArrays:
    """The fitted model as raw-space arrays (what the moment matching and the planner consume).

    ``f(z) = y_mean + Wc^T cos(Omega z - b) + Ws^T sin(Omega z - b)``; predictive variance of output a
    ``noise_var_a (1 + phi^T A^-1 phi)`` with ``A^-1 = [[Bcc, Bsc^T], [Bsc, Bss]]`` (normalised units).
    """

    Omega: np.ndarray      # (M, E) frequencies in raw input units, Omega_n / z_std
    b: np.ndarray          # (M,) phase offsets Omega_n (z_mean / z_std)
    Wc: np.ndarray         # (M, D) posterior-mean weights of the cos features, times y_std
    Ws: np.ndarray         # (M, D) same for sin
    y_mean: np.ndarray     # (D,)
    noise_var: np.ndarray  # (D,) y_std^2 sn^2: noise variance in raw target units
    Bcc: np.ndarray        # (M, M) cos-cos block of A^-1
    Bss: np.ndarray        # (M, M) sin-sin block of A^-1
    Bsc: np.ndarray        # (M, M) sin-row, cos-column block of A^-1


def _finite_2d(name: str, X, n_cols: int | None = None) -> np.ndarray:
    X = np.asarray(X, dtype=float)
    if X.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array (N, columns), got shape {X.shape}")
    if n_cols is not None and X.shape[1] != n_cols:
        raise ValueError(f"{name} must have {n_cols} columns, got shape {X.shape}")
    if not np.all(np.isfinite(X)):
        raise ValueError(f"{name} contains NaN or inf")
    return X


def _features(Zn: np.ndarray, Omega_n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``Phi = [cos(Zn Omega_n^T), sin(Zn Omega_n^T)]`` (N, 2M) and the phases H = Zn Omega_n^T."""
    H = Zn @ Omega_n.T
    return np.hstack([np.cos(H), np.sin(H)]), H


def nlml_and_grad(log_l, log_lam, Xi, Zn, Yn, noise_floor):
    """NLML summed over outputs, with ``sn_a^2 = max((y_a'y_a - b_a'm_a)/N, noise_floor)`` profiled out.

    ``NLML = sum_a [R_a/(2 sn_a^2) + N/2 log(2 pi sn_a^2)] + D (1/2 log|A| - M log lam)``,
    ``R_a = y_a'y_a - b_a' A^-1 b_a``. Returns ``(value, d value/d log_l (E,), d value/d log_lam, sn2 (D,))``.
    Gradient: ``dNLML/dR_a = 1/(2 sn_a^2)`` (envelope theorem for the profiled sn_a); then
    ``dNLML/dA = Gamma = m diag(1/(2 sn^2)) m^T + D/2 A^-1``, ``dNLML/dB = -m / sn^2`` and the chain
    ``G = Phi^T Phi``, ``B = Phi^T Y``, ``Phi = [cos H, sin H]``, ``H = Zn (Xi / l)^T``.
    """
    N, D = Yn.shape
    M = Xi.shape[0]
    lam = math.exp(log_lam)
    Omega_n = Xi / np.exp(log_l)[None, :]
    Phi, H = _features(Zn, Omega_n)
    A = Phi.T @ Phi
    A[np.diag_indices_from(A)] += lam
    B = Phi.T @ Yn
    cho = scipy.linalg.cho_factor(A, lower=True)
    m = scipy.linalg.cho_solve(cho, B)
    Ainv = scipy.linalg.cho_solve(cho, np.eye(2 * M))
    R = np.einsum("na,na->a", Yn, Yn) - np.einsum("ka,ka->a", B, m)
    sn2 = np.maximum(R / N, noise_floor)
    logdet = 2.0 * np.sum(np.log(np.diag(cho[0])))
    value = float(np.sum(R / (2 * sn2) + 0.5 * N * np.log(2 * np.pi * sn2))
                  + D * (0.5 * logdet - M * log_lam))
    Gamma = (m / (2 * sn2)[None, :]) @ m.T + 0.5 * D * Ainv
    g_log_lam = lam * (np.trace(Gamma) - D * M / lam)
    g_B = -m / sn2[None, :]
    g_Phi = 2.0 * Phi @ Gamma + Yn @ g_B.T
    g_H = -np.sin(H) * g_Phi[:, :M] + np.cos(H) * g_Phi[:, M:]
    g_log_l = -np.sum((Zn.T @ g_H) * Omega_n.T, axis=1)
    return value, g_log_l, float(g_log_lam), sn2


class LGMFF:
    """Fourier-featured linear Gaussian model (Sec. II-A): fit, incremental update, predict, propagate.

    ``LGMFF(n_frequencies=M, seed=...)`` then ``fit(Z, Y)`` with Z (N, E), Y (N, D).
    ``predict(Z) -> (mean, var)`` (N, D) each, noise included; ``propagate(mu, S) -> (mean (D,),
    cov (D, D), cov_zy (E, D))``, the exact moments for ``z ~ N(mu, S)``, consistent with ``predict``.
    """

    def __init__(self, n_frequencies: int = 100, seed: int = 0, *, noise_floor: float = 1e-6,
                 n_search: int = 2000, max_search_iterations: int = 30,
                 lengthscale_bounds: tuple[float, float] = (0.05, 100.0)):
        if int(n_frequencies) < 1:
            raise ValueError(f"n_frequencies must be >= 1, got {n_frequencies}")
        self.M = int(n_frequencies)
        self.seed = int(seed)
        self.noise_floor = float(noise_floor)          # sn^2 floor in normalised target units
        self.n_search = int(n_search)                  # subsample size for the lengthscale search
        self.max_search_iterations = int(max_search_iterations)
        self.lengthscale_bounds = (float(lengthscale_bounds[0]), float(lengthscale_bounds[1]))
        self.Xi: np.ndarray | None = None
        self._arrays: LGMFFArrays | None = None

    # ----------------------------------------------------------------------------------- training
    @property
    def fitted(self) -> bool:
        return self._arrays is not None

    def _require_fitted(self) -> None:
        if not self.fitted:
            raise RuntimeError("LGMFF: call fit(Z, Y) first")

    def fit(self, Z, Y) -> "LGMFF":
        """Set the normalisation, fit (log l, lam, sn^2) by NLML, and condition on all of (Z, Y).

        The lengthscale search runs on a random subsample of at most ``n_search`` rows (bounded
        L-BFGS-B iterations, warm-started from the previous fit); then, with ``l`` fixed, ``Phi^T Phi``
        of all N rows is eigendecomposed once and ``lam`` (hence every ``sn_a``) is refined on all data at
        O(M D) per NLML evaluation.
        """
        Z = _finite_2d("Z", Z)
        Y = _finite_2d("Y", Y)
        N, E = Z.shape
        if Y.shape[0] != N:
            raise ValueError(f"Z and Y must have the same number of rows, got {N} and {Y.shape[0]}")
        if N < 2:
            raise ValueError(f"fit needs at least 2 samples, got {N}")
        warm = self.fitted and self.E == E and self.D == Y.shape[1]
        self.E, self.D = E, Y.shape[1]
        self.z_mean, self.z_std = Z.mean(0), Z.std(0)
        self.y_mean, self.y_std = Y.mean(0), Y.std(0)
        self.z_std[self.z_std < 1e-12] = 1.0      # a constant column carries no information
        self.y_std[self.y_std < 1e-12] = 1.0
        Zn = (Z - self.z_mean) / self.z_std
        Yn = (Y - self.y_mean) / self.y_std
        self.Xi = np.random.default_rng(self.seed).standard_normal((self.M, E))
        if not warm:
            self.log_l = np.full(E, math.log(math.sqrt(E)))
            # Interpretation (deviations.md M2): one lam = M sn_a^2 / sf_a^2 shared by all outputs.
            self.log_lam = math.log(self.M * 1e-2)
        if self.max_search_iterations > 0:  # 0: keep the lengthscales (initial sqrt(E), or the last fit)
            self._search_lengthscales(Zn, Yn)
        Phi, _ = _features(Zn, self._Omega_n())
        self.G = Phi.T @ Phi
        self.B = Phi.T @ Yn
        self.yy = np.einsum("na,na->a", Yn, Yn)
        self.N = N
        self._fit_lam_on_all()
        self._condition()
        return self

    def _Omega_n(self) -> np.ndarray:
        return self.Xi / np.exp(self.log_l)[None, :]

    def _search_lengthscales(self, Zn, Yn) -> None:
        # Interpretation (deviations.md M3): the lengthscales are searched on a subsample, a bounded
        # number of L-BFGS-B iterations, so that a refit on 19 200 samples stays within ~2 s.
        N = Zn.shape[0]
        if N > self.n_search:
            rows = np.random.default_rng(self.seed + 1).choice(N, self.n_search, replace=False)
            Zn, Yn = Zn[rows], Yn[rows]
        n = Zn.shape[0]
        lo, hi = np.log(self.lengthscale_bounds)

        def objective(theta):
            v, g_l, g_lam, _ = nlml_and_grad(theta[:-1], theta[-1], self.Xi, Zn, Yn, self.noise_floor)
            return v / n, np.append(g_l, g_lam) / n

        theta0 = np.append(np.clip(self.log_l, lo, hi), self.log_lam)
        bounds = [(lo, hi)] * self.E + [self._log_lam_bounds()]
        res = scipy.optimize.minimize(objective, theta0, jac=True, method="L-BFGS-B", bounds=bounds,
                                      options={"maxiter": self.max_search_iterations})
        if np.all(np.isfinite(res.x)):
            self.log_l, self.log_lam = res.x[:-1].copy(), float(res.x[-1])

    def _log_lam_bounds(self) -> tuple[float, float]:
        # sn^2/sf^2 between 1e-8 and 10 (lam = M sn^2 / sf^2)
        return (math.log(self.M * 1e-8), math.log(self.M * 10.0))

    def _fit_lam_on_all(self) -> None:
        """1-D NLML in log lam on all N rows via one eigendecomposition of Phi^T Phi: O(M D) per evaluation."""
        e, V = np.linalg.eigh(self.G)
        e = np.maximum(e, 0.0)
        Bt2 = (V.T @ self.B) ** 2
        N, D, M, floor = self.N, self.D, self.M, self.noise_floor

        def objective(x):
            lam = math.exp(x[0])
            r = 1.0 / (e + lam)
            R = self.yy - r @ Bt2
            sn2 = np.maximum(R / N, floor)
            v = np.sum(R / (2 * sn2) + 0.5 * N * np.log(sn2)) + D * (0.5 * np.sum(np.log(e + lam)) - M * x[0])
            dR = (r * r) @ Bt2
            g = np.sum(dR / (2 * sn2)) + D * (0.5 * np.sum(r) - M / lam)
            return v / N, np.array([g * lam / N])

        res = scipy.optimize.minimize(objective, [self.log_lam], jac=True, method="L-BFGS-B",
                                      bounds=[self._log_lam_bounds()], options={"maxiter": 50})
        if np.isfinite(res.x[0]):
            self.log_lam = float(res.x[0])
        lam = math.exp(self.log_lam)
        R = self.yy - (1.0 / (e + lam)) @ Bt2
        self.sn2 = np.maximum(R / N, floor)

    def condition(self, Z, Y) -> "LGMFF":
        """Recompute the posterior from scratch on (Z, Y) with the current hyperparameters and normalisation."""
        self._require_fitted()
        Zn, Yn = self._normalise(Z, Y)
        Phi, _ = _features(Zn, self._Omega_n())
        self.G, self.B = Phi.T @ Phi, Phi.T @ Yn
        self.yy = np.einsum("na,na->a", Yn, Yn)
        self.N = Zn.shape[0]
        self._condition()
        return self

    def update(self, Z, Y) -> "LGMFF":
        """Add samples with fixed hyperparameters: ``Phi^T Phi += Phi_new^T Phi_new``, ``Phi^T Y += ...``."""
        self._require_fitted()
        Zn, Yn = self._normalise(Z, Y)
        Phi, _ = _features(Zn, self._Omega_n())
        self.G = self.G + Phi.T @ Phi
        self.B = self.B + Phi.T @ Yn
        self.yy = self.yy + np.einsum("na,na->a", Yn, Yn)
        self.N += Zn.shape[0]
        self._condition()
        return self

    def _normalise(self, Z, Y):
        Z = _finite_2d("Z", Z, self.E)
        Y = _finite_2d("Y", Y, self.D)
        if Y.shape[0] != Z.shape[0]:
            raise ValueError(f"Z and Y must have the same number of rows, got {Z.shape[0]} and {Y.shape[0]}")
        return (Z - self.z_mean) / self.z_std, (Y - self.y_mean) / self.y_std

    def _condition(self) -> None:
        """Posterior ``A = G + lam I``, ``W = A^-1 B``, and the raw-space arrays."""
        M = self.M
        A = self.G.copy()
        A[np.diag_indices_from(A)] += math.exp(self.log_lam)
        cho = scipy.linalg.cho_factor(A, lower=True)
        self.W = scipy.linalg.cho_solve(cho, self.B)
        Ainv = scipy.linalg.cho_solve(cho, np.eye(2 * M))
        self.Ainv = 0.5 * (Ainv + Ainv.T)
        Omega_n = self._Omega_n()
        self._arrays = LGMFFArrays(
            Omega=np.ascontiguousarray(Omega_n / self.z_std[None, :]),
            b=Omega_n @ (self.z_mean / self.z_std),
            Wc=np.ascontiguousarray(self.W[:M] * self.y_std[None, :]),
            Ws=np.ascontiguousarray(self.W[M:] * self.y_std[None, :]),
            y_mean=self.y_mean.copy(),
            noise_var=self.y_std ** 2 * self.sn2,
            Bcc=np.ascontiguousarray(self.Ainv[:M, :M]),
            Bss=np.ascontiguousarray(self.Ainv[M:, M:]),
            Bsc=np.ascontiguousarray(self.Ainv[M:, :M]),
        )

    # --------------------------------------------------------------------------------- inference
    @property
    def arrays(self) -> LGMFFArrays:
        self._require_fitted()
        return self._arrays

    @property
    def lengthscales(self) -> np.ndarray:
        """ARD lengthscales ``l`` (E,) in normalised input units."""
        return np.exp(self.log_l)

    @property
    def signal_var(self) -> np.ndarray:
        """``sf_a^2 = M sn_a^2 / lam`` (D,), normalised target units."""
        return self.M * self.sn2 / math.exp(self.log_lam)

    def predict(self, Z) -> tuple[np.ndarray, np.ndarray]:
        """Posterior predictive of ``y = f(z) + eps``: mean ``m_a^T phi``, var ``sn_a^2 (1 + phi^T A^-1 phi)``."""
        self._require_fitted()
        Z = _finite_2d("Z", Z, self.E)
        Phi, _ = _features((Z - self.z_mean) / self.z_std, self._Omega_n())
        mean = self.y_mean + self.y_std * (Phi @ self.W)
        quad = np.einsum("nk,nk->n", Phi @ self.Ainv, Phi)
        var = (self.y_std ** 2 * self.sn2)[None, :] * (1.0 + quad)[:, None]
        return mean, var

    def propagate(self, mu, S) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact moment matching (Eq. 1): mean (D,), cov (D, D) of y and Cov[z, y] (E, D) for z ~ N(mu, S)."""
        self._require_fitted()
        mu, S = check_gaussian(mu, S, self.E)
        a = self._arrays
        return moments.output_moments(mu, S, a.Omega, a.b, a.Wc, a.Ws, a.y_mean, a.noise_var,
                                      a.Bcc, a.Bss, a.Bsc)

    # ------------------------------------------------------------------------------ persistence
    def to_dict(self) -> dict[str, np.ndarray]:
        """Plain numpy arrays (for ``np.savez``); :meth:`from_dict` restores an identical model."""
        self._require_fitted()
        return {
            "M": np.array(self.M), "seed": np.array(self.seed), "noise_floor": np.array(self.noise_floor),
            "n_search": np.array(self.n_search), "max_search_iterations": np.array(self.max_search_iterations),
            "lengthscale_bounds": np.array(self.lengthscale_bounds),
            "log_l": self.log_l, "log_lam": np.array(self.log_lam), "sn2": self.sn2,
            "z_mean": self.z_mean, "z_std": self.z_std, "y_mean": self.y_mean, "y_std": self.y_std,
            "G": self.G, "B": self.B, "yy": self.yy, "N": np.array(self.N),
        }

    @classmethod
    def from_dict(cls, d) -> "LGMFF":
        model = cls(int(d["M"]), int(d["seed"]), noise_floor=float(d["noise_floor"]),
                    n_search=int(d["n_search"]), max_search_iterations=int(d["max_search_iterations"]),
                    lengthscale_bounds=tuple(np.asarray(d["lengthscale_bounds"], dtype=float)))
        model.log_l = np.array(d["log_l"], dtype=float)
        model.log_lam = float(d["log_lam"])
        model.sn2 = np.array(d["sn2"], dtype=float)
        for key in ("z_mean", "z_std", "y_mean", "y_std", "G", "B", "yy"):
            setattr(model, key, np.array(d[key], dtype=float))
        model.N = int(d["N"])
        model.E, model.D = model.z_mean.shape[0], model.y_mean.shape[0]
        model.Xi = np.random.default_rng(model.seed).standard_normal((model.M, model.E))
        model._condition()
        return model


def check_gaussian(mu, S, dim: int, *, tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """Validate a Gaussian ``N(mu, S)`` of dimension ``dim``: shapes, finiteness, symmetry, PSD.

    Raises ``ValueError`` with a message; returns float arrays with ``S`` symmetrised.
    """
    mu = np.asarray(mu, dtype=float)
    S = np.asarray(S, dtype=float)
    if mu.shape != (dim,):
        raise ValueError(f"mean must have shape ({dim},), got {mu.shape}")
    if S.shape != (dim, dim):
        raise ValueError(f"covariance must have shape ({dim}, {dim}), got {S.shape}")
    if not (np.all(np.isfinite(mu)) and np.all(np.isfinite(S))):
        raise ValueError("mean or covariance contains NaN or inf")
    scale = max(1.0, float(np.max(np.abs(S))))
    if np.max(np.abs(S - S.T)) > tol * scale:
        raise ValueError("covariance is not symmetric")
    S = 0.5 * (S + S.T)
    if dim and np.linalg.eigvalsh(S)[0] < -tol * scale:
        raise ValueError(f"covariance is not positive semi-definite (smallest eigenvalue "
                         f"{np.linalg.eigvalsh(S)[0]:.3g})")
    return mu, S
