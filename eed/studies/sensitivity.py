"""Control sensitivity of a learned transition model against the simulator's: ``d x_{t+1} / d u_t``.

The planner of Eq. (2) chooses controls through the model's response to them. A model can predict
the next state well on the data (small one-step error, :mod:`eed.studies.diagnose`) and still get
this response wrong: in closed-loop data the control is almost a function of the state
(``u = u*(x) + a small plan or exploration part``), so a flexible model may explain a change by
either, and only its *derivative along u at fixed x* tells them apart. That derivative is what the
planner follows, so it is measured here directly:

* truth: the MuJoCo replica is copied at a state (``mj_getState``), stepped one control period with
  ``u + eps e_j`` and with ``u - eps e_j`` from the same copy, and the two next states in the model's
  state formulation give the central difference ``(x+ - x-) / (2 eps)``;
* model: the central difference of the model's predicted mean (``TransitionModel.predict``) at the
  same ``(x, u)``.

With a command latency d the truth is taken over the sample the model was fitted on:

* the frames (d = 0, and the command in flight as an input, deviation L21): ``x_{t+1}`` from the frame
  ``x_t``; an L21 model is differentiated in its new command's slot, the command in flight held;
* L18's window (the default with d > 0): ``x(t + 1 + d)`` from ``x(t + d)``, both read as the agent
  reads them (linear between frames, :func:`eed.learning.timing.interpolate`), the step after the
  probed one holding the unperturbed control (it starts acting only at ``t + 1 + d``, but frame
  t+2, which the interpolation reads, already feels it).

The states come from a trial driven by the theoretical controls u* (Eq. 26-28, "No pMPC") in the run's
own condition, so they lie on a walking gait. Per state dimension and control, the report gives the
median of each, the median absolute error relative to the median absolute truth, and how often the
model's sign agrees where the truth is not negligible.
"""

from __future__ import annotations

import copy
import dataclasses

import mujoco
import numpy as np

from eed.gait import controller
from eed.gait.phases import DS, SS
from eed.learning.timing import interpolate
from eed.states import measure

EVAL_TRIAL = 20_000
"""Trial index (seed) of the u*-driven trajectory the states are taken from (not a learning trial's)."""


@dataclasses.dataclass(frozen=True)
class SensitivityOptions:
    steps: int = 1200
    """control steps of the u* trajectory (30 s at 40 Hz)"""
    every: int = 5
    """probe every this many steps of a phase"""
    eps: float = 0.05
    """control perturbation, rad/s (central difference of the simulator)"""
    model_eps: float = 1e-3
    """control perturbation of the model's central difference, rad/s"""


def snapshot_state(env):
    m, d = env.model, env.data
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.zeros(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, state, spec)
    # the terrain window's first tile lives in Python: a probe that moves the window must not leave
    # it pointing at tiles the restored mocap bodies no longer show
    return state, copy.deepcopy(env.frame), env._theta.copy(), env.window.k0, copy.deepcopy(env.latency)


def restore_state(env, snap) -> None:
    state, frame, theta, k0, latency = snap
    mujoco.mj_setState(env.model, env.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
    mujoco.mj_forward(env.model, env.data)
    env.frame, env._theta, env.window.k0 = copy.deepcopy(frame), theta.copy(), k0
    env.latency = copy.deepcopy(latency)  # the commands in flight


def simulator_jacobian(env, agent, frame, u, eps: float, window: float = 0.0) -> np.ndarray:
    """``d x_{t+1} / d u`` (D, U) of the replica at its current state by central differences: each
    perturbed step starts from the same copy of the MuJoCo state, which is restored afterwards. With
    ``window`` = f > 0 (L18's samples, f = the window's start as a fraction of the period) the state
    differentiated is the one f of the way from frame t+1 to frame t+2, the step between them holding
    the unperturbed task-space control ``u`` (the partial derivative the planner follows, which holds
    its later controls)."""
    step = agent.acted.step
    gp = step.gait_phase
    snap = snapshot_state(env)
    J = np.zeros((step.x.size, u.size))
    try:
        for j in range(u.size):
            out = []
            for sign in (1.0, -1.0):
                up = u.copy()
                up[j] += sign * eps
                command = controller.control(frame, gp, up, robot=agent.robot, gait=agent.gait)
                nxt = env.step(command)
                if window:  # the next step holds the unperturbed control (it starts acting at t + 1 + d)
                    after = env.step(controller.control(nxt, gp, u, robot=agent.robot, gait=agent.gait))
                    nxt = interpolate(nxt, after, window)
                out.append(agent.state_vector(measure(nxt, step.support, agent.robot)))
                restore_state(env, snap)
            J[:, j] = (out[0] - out[1]) / (2.0 * eps)
    finally:
        restore_state(env, snap)
    return J


def model_jacobian(model, x, u, eps: float, in_flight=None) -> np.ndarray:
    """``d mu_{t+1} / d u`` (D, U) of the model's predicted mean by central differences; with
    ``in_flight`` (L21) the model's input is ``[in_flight, u]`` and only ``u`` is moved."""
    head = np.zeros(0) if in_flight is None else np.asarray(in_flight, dtype=float).ravel()
    J = np.zeros((x.size, u.size))
    for j in range(u.size):
        du = np.zeros(u.size)
        du[j] = eps
        a, _ = model.predict(x[None], np.concatenate([head, u + du])[None])
        b, _ = model.predict(x[None], np.concatenate([head, u - du])[None])
        J[:, j] = (a - b)[0] / (2.0 * eps)
    return J


def window_start(env, agent, frame, command) -> np.ndarray:
    """The state at L18's window start ``x(t + d)``, read between frame t and the frame the
    unperturbed ``command`` leads to (as :meth:`WalkingAgent._observe_late` reads it); the replica is
    restored."""
    snap = snapshot_state(env)
    try:
        at = interpolate(frame, env.step(command), agent.window / agent.robot.dt)
    finally:
        restore_state(env, snap)
    return agent.state_vector(measure(at, agent.acted.step.support, agent.robot))


def model_start(env, agent, frame, command, U: int):
    """``(x, in_flight, f)``: where the run's model starts the sample of the step just acted, the
    command in flight it also takes (L21; else None), and the window's start f as a fraction of the
    period (L18; 0 for samples at the frames)."""
    if agent.in_flight:  # L21: the frames, the command in flight as an input
        x, c = agent.acted.sample_start
        return x, c[:c.size - U], 0.0
    if agent.window:     # L18: the window from x(t + d)
        return window_start(env, agent, frame, command), None, agent.window / agent.robot.dt
    return agent.acted.step.x, None, 0.0


def probe(config, models: dict, options: SensitivityOptions = SensitivityOptions()) -> dict:
    """Pairs ``{phase: (J_true (n, D, U), J_model (n, D, U))}`` along one u*-driven trial."""
    from eed.learning.agent import WalkingAgent
    from eed.learning.controls import TheoreticalControls
    from eed.learning.mbrl import make_env
    from eed.learning.starts import reset_kwargs, trial_seed

    cfg = dataclasses.replace(config, control_space="none")
    env = make_env(cfg)
    agent = WalkingAgent(cfg, {}, explore=False, controls=TheoreticalControls())
    seed = trial_seed(cfg, EVAL_TRIAL)
    frame = env.reset(seed=seed, **reset_kwargs(cfg, seed))
    agent.begin_trial(frame, EVAL_TRIAL)
    pairs: dict[str, list] = {DS: [], SS: []}
    count = {DS: 0, SS: 0}
    for _ in range(options.steps):
        command = agent.act(frame)
        step, u = agent.acted.step, agent.acted.command.u
        ph = step.phase
        if ph in models and count[ph] % options.every == 0:
            x, in_flight, f = model_start(env, agent, frame, command, u.size)
            Jt = simulator_jacobian(env, agent, step.frame, u.copy(), options.eps, window=f)
            Jm = model_jacobian(models[ph], x, u, options.model_eps, in_flight)
            pairs[ph].append((Jt, Jm))
        count[ph] += 1
        frame = env.step(command)
        agent.observe(frame)
        if env.termination(frame) is not None:  # as the simulated trials (interpretation L2)
            break
    return {ph: (np.array([p[0] for p in v]), np.array([p[1] for p in v])) for ph, v in pairs.items() if v}


def summarise(J_true: np.ndarray, J_model: np.ndarray, names: list[str], controls: list[str]) -> list[dict]:
    """Per (dimension, control): medians, relative error and sign agreement (see module docstring)."""
    rows = []
    for d, name in enumerate(names):
        for j, cname in enumerate(controls):
            t, m = J_true[:, d, j], J_model[:, d, j]
            scale = float(np.median(np.abs(t)))
            big = np.abs(t) > 0.25 * scale if scale > 0 else np.zeros(t.size, bool)
            rows.append({"dim": name, "control": cname, "states": int(t.size),
                         "true_median": float(np.median(t)), "model_median": float(np.median(m)),
                         "true_p10": float(np.percentile(t, 10)), "true_p90": float(np.percentile(t, 90)),
                         "model_p10": float(np.percentile(m, 10)), "model_p90": float(np.percentile(m, 90)),
                         "rel_error": float(np.median(np.abs(m - t)) / scale) if scale > 0 else float("nan"),
                         "sign_agreement": float(np.mean(np.sign(m[big]) == np.sign(t[big]))) if big.any()
                         else float("nan")})
    return rows


CONTROL_NAMES = {DS: ["phi_sup_dot"], SS: ["phi_swg_dot", "psi_swg_dot"]}


def control_sensitivity(run_dir, options: SensitivityOptions = SensitivityOptions()) -> dict:
    """The sensitivity report of a saved run's final models: ``{phase: [rows]}``."""
    from eed.learning.mbrl import load_models
    from eed.learning.rundir import RunDir
    from eed.options import controls
    from eed.states import STATE_FORMULATIONS

    rd = RunDir(run_dir)
    config = rd.config()
    models = load_models(rd, controls(config))
    if not models:
        raise FileNotFoundError(f"{run_dir}: no saved models (a 'No pMPC' run learns none)")
    names = STATE_FORMULATIONS[config.state].names()
    pairs = probe(config, models, options)
    return {ph: summarise(Jt, Jm, names, CONTROL_NAMES[ph]) for ph, (Jt, Jm) in pairs.items()}


def format_sensitivity(report: dict) -> str:
    lines = ["Control sensitivity d x_{t+1} / d u: simulator (truth) vs the model, along a u*-driven trial",
             "(median [10 %, 90 %] per rad/s; rel. error = median |model - truth| / median |truth|; "
             "sign = share of states where the model's sign is the truth's)"]
    for ph, rows in report.items():
        lines.append(f"\n{ph} ({rows[0]['states'] if rows else 0} states)")
        lines.append(f"  {'dim':12s} {'control':12s} {'truth':>30s} {'model':>30s} {'rel.err':>8s} {'sign':>6s}")
        for r in rows:
            lines.append(f"  {r['dim']:12s} {r['control']:12s} "
                         f"{r['true_median']:+.4f} [{r['true_p10']:+.4f},{r['true_p90']:+.4f}] "
                         f"{r['model_median']:+.4f} [{r['model_p10']:+.4f},{r['model_p90']:+.4f}] "
                         f"{r['rel_error']:8.2f} {r['sign_agreement']:6.2f}")
    return "\n".join(lines)
