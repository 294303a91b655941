"""Option L14: a learned model of the Eq. (21) loss over H steps after a DS kick, and the kick it picks.

The paper plans each DS kick with the one-step DS model over H = 3 steps. This option learns the
loss of each of the next H_L steps after the kick directly, each step measured on the leg that
supports it (why, and what it measured: deviations.md row L14):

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
least-squares fit of it did not predict out of sample. What
it is, honestly: a learned model of the
*outcome* under the policy that ran after the kick in the data (on-policy, like a learned multi-step
prediction), not a one-step dynamics model rolled out by Eq. (1).

A trial that ends within H steps of a DS step has its missing outputs filled with the last logged
step (a fall then repeats the collapsed energy: a bad outcome stays bad).
"""

from __future__ import annotations

import numpy as np

from eed.gait.phases import DS
from eed.learning.controls import Choice, theoretical
from eed.model.lgmff import LGMFF
from eed.options import Wrapper

DS_CODE = 0
"""The step log's ``phase`` value of a DS step (:meth:`eed.learning.agent.WalkingAgent.observe`)."""

LOOK = "LOOK"
"""The lookahead model's key among a run's models, beside "DS" and "SS"."""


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

    def choose(self, x, lo: float, hi: float) -> float:
        """The kick with the smallest expected loss among ``candidates`` evenly spread over [lo, hi]
        (the first of equal ones); always inside [lo, hi]."""
        lo, hi = float(lo), float(hi)
        if not (np.isfinite(lo) and np.isfinite(hi)) or hi < lo:
            raise ValueError(f"need a finite box lo <= hi, got [{lo}, {hi}]")
        u = np.linspace(lo, hi, self.candidates)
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


def lookahead_data(run, H: int, target: str = "loss", cache: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The lookahead samples (:func:`lookahead_samples`) of every saved trial of a run directory
    (:class:`eed.learning.rundir.RunDir`), from the trial logs. ``cache`` (a dict the caller keeps)
    holds each saved trial's samples, so that a refit after every trial reads only the new trial's file."""
    cache = {} if cache is None else cache
    Zs, Ys = [], []
    for path in run.trial_files():
        key = (path.name, H, target)
        if key not in cache:  # trial files are written once (atomically) and never change
            with np.load(path, allow_pickle=False) as d:
                cache[key] = (lookahead_samples(d["log_x"], d["log_u"], d["log_phase"], d["log_E"],
                                                d["log_E_star"], H, target)
                              if "log_x" in d.files else None)
        if cache[key] is not None:
            Zs.append(cache[key][0])
            Ys.append(cache[key][1])
    if not Zs:
        return np.zeros((0, 0)), np.zeros((0, H))
    return np.vstack(Zs), np.vstack(Ys)


class LookaheadKick(Wrapper):
    """The DS kick chosen by the lookahead model from the measured state (no ahead step: a 25-row
    prediction takes well under a millisecond); before the model exists, a learning trial explores
    the box; u* if the prediction fails. SS: the inner source."""

    @property
    def model_kinds(self) -> dict:
        return {**self.inner.model_kinds, "look": LookaheadModel}

    def __init__(self, inner, H: int, n_frequencies: int, seed: int):
        super().__init__(inner)
        self.H, self.n_frequencies, self.seed = int(H), int(n_frequencies), int(seed)

    def choose(self, s, ctx):
        if s.phase != DS:
            return self.inner.choose(s, ctx)
        model = ctx.models.get(LOOK)
        if model is None:
            return Choice(ctx.rng.uniform(s.lo, s.hi), "explore", s.lo, s.hi) if ctx.explore else theoretical(s)
        try:
            return Choice(np.array([model.choose(s.x, float(s.lo[0]), float(s.hi[0]))]), "plan", s.lo, s.hi)
        except (ValueError, FloatingPointError, np.linalg.LinAlgError):
            return theoretical(s)

    def plans(self, s) -> bool:
        return s.phase != DS and self.inner.plans(s)

    def fit_own(self, run, config, cache: dict) -> dict:
        from eed.learning.mbrl import MIN_SAMPLES_TO_FIT

        own = self.inner.fit_own(run, config, cache)
        Z, Y = lookahead_data(run, self.H, cache=cache)
        if len(Z) >= MIN_SAMPLES_TO_FIT:
            own[LOOK] = LookaheadModel(n_frequencies=self.n_frequencies, seed=self.seed).fit(Z, Y)
        return own
