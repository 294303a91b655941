"""Does the planner's gradient point where the replica's does? ``dL/du_1`` of Eq. (2) over H steps.

:mod:`eed.studies.sensitivity` scores a model's one-step answer to a control. The pMPC of Eq. (2)
follows something longer: the gradient of the H-step loss with respect to its controls, through the
model's moment-matched rollout. A model can answer one step right and still send the planner the
wrong way over H steps, when its couplings (torso, support leg, energies) compound. This measures
that gradient directly, for the first control (the one that is applied), in SS with the Eq. (23)
loss:

* truth: the replica is copied at a state of a u*-driven ("No pMPC"; with a latency u* + predictor,
  L19, which walks) trial and stepped H control
  periods with the trial's own controls ``u_1..u_H`` (task-space, as the plan fixes them), ``u_1``
  moved by ``+-eps``; the Eq. (23) loss of the problem posed from the model's start state (references
  forecast from it, deviation G5, as the agent poses its plan's) is summed over the H states, and the central difference is ``dL/du_1``;
* model: ``grad[0]`` of :meth:`eed.planner.pmpc.PMPC.objective` (the planner's own value and
  adjoint gradient) from the same start, with the same controls and loss, and the model's predicted
  means for the per-step answers.

With a command latency the states are those of the run's samples, as in
:mod:`eed.studies.sensitivity`: L18's window (``x(t + k + d)``, linear between frames, the step after
the last holding its command) or, with the command in flight as an input (L21), the frames.

Only SS steps that stay in SS on one support leg for H + 1 steps are probed (the model of a phase
does not cross the switch). On flat ground SS lasts 10-12 steps, so over H = 8 these are its first
1-3 steps; later in SS an 8-step plan runs past the touchdown, where the SS model extrapolates. ``eed diagnose RUN --plan-gradient [--horizon H]``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from eed.gait import controller
from eed.gait.losses import evaluate
from eed.gait.phases import SS
from eed.gait.problem import step_problem
from eed.learning.timing import interpolate
from eed.planner.pmpc import PMPC, PMPCOptions
from eed.states import measure
from eed.studies.sensitivity import EVAL_TRIAL, CONTROL_NAMES, restore_state, snapshot_state, summarise, model_start

WATCHED = ("phi_swg", "psi_swg", "theta_T")
"""The state entries Eq. (23) reads (psi^w_swg = psi_swg + theta_T), whose answers are reported."""


@dataclasses.dataclass(frozen=True)
class PlanGradientOptions:
    H: int = 8
    """horizon of the loss (steps)"""
    steps: int = 1200
    """control steps of the u* trajectory (30 s at 40 Hz)"""
    every: int = 2
    """probe every this many of the SS steps that stay in SS for H + 1 steps"""
    eps: float = 0.05
    """control perturbation of the replica, rad/s"""

    def __post_init__(self):
        if self.H < 1 or self.steps < 1 or self.every < 1 or not self.eps > 0:
            raise ValueError(f"H, steps and every must be >= 1 and eps > 0, got {self}")


def _states(agent, frames, support, f: float) -> np.ndarray:
    """(H, D) states after each of the H controls: the frames, or f of the way to the next one."""
    if f:
        frames = [interpolate(a, b, f) for a, b in zip(frames[:-1], frames[1:])]
    return np.array([agent.state_vector(measure(fr, support, agent.robot)) for fr in frames])


def replica_rollout(env, agent, gp, U_seq, f: float) -> np.ndarray:
    """(H, D) states the replica reaches from its current state under the task-space controls
    ``U_seq`` (H, U), each turned into a command from the latest frame (with ``f`` > 0 one step more,
    holding the last command, for the last window's end); the replica is restored."""
    snap = snapshot_state(env)
    try:
        frame, frames = env.frame, []
        for u in list(U_seq) + ([U_seq[-1]] if f else []):
            frame = env.step(controller.control(frame, gp, u, robot=agent.robot, gait=agent.gait))
            frames.append(frame)
    finally:
        restore_state(env, snap)
    return _states(agent, frames, gp.support, f)


def trajectory(config, options: PlanGradientOptions):
    """The u*-driven trial: (env, agent) factory and, per step, (phase, support, u). :func:`probe`
    walks the same trial again (it is deterministic and every probe restores the replica), knowing
    from this record which steps stay in SS for H + 1 steps and the controls that follow them."""
    from eed.learning.agent import WalkingAgent
    from eed.learning.controls import TheoreticalControls
    from eed.learning.mbrl import make_env
    from eed.learning.starts import reset_kwargs, trial_seed

    cfg = dataclasses.replace(config, control_space="none")
    if cfg.command_latency > 0 and cfg.predict == "none":
        # u* from the latest frame falls within a few steps at d >= 10 ms (No pMPC): the trajectory is
        # walked by u* + predictor (L19) instead; the states probed are the model's own (x(t + d)).
        cfg = dataclasses.replace(cfg, predict="constant-rate")

    def start():
        env = make_env(cfg)
        agent = WalkingAgent(cfg, {}, explore=False, controls=TheoreticalControls())
        seed = trial_seed(cfg, EVAL_TRIAL)
        frame = env.reset(seed=seed, **reset_kwargs(cfg, seed))
        agent.begin_trial(frame, EVAL_TRIAL)
        return env, agent, frame

    env, agent, frame = start()
    record = []
    for _ in range(options.steps):
        command = agent.act(frame)
        s = agent.acted.step
        record.append((s.phase, s.support, agent.acted.command.u.copy()))
        frame = env.step(command)
        agent.observe(frame)
        if env.termination(frame) is not None:
            break
    return start, record


def probe(config, model, options: PlanGradientOptions = PlanGradientOptions()) -> dict:
    """``{"dL": (truth (n, U), model (n, U)), "dx": (truth (n, H, D, U), model (n, H, D, U))}``
    at the probed SS states of the u*-driven trial."""
    start, record = trajectory(config, options)
    H = options.H
    env, agent, frame = start()
    planner = PMPC(model, PMPCOptions(H=H)).prepare()
    out = {"dL": ([], []), "dx": ([], [])}
    ss_count = 0
    for t in range(len(record) - H - 1):
        command = agent.act(frame)
        s = agent.acted.step
        stays = all(ph == SS and sup == s.support for ph, sup, _ in record[t:t + H + 1])
        ss_count += stays
        if stays and ss_count % options.every == 1 % options.every:
            U_seq = np.array([r[2] for r in record[t:t + H]])
            x0, in_flight, f = model_start(env, agent, frame, command, U_seq.shape[1])
            # the loss as the agent poses it: its references forecast from the plan's start state
            loss = step_problem(SS, x0, agent.layout, s.rate, H=H, mode="state-aware", delta=agent.delta,
                                robot=agent.robot, gait=s.gait, planner=agent.planner_params).loss
            D, U = x0.size, U_seq.shape[1]
            tL, tX = np.zeros(U), np.zeros((H, D, U))
            mX = np.zeros((H, D, U))
            for j in range(U):
                xs, ms = [], []
                for sign in (1.0, -1.0):
                    Up = U_seq.copy()
                    Up[0, j] += sign * options.eps
                    xs.append(replica_rollout(env, agent, s.gait_phase, Up, f))
                    ms.append(planner.objective(x0, np.zeros((D, D)), Up, loss, in_flight)[2][1:])
                tL[j] = (_loss(loss, xs[0]) - _loss(loss, xs[1])) / (2 * options.eps)
                tX[..., j] = (xs[0] - xs[1]) / (2 * options.eps)
                mX[..., j] = (ms[0] - ms[1]) / (2 * options.eps)
            mL = planner.objective(x0, np.zeros((D, D)), U_seq, loss, in_flight)[1][0]
            out["dL"][0].append(tL)
            out["dL"][1].append(mL)
            out["dx"][0].append(tX)
            out["dx"][1].append(mX)
        frame = env.step(command)
        agent.observe(frame)
        if env.termination(frame) is not None:
            break
    return {k: (np.array(a), np.array(b)) for k, (a, b) in out.items()}


def _loss(loss, X) -> float:
    """Eq. (23) summed over the H point states ``X`` (H, D), step k scored by its own term."""
    return float(np.sum(evaluate(loss, X)))


def report(pairs: dict, names: list[str]) -> dict:
    """``{"dL": rows, "descent": share, "dx": {k: rows}}``: the gradient's rows (as
    :func:`eed.studies.sensitivity.summarise`), the share of states where the model's gradient is a
    descent direction of the replica's loss (``dL_true . dL_model > 0``), and per step k the answers
    of :data:`WATCHED` to ``u_1``."""
    (tL, mL), (tX, mX) = pairs["dL"], pairs["dx"]
    if tL.size == 0:
        raise ValueError("no SS stretch of H + 1 steps on one support leg was reached")
    controls = CONTROL_NAMES[SS]
    idx = [names.index(n) for n in WATCHED]
    return {"states": int(tL.shape[0]), "H": int(tX.shape[1]),
            "dL": summarise(tL[:, None, :], mL[:, None, :], ["L"], controls),
            "descent": float(np.mean(np.sum(tL * mL, axis=1) > 0)),
            "dx": {k + 1: summarise(tX[:, k][:, idx], mX[:, k][:, idx], list(WATCHED), controls)
                   for k in range(tX.shape[1])}}


def plan_gradient(run_dir, options: PlanGradientOptions = PlanGradientOptions()) -> dict:
    """The report of a saved run's final SS model."""
    from eed.learning.mbrl import load_models
    from eed.learning.rundir import RunDir
    from eed.options import controls
    from eed.states import STATE_FORMULATIONS

    rd = RunDir(run_dir)
    config = rd.config()
    models = load_models(rd, controls(config))
    if SS not in models:
        raise FileNotFoundError(f"{run_dir}: no saved SS model")
    pairs = probe(config, models[SS], options)
    return report(pairs, STATE_FORMULATIONS[config.state].names())


def format_report(rep: dict) -> str:
    def row(r):
        return (f"  {r['dim']:8s} {r['control']:12s} {r['true_median']:+9.4f} {r['model_median']:+9.4f} "
                f"{r['rel_error']:8.2f} {r['sign_agreement']:6.2f}")

    lines = [f"dL/du_1 of Eq. (23) over H = {rep['H']} steps: the replica vs the planner's model "
             f"({rep['states']} SS states; medians per rad/s, rel. error, sign agreement)",
             f"  the model's gradient descends the replica's loss in {rep['descent']:.0%} of the states"]
    lines += [row(r) for r in rep["dL"]]
    lines.append("answers of the loss's quantities to u_1, step by step (median truth, model, rel. err, sign)")
    for k, rows in rep["dx"].items():
        lines.append(f" k = {k}")
        lines += [row(r) for r in rows]
    return "\n".join(lines)
