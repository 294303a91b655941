"""Options of the learning loop beyond the paper (deviations L11-L13): control dither in learning
trials, the SS torso term and the support hip as a third SS control. Each is off by default; these
tests check what each does when on, and that it stays out of what it must not touch (evaluation
trials, "No pMPC", the paper's default)."""

import dataclasses

import numpy as np
import pytest

from eed.learning.config import LearnConfig
from eed.learning.rundir import RunDir


def test_option_fields_are_validated_and_default_to_the_paper():
    c = LearnConfig()
    assert (c.explore_noise, c.ss_torso_weight, c.ss_torso_control) == (0.0, 0.0, False)
    for bad in (dict(explore_noise=-0.1), dict(explore_noise=1.5), dict(ss_torso_weight=-1.0),
                dict(ss_torso_weight=float("inf"))):
        with pytest.raises(ValueError):
            LearnConfig(**bad)
    on = LearnConfig(explore_noise=0.5, ss_torso_weight=1.0, ss_torso_control=True)
    assert LearnConfig.from_json(on.to_json()) == on


@pytest.fixture(scope="module")
def explored():
    """A short exploration trial on the replica, models fitted to it (torso control on and off)."""
    from eed.learning.agent import WalkingAgent
    from eed.learning.mbrl import fit_models, make_env, reset_kwargs, trial_seed
    from eed.learning.trial import run_trial

    out = {}
    for torso in (False, True):
        cfg = LearnConfig(samples_s=3.0, seed=2, max_trial_s=3.0, ss_torso_control=torso)
        env = make_env(cfg)
        agent = WalkingAgent(cfg)
        run_trial(env, agent, trial=0, seed=trial_seed(cfg, 0), target_distance=20.0, max_steps=120,
                  reset_kwargs=reset_kwargs(cfg, trial_seed(cfg, 0)))
        out[torso] = (cfg, env, agent.dataset, fit_models(agent.dataset, cfg))
    return out


def _first_command(cfg, env, models, explore, trial=1):
    from eed.learning.agent import WalkingAgent
    from eed.learning.mbrl import reset_kwargs, trial_seed

    seed = trial_seed(cfg, trial)
    frame = env.reset(seed=seed, **reset_kwargs(cfg, seed))
    agent = WalkingAgent(cfg, models, explore=explore)
    agent.begin_trial(frame, trial)
    command = agent.act(frame)
    return agent, frame, command


def test_dither_acts_only_in_learning_trials_of_learning_methods(explored):
    cfg, env, _, models = explored[False]
    noisy = dataclasses.replace(cfg, explore_noise=0.5)
    # evaluation trials (explore=False) are untouched by the option
    _, _, plain = _first_command(cfg, env, models, explore=False)
    _, _, evaluated = _first_command(noisy, env, models, explore=False)
    np.testing.assert_array_equal(plain, evaluated)
    # "No pMPC" learns nothing and is never dithered
    none0 = dataclasses.replace(cfg, control_space="none")
    _, _, a = _first_command(none0, env, {}, explore=True)
    _, _, b = _first_command(dataclasses.replace(none0, explore_noise=0.5), env, {}, explore=True)
    np.testing.assert_array_equal(a, b)
    # a learning trial's first step (u* of the new trial) is dithered, inside this step's box
    agent0, _, c0 = _first_command(cfg, env, models, explore=True)
    agent1, frame, c1 = _first_command(noisy, env, models, explore=True)
    assert agent0._last["source"] == agent1._last["source"] == "u*"
    assert not np.allclose(c0, c1)
    gp = agent1.tracker.state
    x = agent1._last["x"]
    box = agent1._problem(gp.phase, x, 0.0, "state-aware", 1).box
    u = agent1._last["u"]
    half = 0.5 * agent1.delta
    assert np.all(np.abs(u - agent0._last["u"]) <= half + 1e-9)
    assert np.all(u >= box.lo[0] - 1e-9) and np.all(u <= box.hi[0] + 1e-9)


def test_torso_control_is_a_third_ss_control_that_the_data_and_run_dir_keep(explored, tmp_path):
    cfg, env, dataset, models = explored[True]
    assert dataset.ss.U == 3 and dataset.ds.U == 1 and len(dataset.ss) > 0
    # the third recorded control is the support hip rate the command carried
    from eed import kinematics
    from eed.gait.phases import SS
    from eed.learning.agent import WalkingAgent
    from eed.learning.mbrl import reset_kwargs, trial_seed
    from eed.observation import leg_slice

    agent = WalkingAgent(cfg, models, explore=False)
    seed = trial_seed(cfg, 5)
    frame = env.reset(seed=seed, **reset_kwargs(cfg, seed))
    agent.begin_trial(frame, 5)
    seen = 0
    for _ in range(60):
        command = agent.act(frame)
        assert np.all(np.abs(command) <= 6.0 + 1e-12)
        last = agent._last
        if last["phase"] == SS:
            assert last["u"].shape == (3,)
            psi_sup_dot = kinematics.task_rates_from_local(*command[leg_slice(last["support"])])[1]
            assert last["u"][2] == pytest.approx(psi_sup_dot)
            seen += 1
        frame = env.step(command)
        rec = agent.observe(frame)
        assert rec["u"].shape == (2,)  # the step log keeps the swing controls (its documented layout)
        if env.termination(frame) is not None:
            break
    assert seen > 0
    # a run directory stores and reloads 3-control SS samples
    rd = RunDir(tmp_path / "run")
    rd.create(cfg)
    rd.save_trial(0, {**dataset.ds.to_arrays("ds"), **dataset.ss.to_arrays("ss")},
                  {"trial": 0, "samples_s": 0.0, "distance_m": 0.0, "success": False, "reason": "test"})
    back = rd.load_dataset(dataset.D, U_ss=3)
    np.testing.assert_array_equal(back.ss.arrays()[1], dataset.ss.arrays()[1])
    with pytest.raises(ValueError):
        rd.load_dataset(dataset.D)  # 2-control buffers refuse 3-control samples


def test_lookahead_option_is_validated_and_off_by_default():
    assert LearnConfig().ds_lookahead == 0 and LearnConfig().planned_phases() == ("DS", "SS")
    assert LearnConfig(plan_phases="ds").planned_phases() == ("DS",)
    for bad in (dict(ds_lookahead=-1), dict(ds_lookahead=81), dict(ds_lookahead=2.5),
                dict(ds_lookahead=16, plan_phases="ss")):
        with pytest.raises(ValueError):
            LearnConfig(**bad)
    on = LearnConfig(ds_lookahead=16, plan_phases="ds")
    assert LearnConfig.from_json(on.to_json()) == on
    assert (LearnConfig().look_risk, LearnConfig().look_width) == (0.0, 1.0)
    for bad in (dict(look_risk=-0.5), dict(look_risk=float("inf")), dict(look_width=0.5), dict(look_width=6.0),
                dict(look_risk=1.0, ds_lookahead=0), dict(look_width=2.0, ds_lookahead=0)):
        with pytest.raises(ValueError):
            LearnConfig(**{"ds_lookahead": 16, "plan_phases": "ds", **bad})
    wide = LearnConfig(ds_lookahead=16, plan_phases="ds", look_risk=1.0, look_width=2.0)
    assert LearnConfig.from_json(wide.to_json()) == wide


def test_lookahead_run_learns_saves_and_uses_its_kick_model(tmp_path):
    """A short L14 run: the lookahead model is fitted from the trial logs, saved, reloaded, and its
    choice is the DS kick of an evaluation step (SS stays u* with plan_phases 'ds')."""
    from eed.gait.phases import DS, SS
    from eed.learning.agent import LOOK, WalkingAgent
    from eed.learning.cli_evaluate import load_models
    from eed.learning.mbrl import Learner, lookahead_data, make_env, reset_kwargs, trial_seed
    from eed.model.lookahead import LookaheadModel

    cfg = LearnConfig(samples_s=8.0, seed=3, max_trial_s=4.0, ds_lookahead=6, plan_phases="ds")
    rd = RunDir(tmp_path / "run")
    learner = Learner(cfg, rd, progress=False)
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
    models = load_models(rd)
    assert set(models) >= {"DS", "SS", LOOK} and models[LOOK].H == 6
    env = make_env(cfg)
    calls = []
    choose = models[LOOK].choose

    def spy(x, lo, hi, risk=0.0):
        calls.append((lo, hi, choose(x, lo, hi, risk), risk))
        return calls[-1][2]

    models[LOOK].choose = spy
    agent = WalkingAgent(cfg, models, explore=False)
    seed = trial_seed(cfg, 7)
    frame = env.reset(seed=seed, **reset_kwargs(cfg, seed))
    agent.begin_trial(frame, 7)
    sources = {DS: set(), SS: set()}
    for _ in range(80):
        command = agent.act(frame)
        last = agent._last
        sources[last["phase"]].add(last["source"])
        if last["phase"] == DS:  # the commanded kick is the model's choice, inside the step's box
            lo, hi, chosen, _ = calls[-1]
            assert lo <= chosen <= hi and last["u"][0] == pytest.approx(chosen, abs=1e-9)
        frame = env.step(command)
        agent.observe(frame)
        if env.termination(frame) is not None:
            break
    assert sources[DS] == {"plan"} and sources[SS] == {"u*"}
    # L15: with look_width 2 the kick is searched in u* +- 2 delta (inside the actuator range), with
    # the configured risk; the paper's box u* +- delta lies inside it
    wide_cfg = dataclasses.replace(cfg, look_width=2.0, look_risk=1.0)
    calls.clear()
    agent = WalkingAgent(wide_cfg, models, explore=False)
    frame = env.reset(seed=seed, **reset_kwargs(cfg, seed))
    agent.begin_trial(frame, 7)
    for _ in range(80):
        command = agent.act(frame)
        if agent._last["phase"] == DS:
            break
        frame = env.step(command)
        agent.observe(frame)
    lo, hi, chosen, risk = calls[-1]
    _, x, rate, phi_act = agent.measured(frame, agent.tracker.state)
    paper = agent._problem(DS, x, rate, "state-aware", 1, phi_act).box
    assert risk == 1.0 and lo <= paper.lo[0, 0] and paper.hi[0, 0] <= hi
    assert hi - lo > 1.5 * (paper.hi[0, 0] - paper.lo[0, 0]) and lo <= chosen <= hi


def test_ustar_kick_offset_shifts_only_the_no_pmpc_ds_kick(monkeypatch):
    """Ablation L16: with control_space 'none' the DS kick is u* + c_k delta clipped into the state-aware
    box (widened to u* +- |c_k| delta when |c_k| > 1); SS controls stay u*; offset 0 is the paper's No
    pMPC; other control spaces refuse it."""
    from eed.gait import controller
    from eed.gait.phases import DS
    from eed.learning.agent import WalkingAgent
    from eed.learning.mbrl import make_env, reset_kwargs, trial_seed

    assert LearnConfig().ustar_kick_offset == 0.0
    for bad in (dict(ustar_kick_offset=0.5), dict(control_space="none", ustar_kick_offset=5.5),
                dict(control_space="none", ustar_kick_offset=float("nan"))):
        with pytest.raises(ValueError):
            LearnConfig(**bad)
    base = LearnConfig(control_space="none", seed=4, max_trial_s=3.0)
    soft = dataclasses.replace(base, ustar_kick_offset=1.0)
    assert LearnConfig.from_json(soft.to_json()) == soft
    seen = []
    real = controller.control
    monkeypatch.setattr(controller, "control", lambda frame, gp, u, **kw: (seen.append(np.array(u)),
                                                                           real(frame, gp, u, **kw))[1])
    env = make_env(soft)
    seed = trial_seed(soft, 1)
    frame = env.reset(seed=seed, **reset_kwargs(soft, seed))
    wider = dataclasses.replace(base, ustar_kick_offset=2.0)
    shifted, paper, beyond = WalkingAgent(soft), WalkingAgent(base), WalkingAgent(wider)
    for ag in (shifted, paper, beyond):
        ag.begin_trial(frame, 1)
    phases, moved, past = set(), 0, 0
    for _ in range(60):      # both agents read the same frames; the shifted one drives the replica
        command = shifted.act(frame)
        u_soft = seen[-1]
        paper.act(frame)
        u_paper = seen[-1]
        beyond.act(frame)
        u_beyond = seen[-1]
        gp = shifted.tracker.state
        assert paper.tracker.state == gp
        phases.add(gp.phase)
        if gp.phase == DS:
            _, x, rate, phi_act = shifted.measured(frame, gp)
            box = shifted._box(DS, x, rate, "state-aware", phi_act)
            expect = np.clip(u_paper + shifted.delta, box.lo[0], box.hi[0])
            np.testing.assert_allclose(u_soft, expect, atol=1e-12)
            assert u_soft[0] >= u_paper[0]
            moved += u_soft[0] > u_paper[0] + 0.5 * shifted.delta
            wide = beyond._box(DS, x, rate, "state-aware", phi_act, 2.0)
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


def test_look_explore_draws_uniform_kicks_in_learning_trials_only(tmp_path):
    """Option L17: with probability epsilon a learning trial's DS kick is uniform in the state-aware
    box instead of the lookahead model's choice; evaluation trials never explore; it needs L14."""
    from eed.gait.phases import DS, SS
    from eed.learning.agent import WalkingAgent
    from eed.learning.cli_evaluate import load_models
    from eed.learning.mbrl import Learner, make_env, reset_kwargs, trial_seed

    for bad in (dict(look_explore=0.3), dict(ds_lookahead=16, plan_phases="ds", look_explore=1.5)):
        with pytest.raises(ValueError):
            LearnConfig(**bad)
    cfg = LearnConfig(samples_s=6.0, seed=5, max_trial_s=4.0, ds_lookahead=6, plan_phases="ds")
    rd = RunDir(tmp_path / "run")
    Learner(cfg, rd, progress=False).run_one()
    models = load_models(rd)
    env = make_env(cfg)

    def walk(config, explore):
        seed = trial_seed(config, 3)
        frame = env.reset(seed=seed, **reset_kwargs(config, seed))
        agent = WalkingAgent(config, models, explore=explore)
        agent.begin_trial(frame, 3)
        sources, kicks = {DS: [], SS: []}, []
        for _ in range(80):
            command = agent.act(frame)
            last = agent._last
            sources[last["phase"]].append(last["source"])
            if last["phase"] == DS:
                _, x, rate, phi_act = agent.measured(frame, agent.tracker.state)
                box = agent._box(DS, x, rate, "state-aware", phi_act)
                kicks.append((box.lo[0][0], agent._last["u"][0], box.hi[0][0]))
            frame = env.step(command)
            agent.observe(frame)
            if env.termination(frame) is not None:
                break
        return sources, kicks

    always = dataclasses.replace(cfg, look_explore=1.0)
    sources, kicks = walk(always, explore=True)
    assert sources[DS] and set(sources[DS]) == {"explore"} and set(sources[SS]) == {"u*"}
    assert len({round(u, 9) for _, u, _ in kicks}) > 1           # drawn, not one fixed kick
    for lo, u, hi in kicks:
        assert lo - 1e-6 <= u <= hi + 1e-6
    sources, _ = walk(always, explore=False)
    assert sources[DS] and set(sources[DS]) == {"plan"}
    sources, _ = walk(cfg, explore=True)
    assert "explore" not in sources[DS]
