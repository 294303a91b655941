"""How much could a perfect model help? A planner that uses the replica itself as its model.

Learning adds value only if planning *with a good model* beats the theoretical controls u*. Before
blaming the learned models or the planner, this measures that:
an **oracle** that, at every DS step of a u*-driven ("No pMPC") trial, tries ``K`` kicks spread over
the state-aware box of Eq. (29) (``[u* - delta, u* + delta]``, the box the learned planner searches)
and applies the one whose *simulated* outcome minimises the Eq. (21) loss summed over the next H
steps, ``sum_k -exp(-|E* - 1^T E_k|)``. Each candidate is simulated on a copy of the MuJoCo state
(``mj_getState`` / ``mj_setState``, as :mod:`eed.studies.sensitivity`), with u* in the steps after
the first and the energies measured with the start's support leg, as the learned DS model predicts
them. With ``--phases ss`` or ``both`` the swing controls are chosen the same way from a K x K grid
over the box of Eq. (30), by the Eq. (23) loss with this step's references (deviation G5). It has no
model error, no ahead delay and no noise: an estimate of what planning with Eq. (21) / (23) inside
the state-aware boxes can do here with a perfect model (only the applied first control is searched,
on a grid; the later steps follow u*), not a method.

``python -m eed.studies.oracle --terrain rough15 --seeds 10`` walks the evaluation starts of
``eed reproduce value`` (trials 10 000-10 002 of seeds 0..N-1) twice, with u* and with the oracle, and
prints the paired success counts (JSON with ``--json``).
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import dataclasses
import json
import multiprocessing
import sys

import numpy as np

from eed.gait import controller
from eed.gait.problem import step_problem
from eed.gait.losses import evaluate
from eed.gait.phases import DS, SS
from eed.gait.reference import ds_reference
from eed.learning.mbrl import F_CONTROL
from eed.learning.agent import WalkingAgent
from eed.learning.config import TERRAINS, LearnConfig
from eed.learning.controls import TheoreticalControls
from eed.studies.sensitivity import restore_state, snapshot_state
from eed.params import PlannerParams
from eed.states import measure


def rollout_loss(env, agent: WalkingAgent, frame, u, H: int, step_loss,
                 follow_support: bool = False) -> float:
    """``sum_k step_loss(k, x_k)`` over H simulated steps after applying control ``u`` now (the
    theoretical controls afterwards, from a copy of the agent), with the states ``x_k`` measured with
    the start's support leg (as the learned model predicts them) or, with ``follow_support``, with the
    support leg of the phase each simulated step is in (for horizons that run past a phase switch);
    the replica is restored."""
    gp = agent.acted.step.gait_phase  # the phase this command is for (the tracker's unless predicted)
    snap = snapshot_state(env)
    ghost = copy.deepcopy(agent)
    ghost.on_command = None
    total = 0.0
    try:
        command = controller.control(frame, gp, np.atleast_1d(u), robot=agent.robot, gait=agent.gait)
        for k in range(H):
            nxt = env.step(command)
            if k + 1 < H or follow_support:
                ghost.observe(nxt)
                command = ghost.act(nxt)
            leg = ghost.tracker.state.support if follow_support else gp.support
            total += float(step_loss(k, agent.state_vector(measure(nxt, leg, agent.robot))))
    finally:
        restore_state(env, snap)
    return total


def ds_rollout_loss(env, agent: WalkingAgent, frame, u: float, H: int, E_star: float,
                    follow_support: bool = False) -> float:
    """Eq. (21) summed over H simulated steps after applying kick ``u`` now (u* afterwards)."""
    idx = [agent.layout.index(n) for n in ("E_g", "E_R", "E_T", "E_S")]
    return rollout_loss(env, agent, frame, [u], H,
                        lambda k, x: -np.exp(-abs(E_star - float(np.sum(x[idx])))), follow_support)


class AgentWrapper:
    """An agent that wraps a :class:`WalkingAgent` (``self.inner``) and replaces its ``act``: every
    other attribute (``begin_trial``, ``observe``, ``distance``, ``on_command`` ...) reads and writes
    the inner agent's, so :func:`eed.learning.trial.run_trial` drives it like the agent itself.
    Subclasses list their own attributes in ``_OWN``."""

    _OWN: tuple[str, ...] = ("inner",)

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def __setattr__(self, name, value):
        if name in self._OWN:
            object.__setattr__(self, name, value)
        else:
            setattr(self.inner, name, value)


class OracleAgent(AgentWrapper):
    """A "No pMPC" agent whose DS kicks (and, with ``phases`` holding SS, swing controls) are chosen
    by simulating candidates on the replica (see the module docstring)."""

    def __init__(self, config: LearnConfig, env, candidates: int = 7, H: int = 3,
                 phases: tuple[str, ...] = (DS,), follow_support: bool = False):
        self.inner = WalkingAgent(dataclasses.replace(config, control_space="none"), {}, explore=False,
                     controls=TheoreticalControls())
        self.env, self.candidates, self.H, self.phases = env, candidates, H, tuple(phases)
        self.follow_support = follow_support
        self.chosen_offsets: list[float] = []

    _OWN = ("inner", "env", "candidates", "H", "phases", "follow_support", "chosen_offsets")

    def act(self, frame) -> np.ndarray:
        ag = self.inner
        command = ag.act(frame)
        gp = ag.acted.step.gait_phase  # the phase the command was computed for (L23, L24 may predict it)
        if gp.phase not in self.phases:
            return command
        s = ag.acted.step
        problem = step_problem(gp.phase, s.x, ag.layout, s.rate, H=self.H, mode="state-aware", delta=ag.delta,
                               robot=ag.robot, gait=s.gait, planner=ag.planner_params, phi_sup_act=s.phi_sup_act)
        lo, hi = problem.box.lo[0], problem.box.hi[0]
        u_star = np.asarray(ag.acted.command.u, dtype=float)
        axes = [np.unique(np.r_[np.linspace(lo[i], hi[i], self.candidates), np.clip(u_star[i], lo[i], hi[i])])
                for i in range(lo.size)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, lo.size)
        if gp.phase == DS:
            E_star = ds_reference(ag.robot, ag.gait).E_star
            losses = [ds_rollout_loss(self.env, ag, frame, float(u[0]), self.H, E_star, self.follow_support)
                      for u in grid]
        else:  # Eq. (23) with the references of this step's problem (deviation G5)
            loss = problem.loss
            losses = [rollout_loss(self.env, ag, frame, u, self.H,
                                   lambda k, xk: float(evaluate(loss, xk)[k]), self.follow_support)
                      for u in grid]
        best = grid[int(np.argmin(losses))]
        self.chosen_offsets.append(float(np.max(np.abs(best - u_star))))
        # the transition records the oracle's control, as it was commanded
        ag.acted = dataclasses.replace(ag.acted, command=controller.command(frame, gp, best, robot=ag.robot,
                                                                            gait=ag.gait))
        return ag.acted.command.actuators


OracleDSAgent = OracleAgent
"""The DS-only oracle (``phases=("DS",)``, the default)."""


def walk(config: LearnConfig, env, trial: int, oracle: bool, candidates: int = 7,
         phases: tuple[str, ...] = (DS,), H: int = 3, follow_support: bool = False) -> dict:
    """One evaluation walk from the start of ``trial`` with u* or with the oracle."""
    from eed.learning.starts import reset_kwargs, trial_seed
    from eed.learning.trial import run_trial

    agent = (OracleAgent(config, env, candidates, H=H, phases=phases, follow_support=follow_support)
             if oracle else
             WalkingAgent(dataclasses.replace(config, control_space="none"), {}, explore=False,
                     controls=TheoreticalControls()))
    seed = trial_seed(config, trial)
    r = run_trial(env, agent, trial=trial, seed=seed, target_distance=config.target_distance,
                  max_steps=int(config.max_trial_s * F_CONTROL), reset_kwargs=reset_kwargs(config, seed))
    out = {"success": r.success, "distance_m": round(r.distance_m, 3), "reason": r.reason}
    if oracle and agent.chosen_offsets:
        off = np.asarray(agent.chosen_offsets)
        out["offset_median"] = round(float(np.median(off)), 3)
        out["offset_at_bound"] = round(float(np.mean(off > 0.99 * PlannerParams().delta_sim)), 3)
    return out


def _walk_pair(job) -> dict:
    """One start walked by u* and by the oracle (a worker's job)."""
    from eed.learning.mbrl import make_env

    args, target, seed, trial = job
    cfg = LearnConfig(terrain=args.terrain, spring_damping=args.spring_damping, speed=args.speed,
                      seed=seed, target_distance=target, command_latency=args.latency,
                      predict=args.predict, predict_switch=args.predict_switch)
    env = make_env(cfg)
    phases = {"ds": (DS,), "ss": (SS,), "both": (DS, SS)}[args.phases]
    return {"seed": seed, "trial": trial, "u_star": walk(cfg, env, trial, False),
            "oracle": walk(cfg, env, trial, True, args.candidates, phases, args.horizon, args.follow_support)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m eed.studies.oracle", description=__doc__.split("\n")[0])
    p.add_argument("--terrain", choices=TERRAINS, default="rough15")
    p.add_argument("--spring-damping", type=float, default=None)
    p.add_argument("--speed", default="0.4")
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--starts", type=int, default=3, help="evaluation starts per seed (trials 10000...)")
    p.add_argument("--candidates", type=int, default=7,
                   help="values tried per control dimension (DS: K kicks; SS: a K x K grid)")
    p.add_argument("--horizon", type=int, default=3,
                   help="steps each candidate is simulated and scored (default H = 3, Sec. III-D)")
    p.add_argument("--follow-support", action="store_true",
                   help="measure each simulated step with its own phase's support leg (for long horizons)")
    p.add_argument("--phases", choices=("ds", "ss", "both"), default="ds",
                   help="where the oracle plans (default ds; u* elsewhere)")
    p.add_argument("--target-distance", type=float, default=None,
                   help="m (default: 10 on rough terrain, 20 on flat, as eed reproduce value)")
    p.add_argument("--latency", type=float, default=0.0,
                   help="command latency d in ms (ReplicaParams.command_latency; the agent is timing-aware)")
    p.add_argument("--predict", choices=("none", "constant-rate"), default="none",
                   help="u*, the holds and the box from the frame extrapolated by the latency (L19)")
    p.add_argument("--predict-switch", choices=("none", "constant-rate", "ds-duration"), default="none",
                   help="the phase each command is computed for, by a hand rule: at constant rates (L23) or "
                        "lift-off from the second DS step on (L25)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--first-seed", type=int, default=0, help="walk seeds FIRST_SEED..SEEDS-1 (to split a batch)")
    p.add_argument("--workers", type=int, default=1, help="walks in parallel (processes)")
    args = p.parse_args(argv)
    if not 0 <= args.first_seed < args.seeds or args.workers < 1:
        p.error("need 0 <= --first-seed < --seeds and --workers >= 1")
    target = args.target_distance or (20.0 if args.terrain == "flat" else 10.0)
    jobs = [(args, target, seed, 10_000 + i) for seed in range(args.first_seed, args.seeds) for i in range(args.starts)]
    rows = []
    with multiprocessing.Pool(args.workers) if args.workers > 1 else contextlib.nullcontext() as pool:
        for row in (pool.imap(_walk_pair, jobs) if pool else map(_walk_pair, jobs)):
            rows.append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)  # progress (stdout holds the result)
    summary = {"walks": len(rows), "u_star_success": sum(r["u_star"]["success"] for r in rows),
               "oracle_success": sum(r["oracle"]["success"] for r in rows),
               "terrain": args.terrain, "spring_damping": args.spring_damping, "speed": args.speed,
               "candidates": args.candidates, "phases": args.phases, "horizon": args.horizon, "follow_support": args.follow_support,
               "target_distance_m": target, "latency_ms": args.latency, "predict": args.predict,
               "predict_switch": args.predict_switch, "seeds": [args.first_seed, args.seeds]}
    print(json.dumps({"summary": summary, "walks": rows} if args.json else summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
