"""The MBRL loop of Fig. 4 (Sec. III-D): trials until the target sample duration, the DS and SS
models retrained after every trial on all samples so far, learning from scratch.

``Learner(config, out).run()`` does, until ``samples >= config.samples_s``:

1. run a trial (:func:`eed.learning.trial.run_trial`) with the current models (none before the
   first trial: the agent explores inside the state-aware box);
2. save its samples and log (``RunDir.save_trial``), so nothing is lost on a crash;
3. refit the DS and SS models (:class:`eed.model.transition.TransitionModel`, hyperparameters by
   marginal likelihood) on all samples so far and save them;

then an evaluation trial with the final models and no learning. ``--resume`` reloads the samples
and continues; a trial that a crash interrupted is kept (its samples were flushed every 5 s).
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from typing import Callable

import numpy as np

from eed.learning.agent import WalkingAgent
from eed.learning.config import LearnConfig
from eed.learning.dataset import Dataset
from eed.learning.rundir import RunDir
from eed.learning.trial import TrialResult, log_arrays, run_trial
from eed.model.transition import TransitionModel
from eed.planner.pmpc import PMPCOptions

MIN_SAMPLES_TO_FIT = 10
"""A phase model is fitted once its buffer holds this many samples (LGM-FF needs >= 2)."""


def make_env(config: LearnConfig):
    """The MuJoCo replica for a config (terrain, spring damping)."""
    from eed.sim.env import WalkerEnv
    from eed.sim.robot import ReplicaParams
    from eed.sim.terrain import TerrainParams

    replica = ReplicaParams()
    if config.spring_damping is not None:
        replica = dataclasses.replace(replica, spring_damping=config.spring_damping)
    h_max = {"flat": 0.0, "rough10": 0.010, "rough15": 0.015}[config.terrain]
    return WalkerEnv(replica=replica, terrain=TerrainParams(h_max=h_max))


def nominal_entry_speed(config: LearnConfig) -> float:
    """Interpretation L1: the forward speed at which the DS stance (rear leg at psi^w = +14 deg,
    phi = 14 deg) holds the target energy, ``sqrt(2 (E* - m g L_stan cos 14 deg) / m)``."""
    from eed import energy
    from eed.params import GaitParams, RobotParams

    r, g = RobotParams(), GaitParams().with_speed(config.speed_at(0.0))
    E_g_stance = float(energy.gravitational_energy(energy.stance_length(r, g) * np.cos(0.5 * g.theta_stride),
                                                   r.m, r.g))
    return float(np.sqrt(max(2.0 * (energy.target_energy(r, g) - E_g_stance) / r.m, 0.0)))


START_SPEED_SPREAD = 0.15
"""Interpretation L1: each trial starts at the nominal DS entry speed times U(1 - 0.15, 1 + 0.15),
drawn from the trial's seed, so that trials (and evaluation batches on flat ground, where the seed
draws no terrain) differ; chosen here before any ablation result, the same for every variant."""


def reset_kwargs(config: LearnConfig, seed: int) -> dict:
    """Start condition of a trial: its initial forward speed (interpretation L1)."""
    if config.initial_speed is not None:
        return {"initial_speed": config.initial_speed}
    rng = np.random.default_rng(seed)
    spread = rng.uniform(1.0 - START_SPEED_SPREAD, 1.0 + START_SPEED_SPREAD)
    return {"initial_speed": nominal_entry_speed(config) * spread}


def lookahead_data(out: RunDir, H: int, target: str = "loss",
                   cache: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Deviation L14: the lookahead samples (:func:`eed.model.lookahead.lookahead_samples`) of every
    saved trial of a run, from the trial logs. ``cache`` (a dict the caller keeps) holds each saved
    trial's samples, so that a refit after every trial reads only the new trial's file."""
    from eed.model.lookahead import lookahead_samples

    cache = {} if cache is None else cache
    Zs, Ys = [], []
    for path in out.trial_files():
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


def fit_models(dataset: Dataset, config: LearnConfig, out: RunDir | None = None,
               look_cache: dict | None = None) -> dict:
    """DS and SS models on every sample so far (Sec. III-D: "updated using samples collected from
    all previous trials"); with ``config.ds_lookahead`` (deviation L14) also the DS lookahead model
    ("LOOK") on the saved trial logs of ``out``."""
    models: dict = {}
    if config.ds_lookahead and out is not None:
        from eed.model.lookahead import LookaheadModel

        Z, Y = lookahead_data(out, config.ds_lookahead, cache=look_cache)
        if len(Z) >= MIN_SAMPLES_TO_FIT:
            models["LOOK"] = LookaheadModel(n_frequencies=config.n_frequencies, seed=config.seed).fit(Z, Y)
    for phase in ("DS", "SS"):
        X, U, Xn = dataset.buffer(phase).arrays()
        if len(X) >= MIN_SAMPLES_TO_FIT:
            options = {}
            if config.fit == "fixed-lengthscales":
                # Deviation: L7 -- option: no lengthscale search (unit lengthscales on normalised inputs)
                options["max_search_iterations"] = 0
            models[phase] = TransitionModel(n_frequencies=config.n_frequencies, seed=config.seed,
                                            **options).fit(X, U, Xn)
    return models


HARDWARE_PLAN_DEADLINE = 0.015
"""s: how long the ahead plan may take on a robot. The plan runs after the step's command has left
and must end before the next frame arrives, 25 ms after the last: the step before it (frame read ->
command sent) took 2.4 ms (median) to 4.8 ms (p99), the log encoding after the send about 1 ms,
and the bookkeeping after the plan under 1 ms (session 8, emulator, 180 s runs). With the 20 ms of
``PMPCOptions`` the cycle passed 25 ms whenever a plan used its whole budget: 112 deadline misses
in a run of 7 398 steps (hardware/README.md)."""


def planner_options(hardware: bool) -> PMPCOptions:
    """pMPC settings of a run. Interpretation L9: on hardware the plan must be ready within the
    control period (``HARDWARE_PLAN_DEADLINE``); a simulation has no real-time clock, so there only the
    evaluation cap ends a plan and a seed gives the same run however loaded the machine is."""
    if hardware:
        return PMPCOptions(deadline=HARDWARE_PLAN_DEADLINE)
    return PMPCOptions(deadline=math.inf)


def trial_seed(config: LearnConfig, trial: int) -> int:
    """Seed of trial ``trial`` (terrain and exploration): a pure function of the run seed."""
    return int(np.random.SeedSequence([config.seed, trial]).generate_state(1)[0])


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
    """Runs the loop of Fig. 4 for one config into one run directory."""

    def __init__(self, config: LearnConfig, out: RunDir, *, env=None, progress: bool = True,
                 on_step: Callable[[dict], None] | None = None, resume: bool = False):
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
        # Sec. IV-C4: delta = 1.2 rad/s in simulation, 0.6 rad/s on hardware
        from eed.params import PlannerParams
        hw = bool(getattr(self.env, "is_hardware", False))
        self.agent = WalkingAgent(config, delta=PlannerParams().delta_hw if hw else None,
                                  pmpc_options=planner_options(hw))
        self.agent.dataset = out.load_dataset(self.agent.layout.dim(), self.agent.dataset.U_ss)
        self.trials = out.metrics()
        self.progress = Progress(config.samples_s, progress)
        self._on_step = on_step
        self._look_cache: dict = {}  # L14: each saved trial's lookahead samples, read once
        if len(self.agent.dataset):
            self.agent.set_models(fit_models(self.agent.dataset, config, out, self._look_cache))

    def on_step(self, record: dict) -> None:
        """Forward a step record (with the run's samples so far) to the caller's hook (the viewer)."""
        if self._on_step is not None:
            self._on_step({**record, "samples_s": self.samples_s})

    @property
    def samples_s(self) -> float:
        return len(self.agent.dataset) / 40.0

    def _max_steps(self) -> int:
        return int(round(self.config.max_trial_s * 40))

    def run_one(self) -> TrialResult:
        index = len(self.out.trial_files())
        start_ds, start_ss = len(self.agent.dataset.ds), len(self.agent.dataset.ss)

        def arrays(log, ends=None) -> dict:
            d = self.agent.dataset
            part = Dataset(d.D, d.U_ss)
            ends = ends or (len(d.ds), len(d.ss))
            for buf, src, n0, n1 in ((part.ds, d.ds, start_ds, ends[0]), (part.ss, d.ss, start_ss, ends[1])):
                for i in range(n0, n1):
                    buf.add(src.X[i], src.Uc[i], src.X_next[i], src.crossed[i], src.trial[i])
            return {**part.ds.to_arrays("ds"), **part.ss.to_arrays("ss"), **log_arrays(log)}

        remaining = int(np.ceil((self.config.samples_s - self.samples_s) * 40))
        result = run_trial(self.env, self.agent, trial=index, seed=trial_seed(self.config, index),
                           target_distance=self.config.target_distance,
                           max_steps=max(1, min(self._max_steps(), remaining)),
                           on_step=self.on_step,
                           reset_kwargs=reset_kwargs(self.config, trial_seed(self.config, index)),
                           on_flush=lambda log, final: self._flush(arrays, log, final))
        if result.reason == "timeout" and result.steps == remaining:
            result.reason = "budget"  # the sample budget ended the trial
        self.out.save_trial(index, arrays(result.log), result.metrics())
        self.trials.append({"trial": index, **result.metrics()})
        t0 = time.perf_counter()
        models = fit_models(self.agent.dataset, self.config, self.out, self._look_cache)
        self.agent.set_models(models)
        self.out.save_models({ph.lower(): m.to_dict() for ph, m in models.items()}, trial=index)
        self.trials[-1]["fit_s"] = round(time.perf_counter() - t0, 3)
        return result

    def _flush(self, arrays, log: dict, final: bool) -> None:
        """Crash safety during a trial: note the log's and the buffers' lengths now (cheap: the
        lists only grow), build and write partial.npz in the run directory's background writer.
        ``final`` (Ctrl-C or a crash): write it now, after any background write."""
        lengths = {k: len(v) for k, v in log.items()}
        ends = (len(self.agent.dataset.ds), len(self.agent.dataset.ss))

        def build() -> dict:
            return arrays({k: log[k][:n] for k, n in lengths.items()}, ends)

        if final:
            self.out.wait_writes()
            self.out.save_partial(build())
        else:
            self.out.save_partial_async(build)

    def write_summary(self, summary: dict) -> None:
        """``DIR/summary.json``: the run's final summary (its presence marks a finished run)."""
        (self.out.path / "summary.json").write_text(json.dumps(summary, indent=1))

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
        self.write_summary(summary)
        return summary

    def evaluate(self, n: int = 1, seed_offset: int = 10_000) -> dict:
        """Fresh trials with the final models and no learning (samples are not kept)."""
        return evaluate_models(self.config, self.agent.models, self.env, n=n, seed_offset=seed_offset,
                               on_step=self.on_step)


def evaluate_models(config: LearnConfig, models: dict, env, n: int = 1, seed_offset: int = 10_000,
                    on_step=None) -> dict:
    """Run ``n`` evaluation trials; returns the first's outcome plus the success rate over ``n``."""
    agent = WalkingAgent(config, models, explore=False,
                         pmpc_options=planner_options(bool(getattr(env, "is_hardware", False))))
    results = []
    try:
        for i in range(n):
            r = run_trial(env, agent, trial=seed_offset + i, seed=trial_seed(config, seed_offset + i),
                          target_distance=config.target_distance, max_steps=int(config.max_trial_s * 40),
                          on_step=on_step,
                          reset_kwargs=reset_kwargs(config, trial_seed(config, seed_offset + i)))
            results.append(r)
    finally:
        agent.close()
    first = results[0]
    out = {"success": first.success, "distance_m": round(first.distance_m, 4), "reason": first.reason}
    if n > 1:
        out["success_rate"] = float(np.mean([r.success for r in results]))
        out["distances_m"] = [round(r.distance_m, 3) for r in results]
    return out
