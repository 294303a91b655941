"""How predictable is the best DS kick from the robot's state? A ceiling for any learned kick model (L14-L17).

The learned kick of deviation L14 picks, at a DS state, the kick whose predicted 16-step Eq. (21) loss
is smallest. :mod:`eed.studies.lookahead_check` measures its choice against the replica: at every DS
state of an evaluation walk, K kicks spread over the state-aware box are simulated, which gives that
state's *clean* loss curve over the kick (no noise from one kick per state, no on-policy bias). This
module asks what no learned model can beat: given those clean curves at the DS states of *other*
walks, how well does a predictor of the curve from the state pick the kick at the states of a held-out
walk (leave one walk out)?

* inputs: the 9-D energy state ``x`` (what L14 sees), the sensor frame (what a robot could feed a
  model), and the full simulator state (``qpos`` without the forward position, and ``qvel``);
* predictors: a ridge regression of the K losses on the standardised input, and the mean curve of the
  k nearest training states;
* baselines: always the box's upper edge (the softest kick, ablation L16), the one kick index that is
  best on average over the training walks (a fixed rule), and each state's own quadratic trend of its
  curve (:func:`eed.studies.lookahead_check.smooth_choice_regret`: a choice that knew the trend of
  *this* state, an oracle).

Regret = the replica's loss of the pick minus that of the best of the K kicks (mean over states). If
a predictor trained on clean curves cannot beat the fixed rules, a model learned from one noisy kick
per state cannot either: the data then limit learning, not the model class.

Use: ``eed diagnose RUN --lookahead --json > RUN.json`` for several runs (each is one group), then
``python -m eed.studies.kick_ceiling RUN1.json RUN2.json ...``.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from eed.studies.lookahead_check import smooth_choice_regret

INPUTS = ("x", "frame", "sim")
"""Inputs a predictor may use: the energy state, the sensor frame, the simulator state."""


def _input(row: dict, name: str) -> list[float] | None:
    if name == "x":
        return row.get("x")
    if name == "frame":
        return row.get("frame")
    if name == "sim":
        if "qpos" not in row or "qvel" not in row:
            return None
        return list(row["qpos"][1:]) + list(row["qvel"])  # qpos[0] is the forward position: not a state
    raise ValueError(f"unknown input {name!r} (choose from {INPUTS})")


def load_reports(paths: Sequence[str | Path]) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """``(groups (N,), L (N, K), inputs {name: (N, d)})`` from lookahead-check reports (the JSON of
    ``eed diagnose DIR --lookahead --json``); each file is one group. An input is kept only if every
    state of every report has it (reports written before the frame and simulator state were logged
    have only ``x``)."""
    groups, curves, rows = [], [], []
    for i, path in enumerate(paths):
        report = json.loads(Path(path).read_text())
        states = report.get("states")
        if states is None:
            raise ValueError(f"{path}: not a lookahead-check report (no 'states'; write it with "
                             f"eed diagnose DIR --lookahead --json)")
        for r in states:
            groups.append(i)
            curves.append(r["loss_kicks"])
            rows.append(r)
    if len(set(groups)) < 2:
        raise ValueError(f"need the DS states of at least two walks (reports with states), got {len(set(groups))}")
    L = np.asarray(curves, dtype=float)
    if L.ndim != 2 or L.shape[1] < 2 or not np.all(np.isfinite(L)):
        raise ValueError(f"the reports' loss curves must be finite and of one length >= 2, got shape {L.shape}")
    inputs = {}
    for name in INPUTS:
        vals = [_input(r, name) for r in rows]
        if all(v is not None for v in vals) and len({len(v) for v in vals}) == 1:
            inputs[name] = np.asarray(vals, dtype=float)
    if "x" not in inputs:
        raise ValueError("the reports' states have no energy state 'x'")
    return np.asarray(groups), L, inputs


def pick_regret(L: np.ndarray, predicted: np.ndarray) -> np.ndarray:
    """Per state: the true loss of the kick with the smallest *predicted* loss minus the best true loss."""
    pick = np.argmin(predicted, axis=1)
    return L[np.arange(len(L)), pick] - L.min(axis=1)


Predictor = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
"""``predict(X_train, L_train, X_test) -> predicted curves (n_test, K)``."""


def leave_one_group_out(groups: np.ndarray, X: np.ndarray, L: np.ndarray, predict: Predictor) -> float:
    """Mean regret over all states of the picks of ``predict``, each group predicted by a fit on the others."""
    regret = np.empty(len(L))
    for g in np.unique(groups):
        test = groups == g
        regret[test] = pick_regret(L[test], predict(X[~test], L[~test], X[test]))
    return float(regret.mean())


def _standardise(train: np.ndarray, *others: np.ndarray) -> list[np.ndarray]:
    keep = train.std(axis=0) > 1e-9  # constant columns carry nothing
    mu, sd = train[:, keep].mean(axis=0), train[:, keep].std(axis=0)
    return [(a[:, keep] - mu) / sd for a in (train, *others)]


def ridge_predictor(lam: float) -> Predictor:
    """Least squares of the K losses on [1, standardised input], penalty ``lam`` on all but the intercept."""
    if not (np.isfinite(lam) and lam >= 0):
        raise ValueError(f"lam must be finite and >= 0, got {lam}")

    def predict(Xtr, Ltr, Xte):
        A, B = _standardise(Xtr, Xte)
        F, G = np.hstack([np.ones((len(A), 1)), A]), np.hstack([np.ones((len(B), 1)), B])
        P = lam * np.eye(F.shape[1])
        P[0, 0] = 0.0
        return G @ np.linalg.solve(F.T @ F + P + 1e-9 * np.eye(F.shape[1]), F.T @ Ltr)

    return predict


def knn_predictor(k: int) -> Predictor:
    """The mean curve of the ``k`` training states nearest in the standardised input."""
    if int(k) < 1:
        raise ValueError(f"k must be >= 1, got {k}")

    def predict(Xtr, Ltr, Xte):
        A, B = _standardise(Xtr, Xte)
        d2 = (B ** 2).sum(1)[:, None] - 2.0 * B @ A.T + (A ** 2).sum(1)[None, :]
        nearest = np.argsort(d2, axis=1, kind="stable")[:, : min(int(k), len(A))]
        return Ltr[nearest].mean(axis=1)

    return predict


def fixed_index_predictor(Xtr, Ltr, Xte) -> np.ndarray:
    """Ignores the state: the training walks' mean curve, i.e. the one kick index best on average."""
    return np.broadcast_to(Ltr.mean(axis=0), (len(Xte), Ltr.shape[1]))


def ceiling(paths: Sequence[str | Path], lams: Sequence[float] = (1.0, 100.0),
            ks: Sequence[int] = (5, 20, 50)) -> dict:
    """The leave-one-walk-out regrets of the module docstring, for every input the reports hold."""
    groups, L, inputs = load_reports(paths)
    n, K = L.shape
    upper = L[:, -1] - L.min(axis=1)
    worst = np.sort(upper)[::-1][: max(1, n // 10)]
    out = {"states": n, "walks": int(len(np.unique(groups))), "kicks": K, "inputs": sorted(inputs),
           "regret_upper_edge": float(upper.mean()),
           "regret_fixed_index": leave_one_group_out(groups, inputs["x"], L, fixed_index_predictor),
           "regret_own_quadratic_trend": smooth_choice_regret(L, 2),
           "upper_edge_regret_share_of_worst_tenth": float(worst.sum() / max(upper.sum(), 1e-12)),
           "predictors": {}}
    for name, X in inputs.items():
        res = {f"ridge {lam:g}": leave_one_group_out(groups, X, L, ridge_predictor(lam)) for lam in lams}
        res.update({f"knn {k}": leave_one_group_out(groups, X, L, knn_predictor(k)) for k in ks})
        out["predictors"][name] = res
    return out


def format_ceiling(report: dict) -> str:
    lines = [f"Best-kick ceiling: {report['states']} DS states of {report['walks']} walks, "
             f"{report['kicks']} simulated kicks each; regret (loss - best kick's), leave one walk out",
             f"  always the upper edge (softest kick) {report['regret_upper_edge']:.3f}; the best fixed "
             f"index of the other walks {report['regret_fixed_index']:.3f}; each state's own quadratic "
             f"trend (oracle) {report['regret_own_quadratic_trend']:.3f}",
             f"  the worst tenth of the states hold {100 * report['upper_edge_regret_share_of_worst_tenth']:.0f} % "
             f"of the upper edge's regret"]
    for name, res in report["predictors"].items():
        lines.append(f"  from {name:5s}: " + ", ".join(f"{k} {v:.3f}" for k, v in res.items()))
    return "\n".join(lines)


def main(argv=None) -> int:
    import argparse
    import sys

    p = argparse.ArgumentParser(prog="python -m eed.studies.kick_ceiling",
                                description="how predictable the best DS kick is from the state (module docstring)")
    p.add_argument("reports", nargs="+", help="JSON of `eed diagnose DIR --lookahead --json`, one per walk")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    args = p.parse_args(argv)
    try:
        report = ceiling(args.reports)
    except (ValueError, FileNotFoundError, KeyError, json.JSONDecodeError) as exc:
        print(f"kick_ceiling: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(report) if args.json else format_ceiling(report))
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
