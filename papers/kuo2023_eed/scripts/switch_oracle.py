"""What a command latency costs at the gait's phase switches: u* + predictor (L19, nothing learned)
with the phase each command is computed for taken from different sources (results.md, "Latency:
the paper's control loop").

* ``measured``: the phase of the latest frame (the baseline "u* + predictor");
* ``true``: the phase the gait will really be in when the command acts, read from the replica
  itself (its MuJoCo state stepped d ms ahead with the commands in flight, then restored): a perfect
  switch predictor; ``--extra-lead MS`` reads it MS later (the servo's lag);
  ``true-liftoff`` / ``true-touchdown``: that switch only, the other as measured; ``true-early``:
  the replica's own touchdown at t + d, its lift-off one period later (every lift-off met one period
  early);
* ``predicted``: option L23 (:func:`eed.learning.timing.predicted_phase`);
* ``liftoff`` / ``touchdown``: L23's prediction of that one switch only, the other as measured;
* ``model`` / ``model-liftoff`` / ``model-touchdown`` (with ``--switch-model RUN``): the learned
  switch of a run (L24) for both switches or one, the other as measured; ``model-liftoff-frame``: its
  lift-off, and the touchdown of L23 read in the frame u* is computed from (with ``--frame-model``:
  the learned frame, option L29); ``--liftoff-threshold P``: the learned switch's lift-off read at
  P(lift-off) > P (option L30: 0.15) instead of one half;
* ``ds-steps``: option L25, a fixed DS duration, lift-off predicted from the second DS step on (DS
  lasts 1-3 steps), L23's touchdown: the simplest hand rule beside the learned switch (L24).
* ``--frame true``: every command computed from the replica's own frame at t + d (``--true-fields``:
  only those readings of it, the others L19's), a perfect frame predictor; ``--frame-model RUN``:
  from the frame predicted by the learned frame model of a run (option L26);

Each row walks the closing-evaluation start (trial 10 000) of seeds 0..N-1 at 20 m on flat ground::

    python papers/kuo2023_eed/scripts/switch_oracle.py --latency 15,20,25 \
        --phase measured,true,predicted,liftoff,touchdown --seeds 10
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
from multiprocessing import Pool

import mujoco
import numpy as np

from eed.learning.timing import extrapolate
from eed.observation import frame_vector


FRAME_FIELDS = ("theta_act", "theta_spr", "theta_act_dot", "theta_spr_dot", "theta_T", "theta_T_dot", "F_foot", "extras")


FRAME_GROUPS = {"theta_act": slice(0, 4), "theta_spr": slice(4, 8), "theta_T": slice(16, 17),
                "theta_act_dot": slice(8, 12), "theta_spr_dot": slice(12, 16), "theta_T_dot": slice(17, 18)}
"""Readings of :func:`eed.observation.frame_vector` whose error --frame-error reports."""


def true_frame(env, lead_s: float):
    """The frame ``lead_s`` after the latest one on the replica: its state stepped ahead with the
    commands in flight (beyond the latency, the last of them goes on), then restored."""
    from eed.studies.sensitivity import restore_state, snapshot_state

    snap = snapshot_state(env)
    lat = copy.deepcopy(env.latency)
    remaining = round(lead_s / env.model.opt.timestep)
    try:
        while remaining > 0:
            for n, acting in lat.segments(lat.acting if not lat._queue else lat._queue[-1][1]):
                k = min(n, remaining)
                if k > 0:
                    env.data.ctrl[:] = acting
                    mujoco.mj_step(env.model, env.data, nstep=k)
                remaining -= k
        mujoco.mj_forward(env.model, env.data)
        frame = env._frame()
    finally:
        restore_state(env, snap)
    return frame


def true_phase(env, tracker_state, gait, lead_s: float):
    """The phase ``lead_s`` after the latest frame on the replica (:func:`true_frame`)."""
    from eed.gait.phases import transition

    return transition(tracker_state, true_frame(env, lead_s).F_foot, gait)[0]


def walk(job) -> dict:
    (latency, source, seed, extra, ds_oracle, score, frame_source, true_fields, frame_model, switch_run, frame_error,
     liftoff_threshold) = job
    if isinstance(score, str):  # a run directory: score its learned switch (L24) instead of L23
        from eed.options.switch import SwitchModel

        with np.load(f"{score}/models/switch.npz") as arrays:
            score = SwitchModel.from_dict(dict(arrays))
    from eed.gait.phases import DS, SS
    from eed.learning.agent import WalkingAgent
    from eed.learning.config import LearnConfig
    from eed.learning.controls import TheoreticalControls
    from eed.learning.mbrl import F_CONTROL, make_env
    from eed.learning.starts import reset_kwargs, trial_seed
    from eed.learning.timing import predicted_phase
    from eed.learning.trial import run_trial

    agents_own = {"predicted": "constant-rate", "ds-steps": "ds-duration"}  # L23, L25 as the agent has them
    models, switch_model = {}, None
    if source.startswith("model"):
        from eed.options.switch import SwitchModel

        with np.load(f"{switch_run}/models/switch.npz") as arrays:
            switch_model = SwitchModel.from_dict(dict(arrays))
    if frame_model:  # a run's learned frame model (L26) instead of L19's frame
        from eed.options.frame import FRAME, FrameModel

        with np.load(f"{frame_model}/models/frame.npz") as arrays:
            models[FRAME] = FrameModel.from_dict(dict(arrays))
    cfg = LearnConfig(control_space="none", predict="learned" if frame_model else "constant-rate",
                      command_latency=latency, seed=seed, target_distance=20.0,
                      predict_switch=agents_own.get(source, "none"))
    env = make_env(cfg)

    scores = []  # with --score: (measured, true, L23) at every step
    errors = []  # with --frame-error: (frame, error of the frame u* is computed from, error of L19's) per step

    class Agent(WalkingAgent):
        def acting_frame(self, frame):
            guess = super().acting_frame(frame)
            if frame_error and (not errors or errors[-1][0] is not frame):  # the frame's error at t + d, and L19's
                truth = frame_vector(true_frame(env, self.lead))
                errors.append((frame, frame_vector(guess) - truth, frame_vector(extrapolate(frame, self.lead)) - truth))
            if frame_source == "true":  # the replica's own frame at t + d: a perfect frame predictor
                truth = true_frame(env, self.lead)
                return dataclasses.replace(guess, **{f: getattr(truth, f) for f in true_fields})
            return guess

        def acting_phase(self, frame):
            state = self.tracker.state
            if score:
                previous = self.acted.measured if self.acted is not None else None
                guess = (predicted_phase(state, frame, previous, self.lead, self.robot, self.gait) if score is True
                         else score.predicted_phase(state, frame, previous, self.robot, self.gait))
                scores.append((state, true_phase(env, state, self.gait, self.lead), guess))
            if source == "measured":
                return state
            if source == "true-early":  # every lift-off met one period early
                return true_phase(env, state, self.gait, self.lead + (1.0 / F_CONTROL if state.phase == DS else 0.0))
            if source.startswith("true"):
                guess = true_phase(env, state, self.gait, self.lead + extra * 1e-3)
                keep = {"true": (DS, SS), "true-liftoff": (DS,), "true-touchdown": (SS,)}[source]
                return guess if state.phase in keep else state
            if source in agents_own:
                return super().acting_phase(frame)
            previous = self.acted.measured if self.acted is not None else None
            from eed.options.switch import FEATURES

            threshold = 0.5 if liftoff_threshold is None else liftoff_threshold  # L24's, or L30's reading
            on_frame = (switch_model is not None and state.phase in switch_model.params  # fitted with L29's inputs
                        and len(switch_model.params[state.phase][0]) > len(FEATURES[state.phase]))
            if source == "model-liftoff-frame":  # L24's (L30's) lift-off, the touchdown read in the agent's frame at t + d
                if state.phase == DS:
                    return switch_model.predicted_phase(state, frame, previous, self.robot, self.gait,
                                                        self.acting_frame(frame) if on_frame else None,
                                                        threshold)
                return predicted_phase(state, frame, previous, self.lead, self.robot, self.gait,
                                       ahead=self.acting_frame(frame))
            if source.startswith("model"):  # a run's learned switch (L24, or L29 on the frame at t + d)
                guess = switch_model.predicted_phase(state, frame, previous, self.robot, self.gait,
                                                     self.acting_frame(frame) if on_frame else None,
                                                     threshold)
                keep = {"model": (DS, SS), "model-liftoff": (DS,), "model-touchdown": (SS,)}[source]
                return guess if state.phase in keep else state
            guess = predicted_phase(state, frame, previous, self.lead, self.robot, self.gait)
            return guess if state.phase == {"liftoff": DS, "touchdown": SS}[source] else state

    agent = Agent(cfg, models, explore=False, controls=TheoreticalControls())
    if ds_oracle:  # each DS kick chosen on the replica by its H-step Eq. (21) loss (eed.studies.oracle)
        from eed.studies.oracle import OracleAgent

        oracle = OracleAgent(cfg, env, candidates=7, H=ds_oracle, phases=(DS,), follow_support=True)
        oracle.inner, agent = agent, oracle
    trial = 10_000
    s = trial_seed(cfg, trial)
    r = run_trial(env, agent, trial=trial, seed=s, target_distance=cfg.target_distance,
                  max_steps=round(cfg.max_trial_s * F_CONTROL), reset_kwargs=reset_kwargs(cfg, s))
    out = {"latency_ms": latency, "phase": source, "frame": (frame_model or frame_source) if frame_source != "true" else ",".join(true_fields), "extra_lead_ms": extra, "ds_oracle": ds_oracle, "seed": seed,
           "success": bool(r.success), "distance_m": round(r.distance_m, 2)}
    if errors:  # RMS error at t + d of the frame u* was computed from, and of L19's, per group of readings
        e = np.array([x[1] for x in errors]), np.array([x[2] for x in errors])
        for name, idx in FRAME_GROUPS.items():
            out[f"rms_{name}"] = round(float(np.sqrt(np.mean(e[0][:, idx] ** 2))), 4)
            out[f"rms_{name}_L19"] = round(float(np.sqrt(np.mean(e[1][:, idx] ** 2))), 4)
    if scores:  # how often L23 (or L24) names the phase a command will act in, against the replica's truth
        for sw in (DS, SS):
            rows = [(m, t, p) for m, t, p in scores if m.phase == sw]
            switch = [p == t for m, t, p in rows if t != m]
            stay = [p == t for m, t, p in rows if t == m]
            out[f"{sw}_switches"] = len(switch)
            out[f"{sw}_switches_caught"] = int(sum(switch))
            out[f"{sw}_false_alarms"] = int(len(stay) - sum(stay))
            out[f"{sw}_steps"] = len(rows)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--latency", default="15,20,25")
    p.add_argument("--phase", default="measured,true,predicted,liftoff,touchdown")
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--extra-lead", type=float, default=0.0,
                   help="ms: the true phase this long after the command starts acting (e.g. the servo's lag)")
    p.add_argument("--ds-oracle", type=int, default=0, metavar="H",
                   help="> 0: each DS kick chosen on the replica by the Eq. (21) loss over H steps "
                        "(python -m eed.studies.oracle --horizon H --follow-support), a perfect-model kick")
    p.add_argument("--score", action="store_true",
                   help="at every step, also compare L23's phase with the replica's (the true one)")
    p.add_argument("--score-model", default=None, metavar="RUN_DIR",
                   help="with --score: compare the learned switch of RUN_DIR (L24, models/switch.npz) instead")
    p.add_argument("--frame", default="extrapolated", choices=("extrapolated", "true"),
                   help="the frame u*, the holds and the box are computed from: extrapolated by d at its "
                        "rates (L19) or the replica's own at t + d (a perfect frame predictor)")
    p.add_argument("--true-fields", default=",".join(FRAME_FIELDS),
                   help="with --frame true: the readings taken from the replica's frame (the others extrapolated)")
    p.add_argument("--frame-model", default=None, metavar="RUN_DIR",
                   help="compute u* from the frame predicted by the learned frame model of RUN_DIR "
                        "(L26, models/frame.npz) instead of L19's")
    p.add_argument("--switch-model", default=None, metavar="RUN_DIR",
                   help="for --phase model, model-liftoff, model-touchdown: the learned switch of RUN_DIR "
                        "(L24, models/switch.npz) for both switches or one (the other as measured)")
    p.add_argument("--liftoff-threshold", type=float, default=None, metavar="P",
                   help="with --switch-model: its lift-off read at P(lift-off) > P (option L30: 0.15) "
                        "instead of the model's own threshold")
    p.add_argument("--frame-error", action="store_true",
                   help="report the RMS error at t + d of the frame u* is computed from, and of L19's")
    p.add_argument("--workers", type=int, default=2)
    a = p.parse_args()
    score = (a.score_model or True) if a.score else False
    jobs = [(float(d), ph, s, a.extra_lead, a.ds_oracle, score, a.frame, tuple(a.true_fields.split(",")), a.frame_model, a.switch_model, a.frame_error, a.liftoff_threshold) for d in a.latency.split(",") for ph in a.phase.split(",") for s in range(a.seeds)]
    rows = []
    with Pool(a.workers) as pool:
        for row in pool.imap(walk, jobs):
            rows.append(row)
            print(json.dumps(row), flush=True)
    for d in a.latency.split(","):
        for ph in a.phase.split(","):
            cell = [r for r in rows if r["latency_ms"] == float(d) and r["phase"] == ph]
            rms = {k: round(float(np.sqrt(np.mean([r[k] ** 2 for r in cell]))), 4) for k in cell[0] if k.startswith("rms_")}
            print(json.dumps({**rms, "latency_ms": float(d), "phase": ph, "frame": (a.frame_model or a.frame) if a.frame != "true" else a.true_fields, "extra_lead_ms": a.extra_lead, "ds_oracle": a.ds_oracle, "liftoff_threshold": a.liftoff_threshold, "walks": sum(r["success"] for r in cell),
                              "of": len(cell), "mean_distance_m": round(float(np.mean([r["distance_m"] for r in cell])), 2)}))


if __name__ == "__main__":
    main()
