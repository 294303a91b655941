"""Model-quality diagnostics of a saved run: how well does each phase's model of Eq. (1) predict?

Implements the measurements of issue 5, item 9 for the transition model ``p(x_{t+1}) = f_M(p(x_t), u_t)``
(Eq. 1) and its H-step moment-matching recursion used by the pMPC (Eq. 2), Sec. II, III-D:

* **normalised error** per state dimension d: ``e_d = RMSE_d(x_hat_{t+h} - x_{t+h}) / std_d(x_{t+h} - x_t)``
  over held-out samples. 0 = perfect, 1.0 = no skill (the error of predicting the mean change);
  predicting "no change" scores ``sqrt(1 + mean^2/std^2) >= 1``. The H-step prediction is the mean of the
  moment-matching rollout from ``N(x_t, 0)`` under the recorded controls ``u_t .. u_{t+H-1}``, scored
  on windows of H consecutive samples of one trial and one phase that chain (``x_next`` of a sample is
  the ``x`` of the next one, i.e. no phase switch or role swap inside the window);
* **leave-trials-out split**: the last trials holding >= ``test_fraction`` of the samples are the test
  set, the models are fitted on the first 25 / 50 / 100 % (by samples, whole trials) of the other trials.
  Never random rows: steps within a trial are strongly correlated, a random split would score
  interpolation between neighbours;
* **in- vs out-of-sample** (bias vs variance): the same error on the training samples;
* **planner saturation**: how often the planner's first control sits on a bound of the control box
  (the run log's ``log_plan_hit_bound`` on steps whose ``log_source`` is 0 = plan; 1 = u*, 2 = explore).

Everything here is a pure function of arrays except :func:`load_run` (reads a
:class:`eed.learning.rundir.RunDir`) and :func:`plot_curves` (writes a PNG).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eed.learning.config import LearnConfig
from eed.learning.mbrl import F_CONTROL
from eed.learning.rundir import RunDir
from eed.model.transition import TARGETS, TransitionModel
from eed.params import param
from eed.states import STATE_FORMULATIONS

PHASES = ("DS", "SS")
SOURCES = {0: "plan", 1: "u*", 2: "explore"}


@dataclass(frozen=True)
class DiagnoseOptions:
    """What :func:`diagnose` measures and how it fits the models. Field metadata: symbol, unit, source."""

    fractions: tuple[float, ...] = param(
        (0.25, 0.5, 1.0), "-", "-", "issue 5 item 9: error against the amount of data (share of training samples)")
    test_fraction: float = param(
        0.25, "-", "-", "chosen here: the last trials holding >= 25 % of the samples are held out")
    horizon: int = param(3, "H", "steps", "Sec. V-A: H = 3 (PlannerParams.H)")
    n_frequencies: int | None = param(None, "M", "-", "the run's config when None (LearnConfig.n_frequencies)")
    target: str = param("delta", "-", "-", "eed.model.transition: delta (default) or absolute targets")
    include_crossed: bool = param(
        True, "-", "-", "eed.learning.dataset: train on samples whose step ended in a phase switch (as the loop does)")
    seed: int | None = param(None, "-", "-", "frequency draw of LGM-FF; the run's seed when None")
    max_search_iterations: int = param(
        30, "-", "-", "eed.model.lgmff default: L-BFGS-B iterations of the lengthscale (NLML) search")
    n_search: int = param(2000, "-", "-", "eed.model.lgmff default: subsample size of the lengthscale search")
    lengthscale_min: float = param(
        0.05, "l_min", "-", "eed.model.lgmff default: lower bound of the lengthscales (normalised input units)")

    def __post_init__(self) -> None:
        if not self.fractions or any(not 0.0 < f <= 1.0 for f in self.fractions):
            raise ValueError(f"fractions must lie in (0, 1], got {self.fractions}")
        if not 0.0 < self.test_fraction < 1.0:
            raise ValueError(f"test_fraction must lie in (0, 1), got {self.test_fraction}")
        if self.horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {self.horizon}")
        if self.target not in TARGETS:
            raise ValueError(f"target must be one of {TARGETS}, got {self.target!r}")
        if self.n_frequencies is not None and self.n_frequencies < 1:
            raise ValueError(f"n_frequencies must be >= 1, got {self.n_frequencies}")
        if self.max_search_iterations < 0 or self.n_search < 2:
            raise ValueError("max_search_iterations must be >= 0 and n_search >= 2, got "
                             f"{self.max_search_iterations}, {self.n_search}")
        if not 0.0 < self.lengthscale_min < 100.0:
            raise ValueError(f"lengthscale_min must lie in (0, 100), got {self.lengthscale_min}")


@dataclass
class PhaseData:
    """One phase's transitions of a run, in recording order."""

    X: np.ndarray        # (N, D)
    U: np.ndarray        # (N, U)
    Xn: np.ndarray       # (N, D)
    crossed: np.ndarray  # (N,) bool: the step ended in a phase switch
    trial: np.ndarray    # (N,) int
    to_end: np.ndarray | None = None  # (N,) control steps from the sample to its trial's last step

    def subset(self, mask: np.ndarray) -> "PhaseData":
        return PhaseData(self.X[mask], self.U[mask], self.Xn[mask], self.crossed[mask], self.trial[mask],
                         None if self.to_end is None else self.to_end[mask])

    def __len__(self) -> int:
        return len(self.X)


@dataclass
class RunData:
    """What :func:`diagnose` needs from a run directory."""

    config: LearnConfig
    names: tuple[str, ...]
    phases: dict[str, PhaseData]
    logs: list[dict[str, np.ndarray]]  # per finished trial: log_phase, log_source, log_plan_hit_bound
    path: str = ""
    reasons: dict[int, str] = dataclasses.field(default_factory=dict)  # trial -> how it ended (metrics)


# --- the error measure ---------------------------------------------------------------------------


def normalised_rmse(true_change, predicted_change) -> np.ndarray:
    """Per dimension ``RMSE(pred - true) / std(true)`` over the rows (NaN where the spread is 0 or
    there are fewer than 2 rows). Both arguments are changes ``x_{t+h} - x_t`` (N, D)."""
    T = np.asarray(true_change, dtype=float)
    P = np.asarray(predicted_change, dtype=float)
    if T.shape != P.shape or T.ndim != 2:
        raise ValueError(f"true {T.shape} and predicted {P.shape} changes must be equal 2-D shapes")
    if T.shape[0] < 2:
        return np.full(T.shape[1], np.nan)
    rmse = np.sqrt(np.mean((P - T) ** 2, axis=0))
    spread = T.std(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(spread > 0, rmse / np.where(spread > 0, spread, 1.0), np.nan)


# --- leave-trials-out split ----------------------------------------------------------------------


def samples_per_trial(phases: dict[str, PhaseData]) -> dict[int, int]:
    """Number of samples (both phases) of each trial, in trial order."""
    ids = np.concatenate([p.trial for p in phases.values()]) if phases else np.zeros(0, int)
    uniq, counts = np.unique(ids.astype(int), return_counts=True)
    return {int(t): int(c) for t, c in zip(uniq, counts)}


def leave_trials_out(counts: dict[int, int], test_fraction: float) -> tuple[list[int], list[int]]:
    """``(train_trials, test_trials)``: the *last* trials holding at least ``test_fraction`` of the
    samples are held out, all earlier ones are for training (at least one trial on each side)."""
    trials = sorted(counts)
    if len(trials) < 2:
        raise ValueError(f"a leave-trials-out split needs at least 2 trials with samples, got {len(trials)}")
    total = sum(counts.values())
    test: list[int] = []
    held = 0
    for t in reversed(trials[1:]):
        test.insert(0, t)
        held += counts[t]
        if held >= test_fraction * total:
            break
    train = [t for t in trials if t not in set(test)]
    return train, test


def training_prefix(train_trials: list[int], counts: dict[int, int], fraction: float) -> list[int]:
    """The first trials of ``train_trials`` whose samples add up to at most ``fraction`` of theirs
    (at least the first trial)."""
    total = sum(counts[t] for t in train_trials)
    out, acc = [], 0
    for t in train_trials:
        if out and acc + counts[t] > fraction * total + 1e-9:
            break
        out.append(t)
        acc += counts[t]
    return out


# --- predictions -----------------------------------------------------------------------------------


def chain_starts(data: PhaseData, H: int, atol: float = 1e-9) -> np.ndarray:
    """Start indices i of windows i .. i+H-1 of one trial in which every sample's ``x_next`` is the next
    sample's ``x`` (no phase switch or role swap inside), so an H-step rollout can be scored against
    ``Xn[i+H-1]``."""
    N = len(data)
    if N < H:
        return np.zeros(0, int)
    link = np.ones(max(N - 1, 0), bool)
    if N > 1:
        link = (data.trial[1:] == data.trial[:-1]) & np.all(
            np.abs(data.Xn[:-1] - data.X[1:]) <= atol * (1.0 + np.abs(data.X[1:])), axis=1)
    # window i valid iff link[i .. i+H-2] all true
    if H == 1:
        return np.arange(N)
    c = np.concatenate([[0], np.cumsum(~link)])
    starts = np.arange(N - H + 1)
    return starts[c[starts + H - 1] - c[starts] == 0]


def one_step_error(model, data: PhaseData) -> np.ndarray:
    """Normalised one-step error (Eq. 1 point prediction) of ``model`` on ``data``, per dimension."""
    if len(data) < 2:
        return np.full(data.X.shape[1], np.nan)
    mean, _ = model.predict(data.X, data.U)
    return normalised_rmse(data.Xn - data.X, mean - data.X)


def h_step_error(model: TransitionModel, data: PhaseData, H: int) -> tuple[np.ndarray, int]:
    """Normalised H-step error of the moment-matching rollout (the recursion of Eq. 1 inside Eq. 2)
    from ``N(x_i, 0)`` under the recorded controls, and the number of windows scored."""
    starts = chain_starts(data, H)
    D = data.X.shape[1]
    if starts.size < 2:
        return np.full(D, np.nan), int(starts.size)
    pred = np.empty((starts.size, D))
    zero = np.zeros((D, D))
    for k, i in enumerate(starts):
        pred[k] = model.rollout(data.X[i], zero, data.U[i:i + H])[-1][0]
    true = data.Xn[starts + H - 1]
    base = data.X[starts]
    return normalised_rmse(true - base, pred - base), int(starts.size)


def loss_quantities(names, X) -> dict[str, np.ndarray]:
    """The quantities the planner's losses act on, from state vectors (N, D) of any formulation:
    ``E_sum = E_g + E_R + E_T + E_S`` (Eq. 21 compares it with E*; for the standard state Eq. 18 from
    P_z, P_R_dot, P_T_dot and the springs) and ``psi_swg_w = psi_swg + theta_T`` (Eq. 33, tracked by
    Eq. 23 with phi_swg)."""
    from eed import energy
    from eed.params import RobotParams

    X = np.atleast_2d(np.asarray(X, dtype=float))
    col = {n: X[:, i] for i, n in enumerate(names)}
    out = {"psi_swg_w": col["psi_swg"] + col["theta_T"]}
    if "E_g" in col:
        out["E_sum"] = col["E_g"] + col["E_R"] + col["E_T"] + col["E_S"]
    elif "P_z" in col:
        r = RobotParams()
        springs = np.stack([col[f"theta_spr_{j}"] for j in ("1L", "2L", "1R", "2R")], axis=-1)
        E = energy.energy_vector(col["P_z"], col["P_R_dot"], col["P_T_dot"], springs,
                                 np.asarray(r.spring_constants), r.m, r.g)
        out["E_sum"] = E.sum(axis=-1)
    return out


def loss_quantity_error(model, data: PhaseData, names) -> dict[str, float | None]:
    """Normalised one-step error of :func:`loss_quantities` (change of the quantity over one step)."""
    if len(data) < 2:
        return {}
    mean, _ = model.predict(data.X, data.U)
    return loss_quantity_error_arrays(data.X, data.Xn, mean, names)


def loss_quantity_error_arrays(X, Xn, pred, names) -> dict[str, float | None]:
    """:func:`loss_quantity_error` from the states ``X``, the true ``Xn`` and predicted next states."""
    q0, q1, qp = (loss_quantities(names, A) for A in (X, Xn, pred))
    out = {}
    for k in q0:
        e = normalised_rmse((q1[k] - q0[k])[:, None], (qp[k] - q0[k])[:, None])[0]
        out[k] = None if not np.isfinite(e) else round(float(e), 4)
    return out


def trial_folds(counts: dict[int, int], k: int) -> list[list[int]]:
    """``k`` folds of whole, consecutive trials with about equal numbers of samples (for a
    leave-trials-out cross-validation: each fold is held out once, the model fitted on the others)."""
    trials = sorted(counts)
    if not 2 <= k <= len(trials):
        raise ValueError(f"need 2 <= folds <= trials ({len(trials)}), got {k}")
    total = sum(counts.values())
    folds: list[list[int]] = [[] for _ in range(k)]
    acc = 0
    for t in trials:
        f = min(int(k * (acc + 0.5 * counts[t]) / total), k - 1)
        folds[f].append(t)
        acc += counts[t]
    return [f for f in folds if f]


def pool_runs(runs: list[RunData], stride: int = 100_000) -> RunData:
    """One :class:`RunData` of several runs of the same state formulation; trial ids become
    ``i * stride + trial`` for run i, so trials of different runs never share an id."""
    if not runs or len({r.names for r in runs}) != 1:
        raise ValueError("pool_runs needs runs of one state formulation")
    phases = {}
    for ph in PHASES:
        parts = [r.phases[ph] for r in runs]
        to_end = None if any(p.to_end is None for p in parts) else np.concatenate([p.to_end for p in parts])
        phases[ph] = PhaseData(*(np.concatenate([getattr(p, a) for p in parts])
                                 for a in ("X", "U", "Xn", "crossed")),
                               np.concatenate([i * stride + p.trial for i, p in enumerate(parts)]), to_end)
    reasons = {i * stride + t: v for i, r in enumerate(runs) for t, v in r.reasons.items()}
    return RunData(config=runs[0].config, names=runs[0].names, phases=phases,
                   logs=[l for r in runs for l in r.logs], path=",".join(r.path for r in runs),
                   reasons=reasons)


class LinearModel:
    """Least-squares linear baseline ``x_{t+1} - x_t = [x, u, 1] W`` (a reference, not the paper's model)."""

    def fit(self, X, U, Xn) -> "LinearModel":
        Z = np.hstack([X, U, np.ones((len(X), 1))])
        self.W = np.linalg.lstsq(Z, Xn - X, rcond=None)[0]
        return self

    def predict(self, X, U):
        Z = np.hstack([X, U, np.ones((len(X), 1))])
        return X + Z @ self.W, np.zeros_like(X)


def fit_model(data: PhaseData, options: DiagnoseOptions, n_frequencies: int, seed: int) -> TransitionModel:
    """The loop's model (LGM-FF transition model, hyperparameters by marginal likelihood) on ``data``."""
    train = data if options.include_crossed else data.subset(~data.crossed)
    if len(train) < 2:
        raise ValueError(f"too few training samples ({len(train)}) to fit a model")
    return TransitionModel(n_frequencies=n_frequencies, seed=seed, target=options.target,
                           max_search_iterations=options.max_search_iterations,
                           n_search=options.n_search,
                           lengthscale_bounds=(options.lengthscale_min, 100.0)).fit(train.X, train.U, train.Xn)


# --- planner statistics ------------------------------------------------------------------------------


def planner_bound_stats(logs: list[dict[str, np.ndarray]]) -> dict:
    """Share of each control source and, among planned steps, how often the first control sat on a
    bound of the control box, per phase (``log_phase`` 0 = DS, 1 = SS)."""
    phase = np.concatenate([np.ravel(l["log_phase"]) for l in logs if "log_phase" in l] or [np.zeros(0)])
    source = np.concatenate([np.ravel(l["log_source"]) for l in logs if "log_source" in l] or [np.zeros(0)])
    hit = np.concatenate([np.ravel(l["log_plan_hit_bound"]) for l in logs if "log_plan_hit_bound" in l]
                         or [np.zeros(0)]).astype(bool)
    n = int(source.size)
    out: dict = {"steps": n, "source": {name: (float(np.mean(source == k)) if n else None)
                                        for k, name in SOURCES.items()}}
    hits = {}
    for name, mask in (("DS", phase == 0), ("SS", phase == 1), ("all", np.ones(n, bool))):
        planned = mask & (source == 0) if n and hit.size == n else np.zeros(n, bool)
        hits[name] = {"planned_steps": int(planned.sum()),
                      "on_bound": float(np.mean(hit[planned])) if planned.any() else None}
    out["hit_bound"] = hits
    return out


# --- the diagnosis ------------------------------------------------------------------------------------


def _finite_list(a) -> list:
    return [None if not np.isfinite(v) else round(float(v), 4) for v in np.ravel(a)]


def diagnose_phase(data: PhaseData, train_trials: list[int], test_trials: list[int],
                   counts: dict[int, int], options: DiagnoseOptions, n_frequencies: int,
                   seed: int, names=()) -> dict:
    """The data-amount curve of one phase's model: for each training fraction, out-of-sample (all
    test samples and those without a phase switch) and in-sample one-step error, and the
    out-of-sample H-step error, per dimension."""
    test = data.subset(np.isin(data.trial, test_trials))
    test_nc = test.subset(~test.crossed)
    rows = []
    for frac in options.fractions:
        used = training_prefix(train_trials, counts, frac)
        train = data.subset(np.isin(data.trial, used))
        row = {"fraction": frac, "trials": len(used), "n_train": len(train),
               "train_s": sum(counts[t] for t in used) / F_CONTROL}
        if len(train) < 2 or (not options.include_crossed and int((~train.crossed).sum()) < 2):
            row.update(one_step_out=None, one_step_out_noncrossed=None, one_step_in=None,
                       h_step_out=None, h_windows=0, loss_quantities_out={})
            rows.append(row)
            continue
        model = fit_model(train, options, n_frequencies, seed)
        h_err, windows = h_step_error(model, test, options.horizon)
        row.update(loss_quantities_out=loss_quantity_error(model, test, names),
                   one_step_out=_finite_list(one_step_error(model, test)),
                   one_step_out_noncrossed=_finite_list(one_step_error(model, test_nc)),
                   one_step_in=_finite_list(one_step_error(model, train)),
                   h_step_out=_finite_list(h_err), h_windows=windows)
        rows.append(row)
    return {"n": len(data), "n_test": len(test), "n_test_crossed": int(test.crossed.sum()),
            "crossed_share": round(float(np.mean(data.crossed)), 4) if len(data) else None,
            "curve": rows}


def diagnose(run: RunData, options: DiagnoseOptions = DiagnoseOptions()) -> dict:
    """The full diagnosis of a run (see the module docstring); a JSON-ready dict."""
    counts = samples_per_trial(run.phases)
    train_trials, test_trials = leave_trials_out(counts, options.test_fraction)
    M = options.n_frequencies or run.config.n_frequencies
    seed = run.config.seed if options.seed is None else options.seed
    return {
        "run": run.path, "state": run.config.state, "names": list(run.names),
        "options": {**dataclasses.asdict(options), "n_frequencies": M, "seed": seed},
        "split": {"train_trials": len(train_trials), "test_trials": len(test_trials),
                  "first_test_trial": test_trials[0],
                  "train_s": sum(counts[t] for t in train_trials) / F_CONTROL,
                  "test_s": sum(counts[t] for t in test_trials) / F_CONTROL},
        "phases": {ph: diagnose_phase(run.phases[ph], train_trials, test_trials, counts, options, M, seed,
                                      run.names) for ph in PHASES},
        "planner": planner_bound_stats(run.logs),
    }


def load_run(path) -> RunData:
    """Read a run directory (:class:`eed.learning.rundir.RunDir`): config, samples, trial logs."""
    rd = RunDir(path)
    config = rd.config()
    layout = STATE_FORMULATIONS[config.state]
    files = rd.trial_files()
    if not files:
        raise FileNotFoundError(f"{rd.path} holds no finished trial (trials/trial_*.npz)")
    parts: dict[str, list] = {ph: [] for ph in PHASES}
    logs = []
    for f in files:
        with np.load(f) as z:
            phase_log = np.ravel(z["log_phase"]) if "log_phase" in z.files else None
            for k_ph, ph in enumerate(PHASES):
                p = ph.lower()
                cols = [z[f"{p}_{k}"] for k in ("X", "U", "Xn", "crossed", "trial")]
                n = np.ravel(cols[3]).size
                # steps to the trial's end, when the per-step phase log matches the samples
                steps = np.flatnonzero(phase_log == k_ph) if phase_log is not None else None
                cols.append(phase_log.size - 1 - steps if steps is not None and steps.size == n
                            else np.full(n, -1))
                parts[ph].append(cols)
            logs.append({k: z[k] for k in ("log_phase", "log_source", "log_plan_hit_bound") if k in z.files})
    D, U = layout.dim(), {"DS": 1, "SS": 2}
    phases = {}
    for ph in PHASES:
        cols = list(zip(*parts[ph]))
        X, Uc, Xn = (np.concatenate([np.reshape(a, (-1, n)) for a in c]) for c, n in
                     zip(cols[:3], (D, U[ph], D)))
        phases[ph] = PhaseData(X, Uc, Xn, np.concatenate(cols[3]).astype(bool),
                               np.concatenate(cols[4]).astype(int), np.concatenate(cols[5]).astype(int))
    reasons = {int(m["trial"]): str(m.get("reason")) for m in rd.metrics() if "trial" in m}
    return RunData(config=config, names=layout.names(), phases=phases, logs=logs, path=str(rd.path),
                   reasons=reasons)


# --- output ------------------------------------------------------------------------------------------


def _fmt(v) -> str:
    return "   -" if v is None else f"{v:5.2f}"


def format_report(result: dict) -> str:
    """Text tables: per phase, rows = state dimensions, columns = out-of-sample one-step error at each
    data fraction, in-sample at the largest, H-step out-of-sample at the largest."""
    sp = result["split"]
    H = result["options"]["horizon"]
    lines = [f"run {result['run']}  state {result['state']}  M = {result['options']['n_frequencies']}  "
             f"target {result['options']['target']}  crossed samples in training: "
             f"{result['options']['include_crossed']}",
             f"leave-trials-out: train {sp['train_trials']} trials ({sp['train_s']:.1f} s), "
             f"test {sp['test_trials']} later trials ({sp['test_s']:.1f} s)",
             "error = RMSE of the predicted change / std of the true change (1.0 = no skill)"]
    width = max(len(n) for n in result["names"]) + 2
    for ph in PHASES:
        d = result["phases"][ph]
        curve = d["curve"]
        last = curve[-1]
        head = [f"out {r['fraction']:.0%} ({r['n_train']})" for r in curve] + ["in 100%", f"H={H} out"]
        lines += ["", f"{ph}: {d['n']} samples, {d['n_test']} test ({d['n_test_crossed']} phase-crossing), "
                      f"{last['h_windows']} H-step windows",
                  " " * width + " ".join(f"{h:>14}" for h in head)]
        for j, name in enumerate(result["names"]):
            vals = [r["one_step_out"][j] if r["one_step_out"] else None for r in curve]
            vals += [last["one_step_in"][j] if last["one_step_in"] else None,
                     last["h_step_out"][j] if last["h_step_out"] else None]
            lines.append(f"{name:<{width}}" + " ".join(f"{_fmt(v):>14}" for v in vals))
        lq = " ".join(f"{k} {_fmt(v).strip()}" for k, v in (last.get("loss_quantities_out") or {}).items())
        if lq:
            lines.append(f"loss quantities, one-step out at 100%: {lq}")
    pl = result["planner"]
    src = ", ".join(f"{k} {v:.0%}" for k, v in pl["source"].items() if v is not None)
    lines += ["", f"planner: {pl['steps']} logged steps ({src or 'none'})"]
    for ph in ("DS", "SS", "all"):
        h = pl["hit_bound"][ph]
        share = "-" if h["on_bound"] is None else f"{h['on_bound']:.0%}"
        lines.append(f"  {ph}: first control on a box bound in {share} of {h['planned_steps']} planned steps")
    return "\n".join(lines)


def plot_curves(result: dict, path) -> Path:
    """PNG: out-of-sample one-step (top) and H-step (bottom) error vs training samples, one line per
    state dimension, one column per phase."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(12, 8), sharey="row", squeeze=False)
    H = result["options"]["horizon"]
    for c, ph in enumerate(PHASES):
        curve = [r for r in result["phases"][ph]["curve"] if r["one_step_out"]]
        n = [r["n_train"] for r in curve]
        for row, key, title in ((0, "one_step_out", "one-step"), (1, "h_step_out", f"{H}-step")):
            ax = axes[row][c]
            for j, name in enumerate(result["names"]):
                y = [np.nan if r[key] is None or r[key][j] is None else r[key][j] for r in curve]
                ax.plot(n, y, marker="o", label=name)
            ax.axhline(1.0, color="k", lw=0.8, ls="--")
            ax.set_title(f"{ph} model, {title} out-of-sample")
            ax.set_xlabel("training samples")
            ax.set_ylabel("RMSE / std of true change")
            ax.grid(alpha=0.3)
    # up to 5 (no-skill is 1): larger errors leave the plot, the text/JSON output has them
    top = max([1.5] + [min(float(np.nanmax(l.get_ydata())) * 1.05, 5.0) for a in axes.flat for l in a.lines
                       if np.any(np.isfinite(l.get_ydata()))])
    for a in axes.flat:
        a.set_ylim(0, top)
    axes[0][1].legend(fontsize=7, loc="upper right", ncol=2)
    fig.suptitle(f"{result['run']} ({result['state']} state, M = {result['options']['n_frequencies']})")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def to_json(result: dict) -> str:
    return json.dumps(result)
