"""The loop's timing with a command latency d (``LearnConfig.command_latency``): every command is
computed for the period in which it acts, and a transition pairs the states at the moments its
command starts and stops acting (deviation L18)."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from eed.learning.config import LearnConfig
from eed.learning.timing import extrapolate, interpolate
from eed.observation import SensorFrame
from eed.options import controls
from tests import strategies as S


def _frame(theta_act, theta_spr, rates, theta_T=0.1, F=(40.0, 60.0), t=0.0):
    return SensorFrame(t=t, theta_act=np.asarray(theta_act, float), theta_spr=np.asarray(theta_spr, float),
                       theta_act_dot=np.asarray(rates[:4], float), theta_spr_dot=np.asarray(rates[4:8], float),
                       theta_T=theta_T, theta_T_dot=rates[8], F_foot=np.asarray(F, float))


@given(S.joint_vectors(), st.lists(st.floats(-5, 5), min_size=9, max_size=9), st.floats(0.0, 0.025))
def test_extrapolation_advances_the_angles_at_their_rates_and_leaves_the_forces(jv, rates, lead):
    f = _frame(jv[0], jv[1], rates)
    g = extrapolate(f, lead)
    np.testing.assert_allclose(g.theta_act, f.theta_act + lead * f.theta_act_dot)
    np.testing.assert_allclose(g.theta_spr, f.theta_spr + lead * f.theta_spr_dot)
    assert g.theta_T == pytest.approx(f.theta_T + lead * f.theta_T_dot) and g.t == pytest.approx(f.t + lead)
    np.testing.assert_array_equal(g.F_foot, f.F_foot)
    assert extrapolate(f, 0.0) is f


@given(S.joint_vectors(), S.joint_vectors(), st.lists(st.floats(-5, 5), min_size=9, max_size=9),
       st.floats(0.0, 1.0))
def test_interpolation_is_linear_and_exact_at_its_ends(jv_a, jv_b, rates, f):
    a = _frame(jv_a[0], jv_a[1], rates, t=0.0)
    b = _frame(jv_b[0], jv_b[1], [-r for r in rates], theta_T=-0.2, F=(0.0, 100.0), t=0.025)
    m = interpolate(a, b, f)
    np.testing.assert_allclose(m.theta_act, a.theta_act + f * (b.theta_act - a.theta_act), atol=1e-12)
    assert m.t == pytest.approx(0.025 * f) and m.theta_T == pytest.approx(0.1 - 0.3 * f)
    for end, frame in ((0.0, a), (1.0, b)):
        e = interpolate(a, b, end)
        np.testing.assert_array_equal(e.theta_act, frame.theta_act)
        np.testing.assert_array_equal(e.F_foot, frame.F_foot)
    with pytest.raises(ValueError):
        interpolate(a, b, 1.5)


def test_servo_lag_is_validated():
    with pytest.raises(ValueError, match="servo_lag"):
        LearnConfig(servo_lag=-1.0)
    with pytest.raises(ValueError, match="servo_lag"):
        LearnConfig(servo_lag=30.0)
    assert LearnConfig(servo_lag=9.0).servo_lag == 9.0


def test_latency_is_validated_and_reaches_the_replica():
    from eed.learning.mbrl import make_env

    for bad in (dict(command_latency=-1.0), dict(command_latency=30.0), dict(predict="kalman")):
        with pytest.raises(ValueError):
            LearnConfig(**bad)
    cfg = LearnConfig(command_latency=15.0, predict="constant-rate")
    assert LearnConfig.from_json(cfg.to_json()) == cfg
    assert make_env(cfg).latency.n_latency == 15


def _walk(cfg, steps=60, models=None):
    """Agent and replica at cfg's latency; returns the agent and the (measured) frames it read."""
    from eed.learning.agent import WalkingAgent
    from eed.learning.mbrl import make_env
    from eed.learning.starts import reset_kwargs, trial_seed

    env = make_env(cfg)
    agent = WalkingAgent(cfg, models or {}, explore=False, controls=controls(cfg))
    seed = trial_seed(cfg, 1)
    frame = env.reset(seed=seed, **reset_kwargs(cfg, seed))
    agent.begin_trial(frame, 1)
    frames, steps_of = [frame], []
    for _ in range(steps):
        command = agent.act(frame)
        steps_of.append(agent.acted)
        frame = env.step(command)
        frames.append(frame)
        agent.observe(frame)
        if env.termination(frame) is not None:
            break
    return agent, frames, steps_of


@pytest.mark.parametrize("latency, lag, window_ms", [(10.0, 0.0, 10.0), (10.0, 9.0, 19.0), (0.0, 9.0, 9.0),
                                                     (20.0, 9.0, 25.0)])
def test_a_transition_pairs_the_states_at_which_its_command_starts_and_stops_acting(latency, lag, window_ms):
    """L18, and L22: with the servo's lag tau the window starts d + tau after the frame (at most one
    period), also at d = 0."""
    from eed.states import measure

    cfg = LearnConfig(control_space="none", command_latency=latency, servo_lag=lag, max_trial_s=2.0)
    agent, frames, acted = _walk(cfg, steps=30)
    assert agent.window == pytest.approx(window_ms * 1e-3)
    f = agent.window / agent.robot.dt  # as the agent computes it
    ss = agent.dataset.ss
    assert len(ss) + len(agent.dataset.ds) == len(acted) - 1   # the last command has not ended yet
    X, U, Xn = ss.arrays()
    # find each SS sample's step: its state is x(t + d) of frames t, t+1 with that step's support leg
    starts = {}
    for t, a in enumerate(acted[:-1]):
        x_at = agent.state_vector(measure(interpolate(frames[t], frames[t + 1], f), a.step.support, agent.robot))
        starts[t] = (a, x_at)
    matched = 0
    for t in range(len(acted) - 2):
        a, x_at = starts[t]
        if a.step.phase != "SS":
            continue
        i = [k for k in range(len(X)) if np.array_equal(X[k], x_at)]
        assert len(i) == 1
        np.testing.assert_array_equal(U[i[0]], a.command.u)          # the command that acted over it
        nxt = agent.state_vector(measure(interpolate(frames[t + 1], frames[t + 2], f), a.step.support, agent.robot))
        np.testing.assert_allclose(Xn[i[0]], nxt, atol=1e-12)        # until x(t + 1 + d)
        matched += 1
    assert matched > 5


@pytest.mark.parametrize("predict", ["none", "constant-rate"])
def test_with_the_command_in_flight_a_transition_pairs_the_frames_and_both_commands(predict):
    """Deviation L21: the sample of step t is (x_t of the frame as read, [u_{t-1}, u_t], x_{t+1}),
    u_{t-1} the command sent at t-1 in step t's task-space controls; it needs no interpolation."""
    from eed.gait.controller import commanded_control
    from eed.states import measure

    cfg = LearnConfig(control_space="none", command_latency=15.0, max_trial_s=2.0, transitions="in-flight",
                      predict=predict)
    agent, frames, acted = _walk(cfg, steps=40)
    assert agent.dataset.ds.U == 2 and agent.dataset.ss.U == 4
    rows = {"DS": 0, "SS": 0}
    for t, a in enumerate(acted[:-1]):
        buf = agent.dataset.buffer(a.step.phase)
        k = rows[a.step.phase]
        rows[a.step.phase] += 1
        x_t = agent.state_vector(measure(frames[t], a.step.support, agent.robot))
        x_next = agent.state_vector(measure(frames[t + 1], a.step.support, agent.robot))
        sent_before = acted[t - 1].command.actuators if t else np.zeros(4)
        np.testing.assert_array_equal(buf.X[k], x_t)
        np.testing.assert_array_equal(buf.X_next[k], x_next)
        np.testing.assert_array_equal(buf.Uc[k], np.concatenate([commanded_control(sent_before, a.step.gait_phase),
                                                                  a.command.u]))
    assert rows["DS"] > 3 and rows["SS"] > 3
    # the plan may run in the background: it starts from frame t, not from frame t+1
    agent.plan_in_background = True
    agent.close()


def test_no_pmpc_computes_u_star_from_the_latest_frame_and_the_predictor_from_the_extrapolated_one():
    base = LearnConfig(control_space="none", command_latency=15.0, max_trial_s=1.0)
    agent, frames, acted = _walk(base, steps=10)
    for a, fr in zip(acted, frames):
        assert a.step.frame is fr and a.measured is fr
    pred = dataclasses.replace(base, predict="constant-rate")
    agent, frames, acted = _walk(pred, steps=10)
    for a, fr in zip(acted, frames):
        assert a.measured is fr
        np.testing.assert_allclose(a.step.frame.theta_act, fr.theta_act + 0.015 * fr.theta_act_dot)


def test_at_one_period_the_plan_starts_from_the_next_frame_as_the_ahead_scheme_reads():
    """d = 25 ms: x(t + d) is frame t+1 itself, and the plan for step t+1 is made from
    p(f(x_{t+1}, u_t)), u_t acting over [t+1, t+2] (Sec. III-D read literally)."""
    from eed.learning import agent as agent_module
    from eed.learning.agent import WalkingAgent
    from eed.learning.mbrl import fit_models
    from eed.states import measure

    warm = LearnConfig(control_space="state-aware", command_latency=25.0, max_trial_s=1.5, seed=2)
    agent0, _, _ = _walk(dataclasses.replace(warm, control_space="none"), steps=50)
    models = fit_models(agent0.dataset, dataclasses.replace(warm, n_frequencies=20))
    starts = []
    real = agent_module.plan_ahead

    def spy(planner, s, u, problem_at, until=None, submitted=None, in_flight=None):
        starts.append((s.x.copy(), np.array(u), s.support))
        return real(planner, s, u, problem_at, until, submitted, in_flight)

    agent_module.plan_ahead = spy
    try:
        agent, frames, acted = _walk(warm, steps=20, models=models)
    finally:
        agent_module.plan_ahead = real
    assert isinstance(agent, WalkingAgent) and len(starts) >= 5
    for (x, u, support), t in zip(starts, range(len(starts))):
        want = agent.state_vector(measure(frames[t + 1], support, agent.robot))
        np.testing.assert_allclose(x, want, atol=1e-12)
        np.testing.assert_array_equal(u, acted[t].command.u)


def test_latency_flags_of_learn_evaluate_reproduce_and_view():
    import argparse

    from eed.learning import cli_evaluate, cli_learn
    from eed.reproduce import add_arguments as reproduce_arguments
    from viz.cli import add_arguments as view_arguments

    def parse(add, argv):
        p = argparse.ArgumentParser()
        add(p)
        return p.parse_args(argv)

    args = parse(cli_learn.add_arguments, ["--latency", "15", "--predict", "constant-rate", "--explore-width", "0.25"])
    cfg = cli_learn.config_from_args(args)
    assert (cfg.command_latency, cfg.predict, cfg.explore_width) == (15.0, "constant-rate", 0.25)
    assert cli_learn.config_from_args(parse(cli_learn.add_arguments, [])) == LearnConfig(samples_s=480.0)
    assert parse(cli_evaluate.add_arguments, ["DIR", "--latency", "20"]).latency == 20.0
    assert parse(reproduce_arguments, ["fig7", "--latency", "15"]).latency == 15.0
    assert parse(view_arguments, ["--demo", "--latency", "10"]).latency == 10.0


def test_reproduce_refuses_a_latency_for_the_latency_figure(tmp_path):
    import argparse

    from eed.reproduce import add_arguments, pipeline

    p = argparse.ArgumentParser()
    add_arguments(p)
    args = p.parse_args(["latency", "--latency", "15", "--out", str(tmp_path), "--quick"])
    with pytest.raises(ValueError, match="latency"):
        pipeline.run_target(args, "test")


def test_reproduce_with_a_latency_sets_every_attempts_config(tmp_path):
    from eed.reproduce import experiments as ex

    atts = ex.attempts(ex.FIG7, tmp_path, 2, 120.0, latency=15.0)
    assert {a.config.command_latency for a in atts} == {15.0}
    lat = {a.variant: a.config for a in ex.attempts(ex.LATENCY, tmp_path, 1, 120.0)}
    assert lat["predictor-d20"].predict == "constant-rate" and lat["predictor-d20"].command_latency == 20.0
    assert lat["nopmpc-d0"] == LearnConfig(control_space="none", samples_s=120.0)


@pytest.mark.parametrize("transitions", ["at-action", "in-flight"])
def test_a_learning_run_with_a_latency_ends_at_its_sample_budget(tmp_path, transitions):
    """With L18's samples a trial of n steps yields n - 1 samples: the last trial is one step longer,
    so the run ends at its budget instead of repeating one-step trials that add nothing."""
    from eed.learning.mbrl import Learner
    from eed.learning.rundir import RunDir

    cfg = LearnConfig(control_space="none", command_latency=15.0, samples_s=3.0, max_trial_s=2.0,
                      transitions=transitions)
    learner = Learner(cfg, RunDir(tmp_path / transitions), progress=False, controls=controls(cfg))
    trials = 0
    while learner.samples_s < cfg.samples_s:
        learner.run_one()
        trials += 1
        assert trials <= 4, f"{trials} trials for 3 s of samples in trials of at most 2 s"
    assert 3.0 <= learner.samples_s <= 3.025 + 1e-9  # the budget, or one sample more (its float rounding)
