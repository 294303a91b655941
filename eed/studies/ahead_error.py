"""Does the learned model predict the state its command will act in? (results.md, "Latency").

Sec. III-D's ahead scheme plans step t's control from the model's prediction of the state it will
act in. With a command latency d and L18's samples, that prediction is ``x̂(t + d) = f(x(t - 1 + d),
u_{t-1})``, and the run logs it with every planned step (``pred_x_mean``). This scores it, in the
logged learning trials of runs, against the state as it came: ``x(t + d)``, read between frames t
and t+1 as the agent reads it (linear, :func:`eed.learning.timing.interpolate`), with step t's
support leg. Beside it are two predictions that learn nothing, scored on the same steps:
- the frame extrapolated by d at its measured rates (L19's, what u* + predictor uses);
- the latest frame, no prediction at all.

``python -m eed.studies.ahead_error RUN...`` prints the RMS error per state entry and phase, as one
JSON object per phase. Only the later half of each run's trials counts (unless ``--all-trials``),
where the models have data::

    python -m eed.studies.ahead_error papers/kuo2023_eed/figures/latency-120/runs/ours-pred-d15/seed_{0,1,2,3,4}
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

PREDICTORS = ("model", "constant_rates", "latest_frame")


def run_errors(run: str, from_half: bool = True) -> tuple[list[str], dict]:
    """``(state names, {"phase": (n,), predictor: (n, D) errors})`` over a run's logged planned steps."""
    from eed.learning.agent import WalkingAgent
    from eed.learning.rundir import RunDir
    from eed.learning.timing import extrapolate, interpolate
    from eed.observation import frame_from_vector
    from eed.states import measure

    cfg = RunDir(run).config()
    if cfg.command_latency <= 0:
        raise ValueError(f"{run}: a run without a command latency plans from the frame itself")
    if cfg.servo_lag or cfg.transitions != "at-action":
        raise ValueError(f"{run}: its model predicts another moment than t + d (L21, L22)")
    # an agent only to turn frames into the run's state formulation (nothing it learns is used)
    agent = WalkingAgent(paper_config(cfg), {}, explore=False)
    robot, lead, f = agent.robot, agent.lead, agent.window / agent.robot.dt  # as the agent reads them
    out: dict[str, list] = {"phase": [], **{p: [] for p in PREDICTORS}}
    files = sorted(Path(run, "trials").glob("trial_*.npz"))
    for path in files[len(files) // 2:] if from_half else files:
        log = np.load(path)
        frames, pred, phase, support = log["log_frame"], log["log_pred_x_mean"], log["log_phase"], log["log_support"]
        for t in range(len(frames) - 1):
            if not np.all(np.isfinite(pred[t])):  # not a planned step
                continue
            a, b, leg = frame_from_vector(frames[t]), frame_from_vector(frames[t + 1]), int(support[t])
            true = agent.state_vector(measure(interpolate(a, b, f), leg, robot))
            out["model"].append(pred[t] - true)
            out["constant_rates"].append(agent.state_vector(measure(extrapolate(a, lead), leg, robot)) - true)
            out["latest_frame"].append(agent.state_vector(measure(a, leg, robot)) - true)
            out["phase"].append("DS" if int(phase[t]) == 0 else "SS")
    return agent.layout.names(), {k: np.array(v) for k, v in out.items()}


def paper_config(cfg):
    """The run's config with every option beyond the paper off (the state formulation kept)."""
    from eed.learning.config import LearnConfig

    keep = {"state", "command_latency", "seed", "terrain"}
    return dataclasses.replace(LearnConfig(), **{k: getattr(cfg, k) for k in keep})


def summary(names: list[str], errors: dict) -> list[dict]:
    """One row per phase: steps and the RMS error of each predictor per state entry."""
    rows = []
    for ph in ("DS", "SS"):
        m = errors["phase"] == ph
        if not m.any():
            continue
        rows.append({"phase": ph, "steps": int(m.sum()),
                     **{p: {n: round(float(v), 4) for n, v in zip(names, np.sqrt(np.mean(errors[p][m] ** 2, axis=0)))}
                        for p in PREDICTORS}})
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", help="run directories (eed learn --out DIR) of one state formulation")
    p.add_argument("--all-trials", action="store_true", help="count every trial, not the later half")
    args = p.parse_args(argv)
    names, acc = None, {}
    for run in args.runs:
        try:
            n, e = run_errors(run, from_half=not args.all_trials)
        except (ValueError, FileNotFoundError) as exc:
            print(f"ahead_error: {exc}", file=sys.stderr)
            return 2
        if names is not None and n != names:
            raise SystemExit(f"{run}: another state formulation than the runs before it")
        names = n
        for k, v in e.items():
            acc.setdefault(k, []).append(v)
    errors = {k: np.concatenate(v) for k, v in acc.items()}
    for row in summary(names, errors):
        print(json.dumps(row))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
