"""Finite-horizon probabilistic MPC (Eq. 2, Sec. II-B) with the ahead scheme of Sec. III-D.

Implements::

    minimise_{u_1..u_H}  L = sum_{k=2}^{H+1} E[l(x_k) | p(x_k)]
    subject to  p(x_{k+1}) = f_M(p(x_k), u_k)   (Eq. 1, exact moment matching)
                p(x_1) = N(mu, S),  u_k in U_k = [lo_k, hi_k]  (per-step boxes: the state-aware
                control space of Eq. 15 / Sec. IV-C4 plugs in here)

with the immediate loss ``l`` a :class:`eed.planner.losses.SaturatingLoss`. The gradient
``dL/du`` is the reverse pass (adjoint) through the rollout: :func:`objective_numpy` is the readable
reference, ``eed.planner.fast.value_and_grad`` the compiled twin (equal to 1e-10). The optimiser is
scipy's L-BFGS-B with box bounds, warm-started from the previous plan shifted one step, with a cap on
evaluations and a wall-clock deadline that return the best point seen.

Ahead scheme (Sec. III-D, ref. [20]): at time t, while ``u_t`` is being applied, predict
``p(x_{t+1}) = f_M(p(x_t), u_t)`` and plan from it; the first planned control is applied at t + 1.

Usage (``model`` a fitted :class:`eed.model.transition.TransitionModel` with D states, U controls)::

    loss = SaturatingLoss(weights=np.ones(1), C=c[None, :], a=np.full((3, 1), E_star))   # Eq. (21)
    planner = PMPC(model, PMPCOptions(H=3))
    fast.warm_up()                                   # compile once (numba cache) before the 40 Hz loop
    result = planner.plan_ahead(x_t, S_t, u_now, loss, lo, hi)   # lo, hi: (H, U) boxes
    u_next = result.u[0]                             # finite, inside [lo[0], hi[0]]
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize

from eed.model.lgmff import LGMFFArrays, check_gaussian
from eed.model.transition import TransitionModel, step_backward, step_forward
from eed.params import PlannerParams, param
from eed.planner.losses import SaturatingLoss

_BAD_VALUE = 1e30
"""Objective value handed to L-BFGS-B in place of a non-finite one (with a zero gradient)."""


@dataclass(frozen=True)
class PMPCOptions:
    """Optimiser settings of the pMPC (Eq. 2). Interpretation (deviations.md O1): the paper does not
    name its optimiser; these are L-BFGS-B settings chosen here."""

    H: int = param(PlannerParams.H, "H", "steps", "Sec. III-D: horizon H = 3")
    max_evaluations: int = param(
        30, "-", "evaluations",
        "chosen here: the design note measured a median of 7-8 warm-started L-BFGS-B evaluations; 30 "
        "leaves room for cold starts while bounding the time")
    deadline: float = param(
        0.020, "-", "s",
        "chosen here: 20 ms of the 25 ms control period (40 Hz, Sec. IV-A1) for one plan")
    pgtol: float = param(1e-6, "-", "loss/(rad/s)", "chosen here: L-BFGS-B projected-gradient tolerance")
    ftol: float = param(
        1e-7, "-", "-",
        "chosen here: L-BFGS-B relative-decrease tolerance; the loss is O(1) (Eq. 21, 23 terms lie in "
        "[-1, 0]), so 1e-7 is far below what changes a control, and stops polishing early")
    fast: bool = param(True, "-", "-", "chosen here: use the compiled path (eed.planner.fast)")


@dataclass
class PlanResult:
    """One pMPC solution. ``means[k-1]``, ``covs[k-1]`` are ``mu_k``, ``Sigma_k`` for k = 1..H+1."""

    u: np.ndarray            # (H, U) optimal controls u_1..u_H, always finite and inside [lo, hi]
    value: float             # expected loss L at u (inf only if no evaluation was finite)
    evaluations: int         # value+gradient evaluations used
    means: np.ndarray        # (H+1, D)
    covs: np.ndarray         # (H+1, D, D)
    hit_bound: np.ndarray    # (H, U) bool: u at lo or hi
    elapsed: float           # s
    status: str = ""         # "converged", "max_evaluations", "deadline", "non-finite", ...
    extras: dict = field(default_factory=dict)


def objective_numpy(a: LGMFFArrays, delta: bool, mu0, S0, U_seq, loss: SaturatingLoss):
    """Readable reference of L(u) in Eq. (2) and dL/du: forward moment matching, then the adjoint pass.

    Returns ``(value, grad (H, U), means (H+1, D), covs (H+1, D, D))``.
    """
    H = U_seq.shape[0]
    mu, S = mu0, S0
    means, covs, caches, loss_grads = [mu0], [S0], [], []
    value = 0.0
    for k in range(H):
        mu, S, cache = step_forward(a, mu, S, U_seq[k], delta)
        v, g_mu_k, g_S_k = loss.expected(k, mu, S)
        value += v
        means.append(mu)
        covs.append(S)
        caches.append(cache)
        loss_grads.append((g_mu_k, g_S_k))
    grad = np.zeros_like(U_seq)
    g_mu = np.zeros_like(mu0)
    g_S = np.zeros_like(S0)
    for k in reversed(range(H)):
        g_mu = g_mu + loss_grads[k][0]
        g_S = g_S + loss_grads[k][1]
        g_mu, g_S, grad[k] = step_backward(a, caches[k], g_mu, g_S, delta)
    return value, grad, np.array(means), np.array(covs)


def in_flight_inputs(in_flight, U_seq) -> np.ndarray:
    """The model inputs ``[u_{k-1}, u_k]`` (H, 2U) of a control sequence ``U_seq`` (H, U) issued
    while ``in_flight`` (U,) acts (deviation L21: with a command latency the command in flight acts
    over the first part of each period)."""
    U_seq = np.asarray(U_seq, dtype=float)
    prev = np.vstack([np.asarray(in_flight, dtype=float).reshape(1, -1), U_seq[:-1]])
    return np.hstack([prev, U_seq])


def in_flight_gradient(g_C) -> np.ndarray:
    """dL/du (H, U) from dL/dc (H, 2U) of the inputs of :func:`in_flight_inputs`: u_k is the new
    command of input k and the one in flight of input k+1."""
    g_C = np.asarray(g_C)
    U = g_C.shape[1] // 2
    grad = g_C[:, U:].copy()
    grad[:-1] += g_C[1:, :U]
    return grad


class _Stop(Exception):
    pass


def check_bounds(lo, hi, H: int, U: int) -> tuple[np.ndarray, np.ndarray]:
    """Validate per-step control boxes ``lo``, ``hi`` of shape (H, U) (finite, lo <= hi)."""
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    if lo.shape != (H, U) or hi.shape != (H, U):
        raise ValueError(f"lo and hi must have shape ({H}, {U}), got {lo.shape} and {hi.shape}")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError("control bounds contain NaN or inf")
    if np.any(lo > hi):
        raise ValueError("control bounds have lo > hi")
    return lo, hi


class PMPC:
    """The pMPC of Eq. (2) over a :class:`TransitionModel`; keeps the previous plan for warm starts.

    ``plan(mu, S, loss, lo, hi) -> PlanResult`` plans from ``p(x_1) = N(mu, S)``;
    ``plan_ahead(mu_t, S_t, u_now, loss, lo, hi)`` predicts ``p(x_{t+1})`` under the control being
    applied now and plans from it (Sec. III-D).
    """

    def __init__(self, model: TransitionModel, options: PMPCOptions | None = None):
        self.model = model
        self.options = options or PMPCOptions()
        self.previous: np.ndarray | None = None
        self._fast_cache = None

    def reset(self) -> None:
        """Forget the warm start (e.g. at a phase switch or a new trial)."""
        self.previous = None

    def prepare(self) -> "PMPC":
        """Build the fast path's packed model now (after a refit, between trials) rather than in the
        first plan of the next trial: on hardware that first plan has a 25 ms period (30-136 ms measured)."""
        a = self.model.arrays
        if self.options.fast and (self._fast_cache is None or self._fast_cache[0] is not a):
            from eed.planner import fast
            self._fast_cache = (a, fast.pack(a, self.model.D))
        return self

    def objective(self, mu, S, U_seq, loss, in_flight=None):
        """``(value, grad (H, U), means, covs)`` of L(u), by the fast or the readable path.
        ``in_flight``: for a model whose input is the command in flight and the new one
        (deviation L21), the command acting when ``u_1`` is issued; the model's input at step k is
        then ``[u_{k-1}, u_k]`` (``u_0 = in_flight``) and dL/du_k gathers both of its slots."""
        C_seq = U_seq if in_flight is None else in_flight_inputs(in_flight, U_seq)
        a = self.model.arrays
        if self.options.fast:
            from eed.planner import fast
            self.prepare()
            out = fast.value_and_grad(self._fast_cache[1], self.model.delta, mu, S, C_seq, loss)
        else:
            out = objective_numpy(a, self.model.delta, mu, S, C_seq, loss)
        if in_flight is None:
            return out
        value, g_C, means, covs = out
        return value, in_flight_gradient(g_C), means, covs

    def warm_start(self, lo, hi) -> np.ndarray:
        """The previous solution shifted one step (last control repeated), clipped into [lo, hi];
        the box midpoint when there is none (or it is not finite)."""
        mid = 0.5 * (lo + hi)
        if self.previous is None or self.previous.shape != lo.shape:
            return mid
        u0 = np.vstack([self.previous[1:], self.previous[-1:]])
        u0 = np.where(np.isfinite(u0), u0, mid)
        return np.clip(u0, lo, hi)

    def plan(self, mu, S, loss: SaturatingLoss, lo, hi, until: float | None = None,
             in_flight=None) -> PlanResult:
        """Solve Eq. (2) from ``p(x_1) = N(mu, S)`` in the boxes ``lo <= u_k <= hi`` (each (H, U)).
        ``until``: a ``time.monotonic()`` by which the plan must end, besides ``options.deadline``
        (a robot's: before its next frame is due, :meth:`hardware.learning.HardwareEnv.plan_until`).
        ``in_flight``: the command acting when u_1 is issued, for a model that takes it as input
        (deviation L21, :meth:`objective`); the model's control input is then 2U wide."""
        t0 = time.perf_counter()
        opt = self.options
        D, U, H = self.model.D, self.model.U, opt.H
        if in_flight is not None:
            in_flight = np.asarray(in_flight, dtype=float).ravel()
            if 2 * in_flight.size != U:
                raise ValueError(f"in_flight has {in_flight.size} controls; a model with the command in "
                                 f"flight as input takes 2 x {U // 2}")
            U = in_flight.size
        mu, S = check_gaussian(mu, S, D)
        lo, hi = check_bounds(lo, hi, H, U)
        if loss.H != H or loss.D != D:
            raise ValueError(f"loss targets must have shape ({H}, n) and C (n, {D}); got a {loss.a.shape}, "
                             f"C {loss.C.shape}")
        u0 = self.warm_start(lo, hi)
        best = {"value": np.inf, "u": u0.copy(), "n": 0, "rollout": None, "eval_s": 0.0}

        def fun(x):
            if best["n"] >= opt.max_evaluations:
                raise _Stop("max_evaluations")
            # stop before an evaluation that would end past the deadline (it costs about what the
            # last one did), not after it: on a robot the plan's end is the end of the control cycle
            if best["n"] > 0 and time.perf_counter() - t0 + best["eval_s"] > opt.deadline:
                raise _Stop("deadline")
            if best["n"] > 0 and until is not None and time.monotonic() + best["eval_s"] > until:
                raise _Stop("deadline")
            u = np.clip(x.reshape(H, U), lo, hi)
            best["n"] += 1
            t_eval = time.perf_counter()
            value, grad, means, covs = self.objective(mu, S, u, loss, in_flight)
            best["eval_s"] = time.perf_counter() - t_eval
            if not (np.isfinite(value) and np.all(np.isfinite(grad))):
                return _BAD_VALUE, np.zeros(H * U)
            if value < best["value"]:
                # the rollout at the best u comes with its evaluation: no extra one at the end
                best["value"], best["u"], best["rollout"] = float(value), u.copy(), (means, covs)
            return value, grad.ravel()

        status = "converged"
        try:
            res = scipy.optimize.minimize(
                fun, u0.ravel(), jac=True, method="L-BFGS-B",
                bounds=list(zip(lo.ravel(), hi.ravel())),
                options={"maxfun": opt.max_evaluations, "maxiter": opt.max_evaluations, "gtol": opt.pgtol,
                         "ftol": opt.ftol})
            if not res.success:
                status = str(res.message)
        except _Stop as stop:
            status = str(stop)
        if not np.isfinite(best["value"]):
            status = "non-finite"
        u = np.clip(np.where(np.isfinite(best["u"]), best["u"], 0.5 * (lo + hi)), lo, hi)
        self.previous = u.copy()
        same_u = best["rollout"] is not None and np.array_equal(u, best["u"])
        means, covs = self._rollout(mu, S, u, loss, best["rollout"] if same_u else None, in_flight)
        span = np.maximum(hi - lo, 1.0)
        hit = (u - lo <= 1e-9 * span) | (hi - u <= 1e-9 * span)
        return PlanResult(u=u, value=best["value"], evaluations=best["n"], means=means, covs=covs,
                          hit_bound=hit, elapsed=time.perf_counter() - t0, status=status)

    def _rollout(self, mu, S, u, loss, computed=None, in_flight=None):
        """The predicted ``(means, covs)`` under ``u`` (``computed``: those of an evaluation at ``u``
        already made), NaN beyond the start where they are not finite."""
        try:
            means, covs = computed if computed is not None else self.objective(mu, S, u, loss, in_flight)[2:]
        except (FloatingPointError, ValueError, np.linalg.LinAlgError):
            means = covs = None
        H, D = u.shape[0], mu.shape[0]
        if means is None or not (np.all(np.isfinite(means)) and np.all(np.isfinite(covs))):
            means, covs = np.full((H + 1, D), np.nan), np.full((H + 1, D, D), np.nan)
            means[0], covs[0] = mu, S
        return np.asarray(means), np.asarray(covs)

    def plan_ahead(self, mu_t, S_t, u_now, loss: SaturatingLoss, lo, hi) -> PlanResult:
        """Ahead scheme (Sec. III-D): ``p(x_{t+1}) = f_M(N(mu_t, S_t), u_now)`` (Eq. 1), then :meth:`plan`
        from it; ``result.u[0]`` is the control to apply at t + 1. The prediction is in ``extras``."""
        mu1, S1 = self.model.step(mu_t, S_t, u_now)
        result = self.plan(mu1, S1, loss, lo, hi)
        result.extras["predicted_next"] = (mu1, S1)
        return result
