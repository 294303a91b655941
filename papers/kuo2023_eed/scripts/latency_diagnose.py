"""Evaluate a run's saved models under a command latency with the planner changed, to see where the
plan goes wrong (results.md, "Latency: the paper's control loop").

Each evaluation walks ``--trials`` starts (seeds 10000.. of the run's config, as ``eed evaluate``)
with the box half-width delta scaled by ``--delta-scale`` (0: the plan is clipped to u*) and the
plan in ``--plan-phases`` (both, ds or ss; u* in the other phase). Two evaluations run at a time::

    python papers/kuo2023_eed/scripts/latency_diagnose.py RUN_DIR [RUN_DIR ...] --latency 15 \
        --predict constant-rate --delta-scale 1,0.5,0.25,0 --plan-phases both,ds,ss --trials 5
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from multiprocessing import Pool


def evaluate(job) -> dict:
    run, scale, phases, latency, predict, trials = job
    from eed.learning.agent import WalkingAgent
    from eed.learning.ahead import planner_options
    from eed.learning.mbrl import F_CONTROL, load_models, make_env
    from eed.learning.rundir import RunDir
    from eed.learning.starts import reset_kwargs, trial_seed
    from eed.learning.trial import run_trial
    from eed.options import controls
    from eed.params import PlannerParams
    from eed.planner import fast

    fast.warm_up()
    rd = RunDir(run)
    cfg = dataclasses.replace(rd.config(), command_latency=latency, predict=predict, plan_phases=phases)
    source = controls(cfg)
    agent = WalkingAgent(cfg, load_models(rd, source), delta=PlannerParams().delta_sim * scale,
                         pmpc_options=planner_options(False), explore=False, controls=source)
    env, out = make_env(cfg), []
    for i in range(trials):
        seed = trial_seed(cfg, 10_000 + i)
        r = run_trial(env, agent, trial=10_000 + i, seed=seed, target_distance=cfg.target_distance,
                      max_steps=round(cfg.max_trial_s * F_CONTROL), reset_kwargs=reset_kwargs(cfg, seed))
        out.append(round(r.distance_m, 2))
    return {"run": run, "delta_scale": scale, "plan_phases": phases, "latency_ms": latency,
            "predict": predict, "distances_m": out, "walks": sum(d >= cfg.target_distance for d in out)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+")
    p.add_argument("--latency", type=float, required=True)
    p.add_argument("--predict", default="constant-rate", choices=("none", "constant-rate"))
    p.add_argument("--delta-scale", default="1")
    p.add_argument("--plan-phases", default="both")
    p.add_argument("--trials", type=int, default=5)
    a = p.parse_args()
    jobs = [(r, float(s), ph, a.latency, a.predict, a.trials) for r in a.runs
            for s in a.delta_scale.split(",") for ph in a.plan_phases.split(",")]
    with Pool(2) as pool:
        for row in pool.imap_unordered(evaluate, jobs):
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
