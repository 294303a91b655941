"""The MBRL loop of Fig. 4 (Sec. III-D): trials until the target sample duration, the DS and SS
models retrained after every trial on all samples so far, learning from scratch.

``Learner(config, out).run()`` does, until ``samples >= config.samples_s``:

1. run a trial (:func:`eed.learning.trial.run_trial`) with the current models (none before the
   first trial: the agent explores inside the state-aware box);
2. save its samples and log (``RunDir.save_trial``), so nothing is lost on a crash;
3. refit the DS and SS models (:class:`eed.model.transition.TransitionModel`, hyperparameters by
   marginal likelihood) on all samples so far, and save them;

then an evaluation trial with the final models and no learning (:func:`evaluate_models`).
``resume=True`` reloads the samples and continues; a trial that a crash interrupted is kept (its
samples were flushed every 5 s).
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from typing import Callable

from eed.learning.agent import WalkingAgent
from eed.learning.ahead import planner_options
from eed.learning.config import LearnConfig
from eed.learning.controls import ControlSource
from eed.learning.dataset import Dataset
from eed.learning.rundir import RunDir
from eed.learning.starts import reset_kwargs, trial_seed
from eed.learning.trial import TrialResult, log_arrays, run_trial
from eed.model.transition import TransitionModel
from eed.params import PlannerParams, RobotParams

MIN_SAMPLES_TO_FIT = 10
"""A phase model is fitted once its buffer holds this many samples (LGM-FF needs >= 2)."""

F_CONTROL = RobotParams().f_control
"""Control steps (samples) per second: 40 Hz (Sec. IV-A1); ``RobotParams.dt`` is its period."""


def make_env(config: LearnConfig):
    """The MuJoCo replica for a config (terrain, spring damping, command latency)."""
    from eed.sim.env import WalkerEnv
    from eed.sim.robot import ReplicaParams
    from eed.sim.terrain import TerrainParams

    replica = ReplicaParams(command_latency=config.command_latency)
    if config.spring_damping is not None:
        replica = dataclasses.replace(replica, spring_damping=config.spring_damping)
    h_max = {"flat": 0.0, "rough10": 0.010, "rough15": 0.015}[config.terrain]
    return WalkerEnv(replica=replica, terrain=TerrainParams(h_max=h_max))


def agent_for(config: LearnConfig, env, models: dict | None = None, *, controls: ControlSource | None = None,
              explore: bool = True) -> WalkingAgent:
    """The agent for a run on ``env``: on a robot the box half-width is delta_hw = 0.6 rad/s, in the
    simulation delta_sim = 1.2 rad/s (Sec. IV-C4), and the plan has a wall-clock deadline (L9)."""
    hw = bool(getattr(env, "is_hardware", False))
    planner = PlannerParams()
    return WalkingAgent(config, models, delta=planner.delta_hw if hw else planner.delta_sim,
                        pmpc_options=planner_options(hw), explore=explore, controls=controls)


def fit_models(dataset: Dataset, config: LearnConfig, controls: ControlSource | None = None,
               run: RunDir | None = None, cache: dict | None = None) -> dict:
    """DS and SS models on every sample so far (Sec. III-D: "updated using samples collected from
    all previous trials"), and the control source's own models from the saved trials of ``run``;
    none for "No pMPC", which never plans."""
    models = controls.fit_own(run, config, {} if cache is None else cache) if controls and run else {}
    if config.control_space == "none":  # "No pMPC" plans nothing: its runs fit no phase model
        return models
    for phase in ("DS", "SS"):
        X, U, Xn = dataset.buffer(phase).arrays()
        if len(X) >= MIN_SAMPLES_TO_FIT:
            models[phase] = TransitionModel(n_frequencies=config.n_frequencies, seed=config.seed).fit(X, U, Xn)
    return models


def load_models(run: RunDir, controls: ControlSource | None = None, trial: int | None = None) -> dict:
    """The saved models of a run (the latest, or those fitted after ``trial``): ``{"DS":
    TransitionModel, "SS": ..., and the control source's own}``; phases without a file are absent
    (the agent uses u* there)."""
    kinds = {"ds": TransitionModel, "ss": TransitionModel, **(controls.model_kinds if controls else {})}
    saved = run.load_models(trial)
    unknown = sorted(set(saved) - set(kinds))
    if unknown:
        raise ValueError(f"{run.path} holds models {unknown} that this run's control source does not use")
    return {key.upper(): kinds[key].from_dict(arrays) for key, arrays in saved.items()}


class Progress:
    """One status line on stderr: samples collected / target, last trial's distance."""

    def __init__(self, target_s: float, enabled: bool = True):
        self.target_s, self.enabled, self.t0 = target_s, enabled, time.perf_counter()

    def update(self, samples_s: float, trials: int, last: TrialResult | None) -> None:
        if not self.enabled:
            return
        frac = min(samples_s / self.target_s, 1.0)
        bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
        tail = f" | last {last.distance_m:5.1f} m ({last.reason})" if last else ""
        sys.stderr.write(f"\r[{bar}] {samples_s:6.1f}/{self.target_s:.0f} s samples | trial {trials}"
                         f"{tail} | {time.perf_counter() - self.t0:5.0f} s wall ")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


class Learner:
    """Runs the loop of Fig. 4 for one config into one run directory. ``controls``: the run's
    control source (:func:`eed.options.controls` for a config with options; the paper's if None)."""

    def __init__(self, config: LearnConfig, out: RunDir, *, env=None, progress: bool = True,
                 on_step: Callable[[dict], None] | None = None, resume: bool = False,
                 controls: ControlSource | None = None):
        self.config, self.out = config, out
        if resume:
            saved = out.config()
            if saved != config:
                raise ValueError(f"--resume: {out.path} was run with a different config:\n{saved}")
            out.adopt_partial()
        else:
            out.create(config)
        self.env = env if env is not None else make_env(config)
        from eed.planner import fast
        fast.warm_up()  # compile (or load from numba's cache) the planner kernels before trial 0
        self.agent = agent_for(config, self.env, controls=controls)
        self.agent.dataset = out.load_dataset(self.agent.layout.dim(), self.agent.dataset.in_flight)
        self.trials = out.metrics()
        self.progress = Progress(config.samples_s, progress)
        self._on_step = on_step
        self._cache: dict = {}  # what the control source's own models keep of each saved trial
        if len(self.agent.dataset):
            self._refit()

    @property
    def samples_s(self) -> float:
        return len(self.agent.dataset) / F_CONTROL

    def on_step(self, record: dict) -> None:
        """Forward a step record (with the run's samples so far) to the caller's hook (the viewer)."""
        if self._on_step is not None:
            self._on_step({**record, "samples_s": self.samples_s})

    def _refit(self) -> dict:
        models = fit_models(self.agent.dataset, self.config, self.agent.controls, self.out, self._cache)
        self.agent.set_models(models)
        return models

    def run_one(self) -> TrialResult:
        index = len(self.out.trial_files())
        starts = self.agent.dataset.ends()

        def arrays(log, ends=None) -> dict:
            part = self.agent.dataset.part(starts, ends)
            return {**part.ds.to_arrays("ds"), **part.ss.to_arrays("ss"), **log_arrays(log)}

        remaining = math.ceil((self.config.samples_s - self.samples_s) * F_CONTROL) + self.agent.unpaired_steps
        seed = trial_seed(self.config, index)
        result = run_trial(self.env, self.agent, trial=index, seed=seed,
                           target_distance=self.config.target_distance,
                           max_steps=max(1, min(round(self.config.max_trial_s * F_CONTROL), remaining)),
                           on_step=self.on_step, reset_kwargs=reset_kwargs(self.config, seed),
                           on_flush=lambda log, final: self._flush(arrays, log, final))
        if result.reason == "timeout" and result.steps == remaining:
            result.reason = "budget"  # the sample budget ended the trial (interpretation L6)
        if result.reason == "budget" and self.agent.dataset.ends() == starts:
            raise RuntimeError(f"trial {index} was cut by the sample budget after {result.steps} steps and "
                               "added no sample: the budget would never be reached")
        self.out.save_trial(index, arrays(result.log), result.metrics())
        self.trials.append({"trial": index, **result.metrics()})
        t0 = time.perf_counter()
        models = self._refit()
        self.out.save_models({key.lower(): m.to_dict() for key, m in models.items()}, trial=index)
        self.trials[-1]["fit_s"] = round(time.perf_counter() - t0, 3)
        return result

    def _flush(self, arrays, log: dict, final: bool) -> None:
        """Crash safety during a trial: note the log's and the buffers' lengths now (cheap: the
        lists only grow), build and write partial.npz in the run directory's background writer.
        ``final`` (Ctrl-C or a crash): write it now, after any background write."""
        lengths = {k: len(v) for k, v in log.items()}
        ends = self.agent.dataset.ends()

        def build() -> dict:
            return arrays({k: log[k][:n] for k, n in lengths.items()}, ends)

        if final:
            self.out.wait_writes()
            self.out.save_partial(build())
        else:
            self.out.save_partial_async(build)

    def run(self) -> dict:
        t0 = time.perf_counter()
        last = None
        self.progress.update(self.samples_s, len(self.trials), last)
        try:
            while self.samples_s < self.config.samples_s:
                last = self.run_one()
                self.progress.update(self.samples_s, len(self.trials), last)
        finally:
            self.progress.close()
            self.agent.close()  # its plan thread, if a robot asked for one
        evaluation = self.evaluate()
        summary = {"samples_s": self.samples_s, "wall_s": round(time.perf_counter() - t0, 2),
                   "trials": [{k: t.get(k) for k in ("samples_s", "distance_m", "success", "reason")}
                              for t in self.trials],
                   "evaluation": evaluation}
        (self.out.path / "summary.json").write_text(json.dumps(summary, indent=1))  # marks it finished
        return summary

    def evaluate(self, n: int = 1, seed_offset: int = 10_000) -> dict:
        """Fresh trials with the final models and no learning (samples are not kept)."""
        return evaluate_models(self.config, self.agent.models, self.env, n=n, seed_offset=seed_offset,
                               on_step=self.on_step, controls=self.agent.controls)


def evaluate_models(config: LearnConfig, models: dict, env, n: int = 1, seed_offset: int = 10_000,
                    on_step=None, controls: ControlSource | None = None) -> dict:
    """Run ``n`` evaluation trials; returns the first's outcome plus the success rate over ``n``."""
    agent = agent_for(config, env, models, controls=controls, explore=False)
    results = []
    try:
        for i in range(n):
            seed = trial_seed(config, seed_offset + i)
            results.append(run_trial(env, agent, trial=seed_offset + i, seed=seed,
                                     target_distance=config.target_distance,
                                     max_steps=round(config.max_trial_s * F_CONTROL), on_step=on_step,
                                     reset_kwargs=reset_kwargs(config, seed)))
    finally:
        agent.close()
    first = results[0]
    out = {"success": first.success, "distance_m": round(first.distance_m, 4), "reason": first.reason}
    if n > 1:
        out["success_rate"] = sum(r.success for r in results) / n
        out["distances_m"] = [round(r.distance_m, 3) for r in results]
    return out
