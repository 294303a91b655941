"""Options beyond the paper (deviations L8, L11, L14, L16) as control sources built by
:func:`eed.options.controls`, and the retired ones (L7, L12, L13, L15, L17) refused with where their
result is. Each option is off by default; these tests check what each does when on, and that it stays
out of what it must not touch (evaluation trials, "No pMPC", the paper's default)."""

import dataclasses
import json

import numpy as np
import pytest

from eed.gait.phases import DS, SS
from eed.learning.config import RETIRED, RETIRED_AT, LearnConfig
from eed.learning.controls import AheadControls, TheoreticalControls
from eed.learning.rundir import RunDir
from eed.options import controls


def test_option_fields_are_validated_default_to_the_paper_and_build_no_wrapper():
    c = LearnConfig()
    assert c.options_in_use() == []
    assert type(controls(c)) is AheadControls
    assert type(controls(LearnConfig(control_space="none"))) is TheoreticalControls
    for bad in (dict(explore_noise=-0.1), dict(explore_noise=1.5)):
        with pytest.raises(ValueError):
            LearnConfig(**bad)
    on = LearnConfig(explore_noise=0.5)
    assert LearnConfig.from_json(on.to_json()) == on and on.options_in_use() == ["L11"]


def test_an_agent_refuses_a_config_with_options_unless_given_their_controls():
    from eed.learning.agent import WalkingAgent

    cfg = LearnConfig(explore_noise=0.5)
    with pytest.raises(ValueError, match="eed.options.controls"):
        WalkingAgent(cfg)
    WalkingAgent(cfg, controls=controls(cfg)).close()


@pytest.mark.parametrize("field", sorted(RETIRED))
def test_retired_options_load_at_the_paper_value_and_are_refused_otherwise(field):
    paper, row, flag = RETIRED[field]
    data = {**json.loads(LearnConfig().to_json()), field: paper}
    assert LearnConfig.from_json(json.dumps(data)) == LearnConfig()
    other = {"nlml": "loo", 0.0: 1.0, 1.0: 2.0, False: True}[paper]
    with pytest.raises(ValueError) as err:
        LearnConfig.from_json(json.dumps({**data, field: other}))
    msg = str(err.value)
    assert flag in msg and row in msg and RETIRED_AT in msg and "Options beyond the paper" in msg


def test_retired_flags_fail_on_the_command_line_saying_where_the_result_is(capsys):
    import argparse

    from eed.learning.cli_learn import add_arguments

    parser = argparse.ArgumentParser(prog="eed learn")
    add_arguments(parser)
    for _, row, flag in RETIRED.values():
        with pytest.raises(SystemExit) as exit_:
            parser.parse_args([flag, "1"])
        assert exit_.value.code == 2
        err = capsys.readouterr().err
        assert "retired" in err and row in err and RETIRED_AT in err and "results.md" in err


@pytest.fixture(scope="module")
def explored():
    """A short exploration trial on the replica and models fitted to it."""
    from eed.learning.agent import WalkingAgent
    from eed.learning.mbrl import fit_models, make_env
    from eed.learning.starts import reset_kwargs, trial_seed
    from eed.learning.trial import run_trial

    cfg = LearnConfig(samples_s=3.0, seed=2, max_trial_s=3.0)
    env = make_env(cfg)
    agent = WalkingAgent(cfg)
    run_trial(env, agent, trial=0, seed=trial_seed(cfg, 0), target_distance=20.0, max_steps=120,
              reset_kwargs=reset_kwargs(cfg, trial_seed(cfg, 0)))
    return cfg, env, fit_models(agent.dataset, cfg)


def _first_step(cfg, env, models, explore, trial=1):
    from eed.learning.agent import WalkingAgent
    from eed.learning.starts import reset_kwargs, trial_seed

    seed = trial_seed(cfg, trial)
    frame = env.reset(seed=seed, **reset_kwargs(cfg, seed))
    agent = WalkingAgent(cfg, models, explore=explore, controls=controls(cfg))
    agent.begin_trial(frame, trial)
    command = agent.act(frame)
    return agent, command


def test_dither_acts_only_in_learning_trials_of_learning_methods(explored):
    cfg, env, models = explored
    noisy = dataclasses.replace(cfg, explore_noise=0.5)
    # evaluation trials (explore=False) are untouched by the option
    _, plain = _first_step(cfg, env, models, explore=False)
    _, evaluated = _first_step(noisy, env, models, explore=False)
    np.testing.assert_array_equal(plain, evaluated)
    # "No pMPC" learns nothing and is never dithered
    none0 = dataclasses.replace(cfg, control_space="none")
    _, a = _first_step(none0, env, {}, explore=True)
    _, b = _first_step(dataclasses.replace(none0, explore_noise=0.5), env, {}, explore=True)
    np.testing.assert_array_equal(a, b)
    # a learning trial's first step (u* of the new trial) is dithered, inside this step's box
    agent0, c0 = _first_step(cfg, env, models, explore=True)
    agent1, c1 = _first_step(noisy, env, models, explore=True)
    ch0, ch1 = agent0.acted.choice, agent1.acted.choice
    assert ch0.source == ch1.source == "u*"
    assert not np.allclose(c0, c1)
    assert np.all(np.abs(ch1.u - ch0.u) <= 0.5 * agent1.delta + 1e-9)
    s = agent1.acted.step
    assert np.all(ch1.u >= s.lo - 1e-9) and np.all(ch1.u <= s.hi + 1e-9)


def test_lookahead_option_is_validated_and_off_by_default():
    assert LearnConfig().ds_lookahead == 0 and LearnConfig().planned_phases() == ("DS", "SS")
    assert LearnConfig(plan_phases="ds").planned_phases() == ("DS",)
    for bad in (dict(ds_lookahead=-1), dict(ds_lookahead=81), dict(ds_lookahead=2.5),
                dict(ds_lookahead=16, plan_phases="ss")):
        with pytest.raises(ValueError):
            LearnConfig(**bad)
    on = LearnConfig(ds_lookahead=16, plan_phases="ds")
    assert LearnConfig.from_json(on.to_json()) == on
    assert sorted(on.options_in_use()) == ["L14", "L8"]


def test_lookahead_run_learns_saves_and_uses_its_kick_model(tmp_path):
    """A short L14 run: the lookahead model is fitted from the trial logs, saved, reloaded, and its
    choice is the DS kick of an evaluation step (SS stays u* with plan_phases 'ds')."""
    from eed.learning.agent import WalkingAgent
    from eed.learning.mbrl import Learner, load_models, make_env
    from eed.learning.starts import reset_kwargs, trial_seed
    from eed.options.lookahead import LOOK, LookaheadModel, lookahead_data

    cfg = LearnConfig(samples_s=8.0, seed=3, max_trial_s=4.0, ds_lookahead=6, plan_phases="ds")
    rd = RunDir(tmp_path / "run")
    source = controls(cfg)
    learner = Learner(cfg, rd, progress=False, controls=source)
    learner.run_one()  # first trial: DS kicks explored, no model yet
    assert isinstance(learner.agent.models.get(LOOK), LookaheadModel)
    Z, Y = lookahead_data(rd, 6)
    cache = {}
    for _ in range(2):  # the cache gives the same samples, read once per saved trial
        Zc, Yc = lookahead_data(rd, 6, cache=cache)
        np.testing.assert_array_equal(Zc, Z)
        np.testing.assert_array_equal(Yc, Y)
    assert sorted(k[0] for k in cache) == sorted(p.name for p in rd.trial_files())
    assert Z.shape[1] == learner.agent.layout.dim() + 1 and Y.shape[1] == 6 and len(Z) >= 10
    models = load_models(rd, source)
    assert set(models) >= {"DS", "SS", LOOK} and models[LOOK].H == 6
    env = make_env(cfg)
    calls = []
    choose = models[LOOK].choose

    def spy(x, lo, hi):
        calls.append((lo, hi, choose(x, lo, hi)))
        return calls[-1][2]

    models[LOOK].choose = spy
    agent = WalkingAgent(cfg, models, explore=False, controls=source)
    seed = trial_seed(cfg, 7)
    frame = env.reset(seed=seed, **reset_kwargs(cfg, seed))
    agent.begin_trial(frame, 7)
    sources = {DS: set(), SS: set()}
    for _ in range(80):
        command = agent.act(frame)
        a = agent.acted
        sources[a.step.phase].add(a.choice.source)
        if a.step.phase == DS:  # the commanded kick is the model's choice, inside the step's box
            lo, hi, chosen = calls[-1]
            assert (lo, hi) == (a.step.lo[0], a.step.hi[0]) and lo <= chosen <= hi
            assert a.command.u[0] == pytest.approx(chosen, abs=1e-9)
        frame = env.step(command)
        agent.observe(frame)
        if env.termination(frame) is not None:
            break
    assert sources[DS] == {"plan"} and sources[SS] == {"u*"}


def test_ustar_kick_offset_shifts_only_the_no_pmpc_ds_kick():
    """Ablation L16: with control_space 'none' the DS kick is u* + c_k delta clipped into the state-aware
    box (widened to u* +- |c_k| delta when |c_k| > 1); SS controls stay u*; offset 0 is the paper's No
    pMPC; other control spaces refuse it."""
    from eed.learning.agent import WalkingAgent
    from eed.learning.mbrl import make_env
    from eed.learning.starts import reset_kwargs, trial_seed

    assert LearnConfig().ustar_kick_offset == 0.0
    for bad in (dict(ustar_kick_offset=0.5), dict(control_space="none", ustar_kick_offset=5.5),
                dict(control_space="none", ustar_kick_offset=float("nan"))):
        with pytest.raises(ValueError):
            LearnConfig(**bad)
    base = LearnConfig(control_space="none", seed=4, max_trial_s=3.0)
    soft = dataclasses.replace(base, ustar_kick_offset=1.0)
    wider = dataclasses.replace(base, ustar_kick_offset=2.0)
    assert LearnConfig.from_json(soft.to_json()) == soft
    env = make_env(soft)
    seed = trial_seed(soft, 1)
    frame = env.reset(seed=seed, **reset_kwargs(soft, seed))
    shifted, paper, beyond = (WalkingAgent(c, controls=controls(c)) for c in (soft, base, wider))
    for ag in (shifted, paper, beyond):
        ag.begin_trial(frame, 1)
    phases, moved, past = set(), 0, 0
    for _ in range(60):      # all agents read the same frames; the shifted one drives the replica
        command = shifted.act(frame)
        paper.act(frame)
        beyond.act(frame)
        u_soft, u_paper, u_beyond = (ag.acted.choice.u for ag in (shifted, paper, beyond))
        s = shifted.acted.step
        assert paper.acted.step.gait_phase == s.gait_phase
        phases.add(s.phase)
        if s.phase == DS:
            box = shifted.box(s, 1.0)
            np.testing.assert_allclose(u_soft, np.clip(u_paper + shifted.delta, box.lo[0], box.hi[0]), atol=1e-12)
            assert u_soft[0] >= u_paper[0]
            moved += u_soft[0] > u_paper[0] + 0.5 * shifted.delta
            wide = beyond.box(s, 2.0)
            np.testing.assert_allclose(u_beyond, np.clip(u_paper + 2 * shifted.delta, wide.lo[0], wide.hi[0]),
                                       atol=1e-12)
            assert u_beyond[0] >= u_soft[0]
            past += u_beyond[0] > box.hi[0, 0] + 0.5 * shifted.delta
        else:
            np.testing.assert_array_equal(u_soft, u_paper)
            np.testing.assert_array_equal(u_beyond, u_paper)
        frame = env.step(command)
        for ag in (shifted, paper, beyond):
            ag.observe(frame)
        if env.termination(frame) is not None:
            break
    assert DS in phases and moved > 0 and past > 0


def test_planned_phases_plans_one_phase_and_applies_u_star_in_the_other(explored):
    """Option L8: with plan_phases 'ds' the SS controls are u* and no SS plan is made."""
    cfg, env, models = explored
    from eed.learning.agent import WalkingAgent
    from eed.learning.starts import reset_kwargs, trial_seed

    ds_only = dataclasses.replace(cfg, plan_phases="ds")
    seed = trial_seed(cfg, 4)
    frame = env.reset(seed=seed, **reset_kwargs(cfg, seed))
    agent = WalkingAgent(ds_only, models, explore=False, controls=controls(ds_only))
    agent.begin_trial(frame, 4)
    sources = {DS: set(), SS: set()}
    for _ in range(60):
        command = agent.act(frame)
        sources[agent.acted.step.phase].add(agent.acted.choice.source)
        frame = env.step(command)
        agent.observe(frame)
        if env.termination(frame) is not None:
            break
    assert sources[SS] == {"u*"} and "plan" in sources[DS]


def test_the_horizon_option_plans_over_h_steps_and_is_validated(explored):
    """Option L32: ``horizon`` sets the pMPC's H (the paper's 3 by default); the plan predicts H + 1
    states; ``--horizon`` reaches the config; a horizon that is not a whole number in [1, 40] is refused."""
    import argparse

    from eed.learning.agent import WalkingAgent
    from eed.learning.cli_learn import add_arguments, config_from_args
    from eed.learning.starts import reset_kwargs, trial_seed

    cfg, env, models = explored
    assert cfg.horizon == 3 and WalkingAgent(cfg).options.H == 3
    for bad in (0, 41, 2.5):
        with pytest.raises(ValueError, match="horizon"):
            LearnConfig(horizon=bad)
    long = dataclasses.replace(cfg, horizon=8)
    assert long.options_in_use() == ["L32"]
    seed = trial_seed(cfg, 4)
    frame = env.reset(seed=seed, **reset_kwargs(cfg, seed))
    agent = WalkingAgent(long, models, explore=False, controls=controls(long))
    agent.begin_trial(frame, 4)
    planned = []
    for _ in range(30):
        command = agent.act(frame)
        frame = env.step(command)
        rec = agent.observe(frame)
        if rec["plan_evals"] > 0:
            planned.append(rec["plan_means"])
    assert agent.options.H == 8 and planned  # the step record carries x_hat_{t+1} and the H steps after it
    assert all(m.shape == (9, agent.layout.dim()) and np.isfinite(m).all() for m in planned)
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    assert config_from_args(parser.parse_args(["--horizon", "8"])).horizon == 8
    assert config_from_args(parser.parse_args([])).horizon == 3
