"""Deviation L14 (option): a learned model of the Eq. (21) loss over H steps after a DS kick, and the kick it picks.

Why. The paper plans each DS kick with the one-step DS model over H = 3 steps and the Eq. (21) loss
on the start's support leg. A planner with a *perfect* model (the replica itself,
:mod:`eed.learning.oracle`) gains nothing that way, but beats the theoretical kick u* by +30 to +40
points of success when it scores each kick by Eq. (21) over 16 steps (400 ms) *across the lift-off*,
each step measured on the leg that supports it (results.md, "Session 3"). A chain of the DS and SS
one-step models cannot predict that: the 9-D state of one leg does not give the other leg's energy
after the role swap. So this option learns the quantity directly:

    l_{t,k} = -exp(-|E*_t - 1^T E_{t+k}|) ,  k = 1..H,

the Eq. (21) loss of the energy sum of Eq. (18) k steps after the DS step t, measured with the
support leg *of step t+k* (the step log's ``E``), against the target energy of step t (Eq. 11). One
LGM-FF (Sec. II-A) maps ``z = [x_t, u_t]`` (the DS state and kick, as the DS model's input) to the H
losses; its predictive mean is the expected loss of each step, so the expected Eq. (21) loss of a
kick is

    l(u) = sum_k m_k(x_t, u),

and the kick is the best of ``K`` candidates spread over the state-aware box [u* - delta, u* + delta]
(Eq. 29): a one-control search needs no gradient. The model learns the *loss*, not the energy error
``E* - 1^T E``: that error is heavy-tailed (a fall or an impact gives tens to hundreds of J) and a
least-squares fit of it did not predict out of sample (normalised RMSE 0.9-1.4 across seeds, against
0.6-0.8 for the loss, model_quality.md section 9). What it is, honestly: a learned model of the
*outcome* under the policy that ran after the kick in the data (on-policy, like a learned multi-step
prediction), not a one-step dynamics model rolled out by Eq. (1).

A trial that ends within H steps of a DS step has its missing outputs filled with the last logged
step (a fall then repeats the collapsed energy: a bad outcome stays bad).
"""

from __future__ import annotations

import numpy as np

from eed.model.lgmff import LGMFF

DS_CODE = 0
"""The step log's ``phase`` value of a DS step (:meth:`eed.learning.agent.WalkingAgent.observe`)."""


def lookahead_samples(x, u, phase, E, E_star, H: int, target: str = "loss") -> tuple[np.ndarray, np.ndarray]:
    """``(Z (N, D + 1), Y (N, H))`` from one trial's step log: every DS step t gives
    ``z = [x_t, u_t]`` and ``y_k = -exp(-|E*_t - sum(E_{t+k})|)`` (k = 1..H, padded with the last step).

    ``x`` (T, D) states, ``u`` (T, >= 1) controls (the kick is column 0 in DS), ``phase`` (T,) codes,
    ``E`` (T, 4) energies on each step's support leg, ``E_star`` (T,) target energies.
    ``target="abs_error"`` gives ``|E*_t - sum(E_{t+k})|`` instead (for the comparison of targets).
    """
    if target not in ("loss", "abs_error"):
        raise ValueError(f"target must be 'loss' or 'abs_error', got {target!r}")
    x, u, E = (np.asarray(a, dtype=float) for a in (x, u, E))
    phase, E_star = np.asarray(phase).reshape(-1), np.asarray(E_star, dtype=float).reshape(-1)
    T = x.shape[0]
    if H < 1:
        raise ValueError(f"H must be >= 1, got {H}")
    if u.ndim == 1:
        u = u[:, None]
    if not (u.shape[0] == phase.shape[0] == E.shape[0] == E_star.shape[0] == T) or E.shape[1:] != (4,):
        raise ValueError(f"step log shapes do not match: x {x.shape}, u {u.shape}, phase {phase.shape}, "
                         f"E {E.shape}, E_star {E_star.shape}")
    total = E.sum(axis=1)
    ds = np.flatnonzero(phase == DS_CODE)
    if T == 0 or ds.size == 0:
        return np.zeros((0, x.shape[1] + 1)), np.zeros((0, H))
    ahead = np.minimum(ds[:, None] + np.arange(1, H + 1)[None, :], T - 1)
    Z = np.hstack([x[ds], u[ds, :1]])
    Y = np.abs(E_star[ds, None] - total[ahead])
    if target == "loss":
        Y = -np.exp(-Y)
    keep = np.all(np.isfinite(Z), axis=1) & np.all(np.isfinite(Y), axis=1)
    return Z[keep], Y[keep]


class LookaheadModel:
    """LGM-FF from ``[x_t, u_t]`` of a DS step to its H step losses ``l_{t,k}`` (module docstring).

    ``fit(Z, Y)`` with the arrays of :func:`lookahead_samples`; ``loss(x, candidates)`` the expected
    loss of each candidate kick; ``choose(x, lo, hi)`` the best of ``candidates`` kicks in [lo, hi].
    """

    def __init__(self, n_frequencies: int = 100, seed: int = 0, candidates: int = 25, **lgmff_options):
        if int(candidates) < 2:
            raise ValueError(f"candidates must be >= 2, got {candidates}")
        self.candidates = int(candidates)
        self.lgmff = LGMFF(n_frequencies, seed, **lgmff_options)

    @property
    def H(self) -> int:
        return self.lgmff.D

    def fit(self, Z, Y) -> "LookaheadModel":
        self.lgmff.fit(Z, Y)
        return self

    def predict(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        """Predictive mean and variance (N, H) of the step losses for one state ``x`` (D,) and kicks ``u`` (N,)."""
        x = np.asarray(x, dtype=float).reshape(-1)
        u = np.asarray(u, dtype=float).reshape(-1)
        if x.size + 1 != self.lgmff.E:
            raise ValueError(f"x must have {self.lgmff.E - 1} entries, got {x.size}")
        Z = np.hstack([np.broadcast_to(x, (u.size, x.size)), u[:, None]])
        return self.lgmff.predict(Z)

    def loss(self, x, u) -> np.ndarray:
        """Expected Eq. (21) loss summed over the H steps, for each kick in ``u`` (N,)."""
        return np.sum(self.predict(x, u)[0], axis=1)

    def choose(self, x, lo: float, hi: float, risk: float = 0.0) -> float:
        """The kick with the smallest expected loss among ``candidates`` evenly spread over [lo, hi]
        (the first of equal ones); always inside [lo, hi]. ``risk`` = kappa > 0 (deviation L15)
        scores each kick by ``sum_k m_k + kappa sqrt(sum_k v_k)`` instead: a pessimistic choice that
        prefers kicks the data has seen (the predictive variance grows away from them)."""
        lo, hi, risk = float(lo), float(hi), float(risk)
        if not (np.isfinite(lo) and np.isfinite(hi)) or hi < lo:
            raise ValueError(f"need a finite box lo <= hi, got [{lo}, {hi}]")
        if not (np.isfinite(risk) and risk >= 0.0):
            raise ValueError(f"risk must be finite and >= 0, got {risk}")
        u = np.linspace(lo, hi, self.candidates)
        if risk > 0.0:
            mean, var = self.predict(x, u)
            cost = np.sum(mean, axis=1) + risk * np.sqrt(np.sum(var, axis=1))
        else:
            cost = self.loss(x, u)
        if not np.all(np.isfinite(cost)):
            raise FloatingPointError("the lookahead loss is not finite")
        return float(np.clip(u[int(np.argmin(cost))], lo, hi))

    def to_dict(self) -> dict[str, np.ndarray]:
        d = {"lgmff/" + k: v for k, v in self.lgmff.to_dict().items()}
        d["candidates"] = np.array(self.candidates)
        d["kind"] = np.array("lookahead")
        return d

    @classmethod
    def from_dict(cls, d) -> "LookaheadModel":
        model = cls(candidates=int(d["candidates"]))
        model.lgmff = LGMFF.from_dict({k[len("lgmff/"):]: v for k, v in d.items() if k.startswith("lgmff/")})
        return model
