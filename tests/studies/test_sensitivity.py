"""eed diagnose --sensitivity: the replica's central differences leave the simulation untouched and
show the swing leg following its command; the summary's error and sign arithmetic; clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from eed.gait.phases import SS
from eed.studies import sensitivity as sn
from eed.learning.agent import WalkingAgent
from eed.learning.config import LearnConfig
from eed.learning.mbrl import make_env
from eed.learning.starts import reset_kwargs, trial_seed


def _walk_to_ss(cfg, steps=80):
    env = make_env(cfg)
    agent = WalkingAgent(cfg, {}, explore=False)
    seed = trial_seed(cfg, 1)
    frame = env.reset(seed=seed, **reset_kwargs(cfg, seed))
    agent.begin_trial(frame, 1)
    for _ in range(steps):
        command = agent.act(frame)
        if agent.acted.step.phase == SS and _ > 20:
            return env, agent, frame, command
        frame = env.step(command)
        agent.observe(frame)
    raise AssertionError("no SS step reached")


def test_simulator_jacobian_restores_the_state_and_the_swing_leg_follows_its_command():
    cfg = LearnConfig(control_space="none", samples_s=1.0)
    env, agent, frame, command = _walk_to_ss(cfg)
    before = (env.data.qpos.copy(), env.data.qvel.copy(), env.data.time, env.frame.theta_act.copy())
    J = sn.simulator_jacobian(env, agent, frame, agent.acted.command.u.copy(), eps=0.05)
    after = (env.data.qpos, env.data.qvel, env.data.time, env.frame.theta_act)
    for b, a in zip(before, after):
        np.testing.assert_array_equal(b, a)
    names = agent.layout.names()
    # commanding the swing leg's phi (psi) rate moves phi_swg (psi_swg) the same way within one 25 ms
    # step, by less than u * dt (the servo and the spring lag)
    for row, col in (("phi_swg", 0), ("psi_swg", 1)):
        assert 0.002 < J[names.index(row), col] < 0.025
    # the same state stepped on afterwards equals a step that never saw the probe
    nxt = env.step(command).theta_act.copy()
    env2, agent2, frame2, command2 = _walk_to_ss(cfg)
    np.testing.assert_array_equal(command, command2)
    np.testing.assert_array_equal(nxt, env2.step(command2).theta_act)


def test_model_jacobian_of_a_linear_model_is_its_control_matrix():
    B = np.array([[0.5, -1.0], [2.0, 0.25], [0.0, 3.0]])

    class Linear:
        def predict(self, X, U):
            return X + U @ B.T, np.zeros_like(X)

    J = sn.model_jacobian(Linear(), np.array([0.1, -0.2, 0.3]), np.array([0.4, -0.5]), eps=1e-3)
    np.testing.assert_allclose(J, B, atol=1e-10)


def test_summarise_relative_error_and_sign_agreement():
    t = np.array([1.0, 2.0, 3.0, 4.0, 0.01])[:, None, None]
    m = np.array([1.0, -2.0, 3.0, 8.0, -5.0])[:, None, None]
    (row,) = sn.summarise(t, m, ["x"], ["u"])
    assert row["states"] == 5 and row["true_median"] == 2.0 and row["model_median"] == 1.0
    # |m - t| = 0, 4, 0, 4, 5.01 -> median 4; median |t| = 2
    assert row["rel_error"] == pytest.approx(2.0)
    # |t| > 0.25 * 2 leaves the first four; signs agree in three of them
    assert row["sign_agreement"] == pytest.approx(0.75)


def test_control_sensitivity_needs_saved_models(tmp_path, capsys):
    from eed.cli import main
    from eed.learning.rundir import RunDir

    RunDir(tmp_path / "run").create(LearnConfig(control_space="none"))
    with pytest.raises(FileNotFoundError, match="no saved models"):
        sn.control_sensitivity(tmp_path / "run")
    assert main(["diagnose", str(tmp_path / "run"), "--sensitivity"]) == 2
    assert "no saved models" in capsys.readouterr().err


def test_model_jacobian_with_the_command_in_flight_moves_only_the_new_command():
    B = np.array([[0.5, -1.0, 2.0, 0.25], [0.0, 3.0, -1.5, 1.0]])  # columns: in flight (2), new (2)

    class Linear:
        def predict(self, X, C):
            assert C.shape == (1, 4)
            return X + C @ B.T, np.zeros_like(X)

    J = sn.model_jacobian(Linear(), np.array([0.1, -0.2]), np.array([0.4, -0.5]), eps=1e-3,
                          in_flight=np.array([7.0, -3.0]))
    np.testing.assert_allclose(J, B[:, 2:], atol=1e-10)


def test_under_a_latency_the_window_sees_the_whole_answer_to_a_command_and_the_frames_a_part():
    # at d = 15 ms the command acts over the last 10 ms of its period: the next frame moves less with
    # it than L18's window, which ends d after the next frame; both probes leave the replica as it was
    cfg = LearnConfig(control_space="none", samples_s=1.0, command_latency=15.0)
    env, agent, frame, command = _walk_to_ss(cfg)
    before = (env.data.qpos.copy(), env.data.qvel.copy(), env.data.time)
    u = agent.acted.command.u.copy()
    J_frames = sn.simulator_jacobian(env, agent, agent.acted.step.frame, u, eps=0.05)
    f = agent.window / agent.robot.dt
    assert f == pytest.approx(0.6)
    J_window = sn.simulator_jacobian(env, agent, agent.acted.step.frame, u, eps=0.05, window=f)
    x_start = sn.window_start(env, agent, frame, command)
    for b, a in zip(before, (env.data.qpos, env.data.qvel, env.data.time)):
        np.testing.assert_array_equal(b, a)
    names = agent.layout.names()
    for row, col in (("phi_swg", 0), ("psi_swg", 1)):
        i = names.index(row)
        assert 0.0 < J_frames[i, col] < 0.5 * J_window[i, col]
    # the window starts between frame t and t+1: not the frame's own state
    assert not np.allclose(x_start, agent.acted.step.x)
