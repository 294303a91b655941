"""Does the learned lookahead model (deviation L14) rank the kicks as the replica does?

The L14 planner picks, at each DS step, the kick whose *predicted* 16-step Eq. (21) loss is smallest.
It helps only if the model's ranking of the kicks at a fixed state matches the truth, which a good
out-of-sample fit does not guarantee (in closed-loop data the kick is nearly a function of the state;
:mod:`eed.studies.sensitivity` shows that trap for the one-step models). So this measures the ranking
directly against the replica:

* an evaluation walk with the run's final models (no learning, trial ``EVAL_TRIAL``) in the run's
  condition; at every DS step it reaches,
* ``K`` kicks spread over that step's state-aware box are scored twice: by the model
  (``LookaheadModel.loss``) and by simulating each on a copy of the replica for H steps, each step's
  loss measured on the leg supporting it, with the agent's own policy afterwards
  (:func:`eed.studies.oracle.rollout_loss`, ``follow_support``);
* per state: the rank correlation of the two scores over the K kicks, and the replica's loss of the
  model's choice, of u* and of the best kick (the *regret* of a choice = its loss minus the best's).

Summary: the median rank correlation, the mean regret of the model's choice against u*'s and against
two fixed rules (always the box's upper edge u* + delta, the softest kick, or its lower edge) and
against a choice that knew each state's linear or quadratic trend of the replica's losses, where
in the box the model's and the replica's best kicks lie, and the share of states where the model's
choice scored better / worse than u* on the replica.

"""

from __future__ import annotations

import numpy as np

from eed.gait.phases import DS
from eed.gait.reference import ds_reference
from eed.learning.mbrl import F_CONTROL
from eed.options.lookahead import LOOK
from eed.observation import frame_vector
from eed.studies.oracle import AgentWrapper, ds_rollout_loss

EVAL_TRIAL = 20_000
"""Trial index (seed) of the checked walk: not a learning or evaluation trial's start."""


def _rank(a: np.ndarray) -> np.ndarray:
    r = np.empty(a.size)
    r[np.argsort(a, kind="stable")] = np.arange(a.size)
    return r


def rank_correlation(a, b) -> float:
    """Spearman's rank correlation of two score vectors (NaN if either is constant)."""
    ra, rb = _rank(np.asarray(a, float)), _rank(np.asarray(b, float))
    if np.std(ra) == 0 or np.std(rb) == 0 or np.ptp(a) == 0 or np.ptp(b) == 0:
        return float("nan")
    return float(np.corrcoef(ra, rb)[0, 1])


class _CheckingAgent(AgentWrapper):
    """The run's agent; at each DS step (at most ``max_states``) it scores K kicks by the model and
    by the replica before acting as usual."""

    _OWN = ("inner", "env", "K", "max_states", "rows")

    def __init__(self, agent, env, candidates: int, max_states: int):
        self.inner, self.env, self.K, self.max_states = agent, env, candidates, max_states
        self.rows: list[dict] = []

    def act(self, frame):
        ag = self.inner
        look = ag.models.get(LOOK)
        command = ag.act(frame)
        gp = ag.tracker.state
        if look is None or gp.phase != DS or len(self.rows) >= self.max_states:
            return command
        x = ag.acted.step.x
        box = ag.box(ag.acted.step, 1.0)
        lo, hi, u_star = float(box.lo[0][0]), float(box.hi[0][0]), float(box.u_star[0][0])
        u_star = min(max(u_star, lo), hi)
        kicks = np.linspace(lo, hi, self.K)
        H = ag.config.ds_lookahead
        E_star = ds_reference(ag.robot, ag.gait).E_star
        true = np.array([ds_rollout_loss(self.env, ag, frame, float(u), H, E_star, True)
                         for u in np.r_[kicks, u_star]])
        pred = look.loss(x, kicks)
        chosen = int(np.argmin(pred))
        best = float(true[:-1].min())
        self.rows.append({"rank_corr": rank_correlation(pred, true[:-1]),
                          "loss_model_choice": float(true[chosen]), "loss_u_star": float(true[-1]),
                          "loss_best": best, "kick_model": float(kicks[chosen]), "u_star": u_star,
                          "loss_kicks": true[:-1].tolist(), "index_model": chosen,
                          "index_best": int(np.argmin(true[:-1])),
                          "x": np.asarray(x, float).reshape(-1).tolist(), "box": [lo, hi],
                          "frame": frame_vector(frame).tolist(),
                          "qpos": self.env.data.qpos.tolist(), "qvel": self.env.data.qvel.tolist()})
        return command


POSITION_EDGES = (0.0, 0.25, 0.5, 0.75, 1.0)
"""Quarters of the box for :func:`logged_kick_positions` (0 = its lower edge, 1 = its upper edge)."""


def relative_kicks(rd, agent) -> np.ndarray:
    """``(u - lo) / (hi - lo)``, the place in its state-aware box [lo, hi] of every *planned* DS kick of
    the run's learning trials (source 'plan'; boxes of zero width, e.g. at the knee guard G9, left
    out), each box rebuilt from the step's logged sensor frame with ``agent``'s parameters."""
    from eed.observation import frame_from_vector
    from eed.gait.phases import GaitPhase

    rel = []
    for path in rd.trial_files():
        with np.load(path) as z:
            if "log_frame" not in z.files:
                continue
            phase, support, u, source, frames = (z[k] for k in ("log_phase", "log_support", "log_u",
                                                               "log_source", "log_frame"))
        for t in np.flatnonzero((phase == 0) & (source == 0)):
            gp = GaitPhase(DS, int(support[t]))
            box = agent.box(agent.step_of(frame_from_vector(frames[t]), gp), 1.0)
            lo, hi = float(box.lo[0][0]), float(box.hi[0][0])
            if hi - lo > 1e-9:
                rel.append((u[t, 0] - lo) / (hi - lo))
    return np.asarray(rel, dtype=float)


def logged_kick_positions(rd, agent) -> dict:
    """Where the run's planned DS kicks sat in their box (:func:`relative_kicks`): counts in its
    quarters (a value past an edge, from the actuator clamp, in the end bin). A kick model can only
    learn where its data are."""
    rel = np.clip(relative_kicks(rd, agent), POSITION_EDGES[0], POSITION_EDGES[-1])
    counts = np.histogram(rel, bins=POSITION_EDGES)[0] if rel.size else np.zeros(len(POSITION_EDGES) - 1, int)
    return {"planned_kicks": int(rel.size), "bins": list(POSITION_EDGES), "counts": counts.tolist()}


def check(run_dir, candidates: int = 9, max_states: int = 150) -> dict:
    """The ranking check of a saved L14 run's final models (module docstring)."""
    from eed.learning.agent import WalkingAgent
    from eed.learning.ahead import planner_options
    from eed.learning.mbrl import load_models, make_env
    from eed.learning.rundir import RunDir
    from eed.learning.starts import reset_kwargs, trial_seed
    from eed.learning.trial import run_trial
    from eed.options import controls

    rd = RunDir(run_dir)
    config = rd.config()
    if not config.ds_lookahead:
        raise ValueError(f"{run_dir}: not a --ds-lookahead run (deviation L14)")
    source = controls(config)
    models = load_models(rd, source)
    if LOOK not in models:
        raise FileNotFoundError(f"{run_dir}: no saved lookahead model (models/look.npz)")
    env = make_env(config)
    agent = _CheckingAgent(WalkingAgent(config, models, explore=False, pmpc_options=planner_options(False),
                                        controls=source),
                           env, candidates, max_states)
    seed = trial_seed(config, EVAL_TRIAL)
    result = run_trial(env, agent, trial=EVAL_TRIAL, seed=seed, target_distance=config.target_distance,
                       max_steps=int(config.max_trial_s * F_CONTROL), reset_kwargs=reset_kwargs(config, seed))
    return {"run": str(run_dir), "walk": {"success": result.success, "distance_m": round(result.distance_m, 3),
                                          "reason": result.reason},
            "candidates": candidates, "horizon": config.ds_lookahead, "states": agent.rows,
            "summary": summarise(agent.rows), "data_kicks": logged_kick_positions(rd, agent.inner)}


def smooth_choice_regret(kicks: np.ndarray, degree: int) -> float:
    """Mean regret of picking, in each state (a row of ``kicks``: the replica's loss of K evenly spread
    kicks), the kick where a least-squares polynomial of ``degree`` through that row is smallest: what
    a model that knew each state's *smooth* trend over the kick exactly, and nothing finer, would lose."""
    kicks = np.asarray(kicks, dtype=float)
    s = np.linspace(-1.0, 1.0, kicks.shape[1])
    coef = np.polynomial.polynomial.polyfit(s, kicks.T, degree)          # (degree + 1, states)
    fitted = np.polynomial.polynomial.polyval(s, coef)                    # (states, K)
    pick = np.argmin(fitted, axis=1)
    return float(np.mean(kicks[np.arange(len(kicks)), pick] - kicks.min(axis=1)))


def summarise(rows: list[dict]) -> dict:
    if not rows:
        return {"states": 0}
    rc = np.array([r["rank_corr"] for r in rows])
    model = np.array([r["loss_model_choice"] for r in rows])
    ustar = np.array([r["loss_u_star"] for r in rows])
    best = np.array([r["loss_best"] for r in rows])
    out = {"states": len(rows), "rank_corr_median": float(np.nanmedian(rc)) if np.isfinite(rc).any() else None,
           "regret_model": float(np.mean(model - best)), "regret_u_star": float(np.mean(ustar - best)),
           "model_better_than_u_star": float(np.mean(model < ustar - 1e-9)),
           "model_worse_than_u_star": float(np.mean(model > ustar + 1e-9))}
    if all("loss_kicks" in r for r in rows):
        # fixed rules over the same simulated kicks: always the box's upper (soft) or lower (hard) edge;
        # and where in the box (0 = lower edge .. K - 1 = upper) the model's and the replica's best kicks lie
        kicks = np.array([r["loss_kicks"] for r in rows])
        K = kicks.shape[1]
        out.update(regret_upper_edge=float(np.mean(kicks[:, -1] - best)),
                   regret_lower_edge=float(np.mean(kicks[:, 0] - best)),
                   regret_smooth={deg: smooth_choice_regret(kicks, deg) for deg in (1, 2)},
                   index_model_counts=np.bincount([r["index_model"] for r in rows], minlength=K).tolist(),
                   index_best_counts=np.bincount([r["index_best"] for r in rows], minlength=K).tolist())
    return out


def format_check(report: dict) -> str:
    s, w = report["summary"], report["walk"]
    if not s.get("states"):
        return f"{report['run']}: the walk reached no DS step with a lookahead model"
    return "\n".join([
        f"Lookahead model (L14) vs the replica on {s['states']} DS states of one evaluation walk "
        f"({w['distance_m']} m, {w['reason']}); {report['candidates']} kicks per state, H = {report['horizon']}",
        f"  median rank correlation, model vs replica loss over the kicks: {s['rank_corr_median']:+.2f}",
        f"  mean regret on the replica (loss - best kick's): model's choice {s['regret_model']:.3f}, "
        f"u* {s['regret_u_star']:.3f}",
        f"  model's choice better than u* on the replica in {100 * s['model_better_than_u_star']:.0f} % "
        f"of states, worse in {100 * s['model_worse_than_u_star']:.0f} %",
    ] + ([
        f"  fixed rules: always the box's upper edge {s['regret_upper_edge']:.3f}, lower edge "
        f"{s['regret_lower_edge']:.3f}; a choice from each state's own linear / quadratic trend of the "
        f"replica's losses {s['regret_smooth'][1]:.3f} / {s['regret_smooth'][2]:.3f}",
        f"  kick index (lower edge .. upper edge) chosen by the model {s['index_model_counts']}, best on the "
        f"replica {s['index_best_counts']}",
    ] if "regret_upper_edge" in s else []) + ([
        f"  the learning trials' planned DS kicks by quarter of their box (lower .. upper edge): "
        f"{report['data_kicks']['counts']} of {report['data_kicks']['planned_kicks']}",
    ] if "data_kicks" in report else []))


def compare_targets(train_dirs, test_dirs, H: int = 16, n_frequencies: int = 100) -> dict:
    """Out-of-sample quality of the two targets L14 could learn, fitted on the trial logs of
    ``train_dirs`` and tested on those of ``test_dirs`` (other seeds): the absolute energy error
    ``|E*_t - 1^T E_{t+k}|`` and the step loss ``-exp(-|.|)`` (the one it learns), same inputs. Per horizon step k,
    the RMSE normalised by the test targets' standard deviation (1 = no better than a constant), and
    R^2 of the summed loss over the H steps (what the kick is chosen by)."""
    from eed.options.lookahead import lookahead_data
    from eed.learning.rundir import RunDir
    from eed.model.lgmff import LGMFF

    def load(dirs, target):
        parts = [lookahead_data(RunDir(d), H, target) for d in dirs]
        parts = [p for p in parts if len(p[0])]
        if not parts:
            raise FileNotFoundError(f"no DS steps in the trial logs of {list(dirs)}")
        return np.vstack([p[0] for p in parts]), np.vstack([p[1] for p in parts])

    out: dict = {"H": H}
    for target in ("loss", "abs_error"):
        (Ztr, ytr), (Zte, yte) = load(train_dirs, target), load(test_dirs, target)
        mean, _ = LGMFF(n_frequencies, 0).fit(Ztr, ytr).predict(Zte)
        nrmse = np.sqrt(np.mean((mean - yte) ** 2, axis=0)) / np.maximum(yte.std(axis=0), 1e-12)
        out[target] = {"nrmse_per_step": [round(float(v), 3) for v in nrmse],
                       "test_quantiles_p50_p99": [round(float(np.quantile(yte, q)), 3) for q in (0.5, 0.99)]}
        if target == "loss":
            out.update(train_samples=len(Ztr), test_samples=len(Zte))
            s_true, s_pred = yte.sum(axis=1), mean.sum(axis=1)
            out["loss"]["summed_r2"] = round(float(1.0 - np.mean((s_true - s_pred) ** 2) / s_true.var()), 3)
    return out


def main(argv=None) -> int:
    import argparse
    import json

    p = argparse.ArgumentParser(prog="python -m eed.studies.lookahead_check",
                                description="L14 lookahead model checks (see eed diagnose DIR --lookahead)")
    p.add_argument("--compare-targets", nargs="+", metavar="TRAIN_DIR", required=True,
                   help="run directories to fit on")
    p.add_argument("--test", nargs="+", metavar="TEST_DIR", required=True, help="run directories to test on")
    p.add_argument("--horizon", type=int, default=16)
    args = p.parse_args(argv)
    print(json.dumps(compare_targets(args.compare_targets, args.test, args.horizon), indent=1))
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
