"""eed.studies.ahead_error: the logged ahead prediction scored against the state at
t + d, read between frames as the agent reads it; a perfect prediction scores 0, the latest frame
does not; runs whose model predicts another moment are refused."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from eed.learning.agent import WalkingAgent
from eed.learning.config import LearnConfig
from eed.learning.mbrl import make_env
from eed.learning.rundir import RunDir
from eed.learning.timing import interpolate
from eed.observation import frame_vector
from eed.states import measure
from eed.studies import ahead_error as ae



def _fake_run(tmp_path, cfg, steps=60):
    """A run directory whose one trial logs u*'s walk and, on every other step, the true x(t + d)."""
    RunDir(tmp_path / "run").create(cfg)
    env = make_env(cfg)
    agent = WalkingAgent(dataclasses.replace(cfg, control_space="none"), {}, explore=False)
    frame = env.reset(seed=3)
    agent.begin_trial(frame, 0)
    frames, phases, supports = [], [], []
    for _ in range(steps):
        command = agent.act(frame)
        frames.append(frame)
        phases.append(0 if agent.acted.step.phase == "DS" else 1)
        supports.append(agent.acted.step.support)
        frame = env.step(command)
        agent.observe(frame)
    f = cfg.command_latency / 25.0
    pred = np.full((steps, agent.layout.dim()), np.nan)
    for t in range(0, steps - 1, 2):
        pred[t] = agent.state_vector(measure(interpolate(frames[t], frames[t + 1], f), supports[t], agent.robot))
    (tmp_path / "run" / "trials").mkdir(exist_ok=True)
    np.savez(tmp_path / "run" / "trials" / "trial_0000.npz", log_frame=np.array([frame_vector(fr) for fr in frames]),
             log_pred_x_mean=pred, log_phase=np.array(phases), log_support=np.array(supports))
    return str(tmp_path / "run")


def test_a_perfect_prediction_scores_zero_and_the_latest_frame_does_not(tmp_path):
    mod = ae
    run = _fake_run(tmp_path, LearnConfig(command_latency=15.0))
    names, errors = mod.run_errors(run, from_half=False)
    assert errors["model"].shape == (30, len(names))  # the planned (logged) steps only
    np.testing.assert_allclose(errors["model"], 0.0, atol=1e-12)
    rows = mod.summary(names, errors)
    assert sum(r["steps"] for r in rows) == 30
    assert max(r["latest_frame"]["phi_swg"] for r in rows) > 0.0


def test_runs_whose_model_predicts_another_moment_are_refused(tmp_path):
    mod = ae
    for cfg, match in ((LearnConfig(), "without a command latency"),
                       (LearnConfig(command_latency=15.0, transitions="in-flight"), "another moment")):
        RunDir(tmp_path / cfg.transitions).create(cfg)
        with pytest.raises(ValueError, match=match):
            mod.run_errors(str(tmp_path / cfg.transitions))


def test_the_command_line_says_why_it_refuses(tmp_path, capsys):
    RunDir(tmp_path / "run").create(LearnConfig())
    assert ae.main([str(tmp_path / "run")]) == 2
    assert "without a command latency" in capsys.readouterr().err
