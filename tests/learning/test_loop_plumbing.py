"""The MBRL loop's plumbing: config validation, sample buffers, the run directory (atomic files,
crash recovery, resume), termination, and a short end-to-end run."""

import json
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from eed.learning.config import LearnConfig
from eed.learning.dataset import Dataset, PhaseBuffer
from eed.learning.rundir import RunDir
from eed.learning.trial import log_arrays, termination


def test_config_validation_and_speed_schedule():
    with pytest.raises(ValueError):
        LearnConfig(state="nine")
    with pytest.raises(ValueError):
        LearnConfig(speed="fast")
    with pytest.raises(ValueError):
        LearnConfig(samples_s=0)
    c = LearnConfig(speed="alternating")
    assert [c.speed_at(d) for d in (0.0, 4.9, 5.0, 9.9, 10.0)] == [0.3, 0.3, 0.7, 0.7, 0.3]
    assert LearnConfig(speed="0.7").speed_at(12.0) == 0.7
    assert LearnConfig.from_json(c.to_json()) == c
    with pytest.raises(ValueError):
        LearnConfig.from_json(json.dumps({"warp": 9}))


def test_the_agents_gait_follows_the_speed_schedule_and_is_reused_while_it_holds():
    from eed.learning.agent import WalkingAgent
    from eed.params import GaitParams

    agent = WalkingAgent(LearnConfig(speed="alternating"))
    first = agent.gait
    assert first.v_p == 0.3 and agent.gait is first  # asked for several times per step: one object
    agent.distance = 5.5
    assert agent.gait.v_p == 0.7 and agent.gait == GaitParams().with_speed(0.7)
    agent.distance = 10.2
    assert agent.gait.v_p == 0.3 and agent.gait == first
    agent.gait_base = GaitParams(theta_stride=0.4)  # a new base gait is seen at once
    assert agent.gait.theta_stride == 0.4 and agent.gait.v_p == 0.3


def test_phase_buffer_shapes_and_crossing_filter():
    b = PhaseBuffer(D=3, U=1)
    b.add(np.zeros(3), [0.5], np.ones(3), crossed=False, trial=0)
    b.add(np.ones(3), [0.1], np.zeros(3), crossed=True, trial=0)
    X, U, Xn = b.arrays()
    assert X.shape == (2, 3) and U.shape == (2, 1) and len(b) == 2
    assert b.arrays(include_crossed=False)[0].shape == (1, 3)
    with pytest.raises(ValueError):
        b.add(np.zeros(2), [0.0], np.zeros(3), False, 0)
    with pytest.raises(ValueError):
        b.add(np.zeros(3), [np.nan], np.zeros(3), False, 0)
    c = PhaseBuffer(D=3, U=1)
    c.extend_from(b.to_arrays("ds"), "ds")
    np.testing.assert_array_equal(c.arrays()[0], X)
    assert c.crossed == [False, True]


def test_rundir_round_trip_and_refuses_to_overwrite(tmp_path):
    rd = RunDir(tmp_path / "run")
    cfg = LearnConfig(samples_s=5.0)
    rd.create(cfg)
    with pytest.raises(FileExistsError):
        rd.create(cfg)
    ds = Dataset(9)
    ds.ss.add(np.arange(9.0), [0.1, 0.2], np.arange(9.0) + 1, False, 0)
    rd.save_trial(0, {**ds.ds.to_arrays("ds"), **ds.ss.to_arrays("ss"),
                      **log_arrays({"t": [0.025]})}, {"samples_s": 0.025, "success": False})
    back = rd.load_dataset(9)
    assert len(back.ss) == 1 and len(back.ds) == 0
    np.testing.assert_array_equal(back.ss.arrays()[2][0], np.arange(9.0) + 1)
    assert rd.config() == cfg and rd.metrics()[0]["trial"] == 0
    # a torn last line (a crash while appending) is ignored
    with open(rd.path / "metrics.jsonl", "a") as fh:
        fh.write('{"trial": 1, "samp')
    assert len(rd.metrics()) == 1


def test_partial_trial_is_adopted(tmp_path):
    rd = RunDir(tmp_path / "run")
    rd.create(LearnConfig())
    ds = Dataset(9)
    for i in range(3):
        ds.ds.add(np.full(9, i), [0.0], np.full(9, i + 1.0), False, 0)
    rd.save_partial({**ds.ds.to_arrays("ds"), **ds.ss.to_arrays("ss"), **log_arrays({"t": [0, 1, 2]})})
    assert rd.adopt_partial() and not (rd.trials / "partial.npz").exists()
    assert len(rd.load_dataset(9).ds) == 3 and rd.metrics()[-1]["reason"] == "interrupted"
    assert not rd.adopt_partial()


def test_termination_conditions_sec3d():
    assert termination(1.0, 0.35, 0.0, 20.0) == "fall"
    assert termination(1.0, 0.45, -0.75, 20.0) == "back"
    assert termination(20.0, 0.45, 0.3, 20.0) == "target"
    assert termination(5.0, 0.45, 0.3, 20.0) is None
    assert termination(5.0, float("nan"), 0.3, 20.0) == "fall"


def test_log_arrays_pads_ragged_records():
    out = log_arrays({"a": [1.0, 2.0], "b": [[1.0, 2.0], [3.0]]})
    assert out["log_a"].shape == (2,) and out["log_b"].shape == (2, 2)
    assert np.isnan(out["log_b"][1, 1])


class _Interrupting:
    """Wraps the replica and raises KeyboardInterrupt (Ctrl-C) at a given step."""

    def __init__(self, env, at: int):
        self.env, self.at, self.n = env, at, 0

    def reset(self, **kw):
        return self.env.reset(**kw)

    def step(self, u):
        self.n += 1
        if self.n == self.at:
            raise KeyboardInterrupt
        return self.env.step(u)

    @property
    def distance(self):
        return self.env.distance


@pytest.mark.smoke
def test_short_learning_run_saves_everything_and_resumes_after_ctrl_c(tmp_path):
    from eed.learning.mbrl import Learner, make_env

    cfg = LearnConfig(samples_s=1.0, seed=3, max_trial_s=5.0)
    out = RunDir(tmp_path / "run")
    env = make_env(cfg)
    learner = Learner(cfg, out, env=_Interrupting(env, at=6), progress=False)
    with pytest.raises(KeyboardInterrupt):
        learner.run()
    assert (out.trials / "partial.npz").exists()
    resumed = Learner(cfg, out, env=env, progress=False, resume=True)
    assert len(resumed.agent.dataset) == 5          # the 5 steps before Ctrl-C were kept
    summary = resumed.run()
    assert summary["samples_s"] >= 1.0
    assert len(out.trial_files()) == len(summary["trials"]) >= 2
    assert set(summary["evaluation"]) >= {"success", "distance_m", "reason"}
    assert (out.models / "ss.npz").exists() or (out.models / "ds.npz").exists()


def test_trial_starts_in_single_support_when_the_rear_foot_is_unloaded():
    # Rough terrain: after settling the rear (left) foot may hang over a lower tile (L10).
    from eed import kinematics
    from eed.learning.agent import WalkingAgent
    from eed.observation import SensorFrame
    from eed.params import DEG

    t1r, t2r = kinematics.local_from_task(14 * DEG, 14 * DEG)
    t1f, t2f = kinematics.local_from_task(14 * DEG, -14 * DEG)
    frame = SensorFrame(t=0.0, theta_act=np.array([t1r, t2r, t1f, t2f]), theta_spr=np.zeros(4),
                        theta_act_dot=np.zeros(4), theta_spr_dot=np.zeros(4), theta_T=0.0,
                        theta_T_dot=0.0, F_foot=np.array([0.0, 110.0]))
    agent = WalkingAgent(LearnConfig())
    agent.begin_trial(frame, trial=0)
    assert agent.tracker.phase == "SS" and agent.tracker.support == 1
    frame2 = SensorFrame(**{**frame.__dict__, "F_foot": np.array([60.0, 50.0])})
    agent.begin_trial(frame2, trial=1)
    assert agent.tracker.phase == "DS" and agent.tracker.support == 0  # the rear leg supports in DS
    command = agent.act(frame2)
    assert command.shape == (4,) and np.all(np.abs(command) <= 6.0)


class _SendsEarly:
    """A replica with a real-time link's ``send_now``: records the order of sends, plans and steps."""

    def __init__(self, env, events):
        self.env, self.events, self._sent = env, events, None

    def reset(self, **kw):
        return self.env.reset(**kw)

    def send_now(self, u):
        self.events.append("send")
        self._sent = np.array(u, dtype=float)
        return self._sent

    def step(self, u):
        np.testing.assert_array_equal(u, self._sent)  # the step applies what was sent
        self.events.append("step")
        return self.env.step(u)

    @property
    def distance(self):
        return self.env.distance


def _agent_after_one_trial(**agent_options):
    """``(cfg, env, agent)``: an agent with models fitted on one 3 s exploration trial of the replica."""
    from eed.learning.agent import WalkingAgent
    from eed.learning.mbrl import fit_models, make_env
    from eed.learning.starts import reset_kwargs, trial_seed
    from eed.learning.trial import run_trial

    cfg = LearnConfig(samples_s=3.0, seed=1, max_trial_s=3.0)
    env = make_env(cfg)
    explorer = WalkingAgent(cfg)
    run_trial(env, explorer, trial=0, seed=trial_seed(cfg, 0), target_distance=20.0, max_steps=120,
              reset_kwargs=reset_kwargs(cfg, trial_seed(cfg, 0)))
    return cfg, env, WalkingAgent(cfg, fit_models(explorer.dataset, cfg), explore=False, **agent_options)


def test_a_robot_with_send_now_gets_the_command_before_the_ahead_plan():
    from eed.learning.starts import reset_kwargs, trial_seed
    from eed.learning.trial import run_trial

    cfg, env, agent = _agent_after_one_trial()
    events = []
    start = agent.ahead.start
    agent.ahead.start = lambda job: (events.append("plan"), start(job))[1]
    run_trial(_SendsEarly(env, events), agent, trial=1, seed=trial_seed(cfg, 1), target_distance=20.0,
              max_steps=40, reset_kwargs=reset_kwargs(cfg, trial_seed(cfg, 1)))
    assert events.count("plan") > 10
    # every step: send, then (if this phase plans) the ahead plan, then the step
    for i, e in enumerate(events):
        if e == "plan":
            assert events[i - 1] == "send" and events[i + 1] == "step"
    assert events.count("send") == events.count("step")


class _DueNow(_SendsEarly):
    """The same, and its next frame is already due: ``plan_until`` is in the past."""

    def plan_until(self):
        self.events.append("until")
        return time.monotonic() - 1.0


def test_a_robot_with_plan_until_bounds_the_ahead_plan():
    from eed.learning.ahead import planner_options
    from eed.learning.starts import reset_kwargs, trial_seed
    from eed.learning.trial import run_trial

    cfg, env, agent = _agent_after_one_trial(pmpc_options=planner_options(False))  # no deadline of its own
    plans = []
    for planner in agent.planners.values():
        def wrapped(*a, _plan=planner.plan, **k):
            r = _plan(*a, **k)
            plans.append((k.get("until"), r.evaluations, r.status))
            return r
        planner.plan = wrapped
    events = []
    run_trial(_DueNow(env, events), agent, trial=1, seed=trial_seed(cfg, 1), target_distance=20.0,
              max_steps=40, reset_kwargs=reset_kwargs(cfg, trial_seed(cfg, 1)))
    assert len(plans) > 10 and events.count("until") == len(plans)
    # due already: one evaluation (the plan always has a point), then the deadline stops it (unless
    # L-BFGS-B ends by itself after the first one)
    assert all(until is not None and n == 1 for until, n, _ in plans), plans[:5]
    assert sum(status == "deadline" for _, _, status in plans) > 0


def test_background_partial_write_skips_while_busy_and_never_outlives_the_trial(tmp_path):
    import threading

    rd = RunDir(tmp_path / "run")
    rd.create(LearnConfig(samples_s=5.0))
    gate, calls = threading.Event(), []

    def slow_build():
        calls.append("build")
        gate.wait(5.0)
        return {"log_t": np.arange(3.0)}

    assert rd.save_partial_async(slow_build) is True
    assert rd.save_partial_async(lambda: {"log_t": np.arange(9.0)}) is False  # busy: skipped
    assert not (rd.trials / "partial.npz").exists()
    gate.set()
    # save_trial waits for the running write, then removes partial.npz: no stale partial remains
    rd.save_trial(0, {"log_t": np.arange(4.0)}, {"samples_s": 0.1, "distance_m": 0.0,
                                                 "success": False, "reason": "fall"})
    assert calls == ["build"] and not (rd.trials / "partial.npz").exists()
    assert rd.adopt_partial() is False
    # a failing build is reported, not raised into the run
    assert rd.save_partial_async(lambda: 1 / 0) is True
    rd.wait_writes()
    assert not (rd.trials / "partial.npz").exists()


def test_the_agent_measures_a_frame_once_per_step_unless_the_support_leg_changes(monkeypatch):
    """observe() measures the next frame with the step's support leg; act() on that frame, and the
    termination check, take it from there; only a phase switch that swaps the support leg (DS -> SS)
    measures the frame again, with the new support leg."""
    from eed.learning import agent as agent_module
    from eed.learning.mbrl import make_env
    from eed.learning.starts import reset_kwargs, trial_seed
    from eed.states import measure

    cfg = LearnConfig(seed=0, control_space="none")
    env = make_env(cfg)
    calls = []
    monkeypatch.setattr(agent_module, "measure", lambda f, s, r: (calls.append(s), measure(f, s, r))[1])
    agent = agent_module.WalkingAgent(cfg, explore=False)
    frame = env.reset(seed=trial_seed(cfg, 0), **reset_kwargs(cfg, trial_seed(cfg, 0)))
    agent.begin_trial(frame, 0)
    calls.clear()
    swaps = 0
    for _ in range(120):
        before = agent.tracker.state.support
        n0 = len(calls)
        command = agent.act(frame)
        swapped = agent.tracker.state.support != before
        swaps += swapped
        frame = env.step(command)
        agent.observe(frame)
        P_z, _ = agent.com_from_support(frame)
        assert P_z == measure(frame, agent.tracker.state.support).P_z
        # the first step measures its frame; then one measurement per step, two where the support swapped
        expected = 2 if n0 == 0 else 1 + swapped
        assert len(calls) - n0 == expected, (len(calls) - n0, swapped)
    assert swaps >= 2


class _RealTime(_SendsEarly):
    """The same, asking for the plan on a helper thread, and its next frame one period later, as on a
    robot (the plan has that long)."""

    plan_in_background = True

    def step(self, u):
        time.sleep(0.025)
        return super().step(u)


def test_a_background_plan_that_fails_stops_the_loop_and_is_not_lost():
    from eed.learning.starts import reset_kwargs, trial_seed
    from eed.learning.trial import run_trial

    cfg, env, agent = _agent_after_one_trial()
    for planner in agent.planners.values():
        def broken(*a, **k):
            raise ZeroDivisionError("a bug in the planner")
        planner.plan = broken
    with pytest.raises(RuntimeError, match="background ahead plan failed") as info:
        run_trial(_RealTime(env, []), agent, trial=1, seed=trial_seed(cfg, 1), target_distance=20.0,
                  max_steps=40, reset_kwargs=reset_kwargs(cfg, trial_seed(cfg, 1)))
    assert isinstance(info.value.__cause__, ZeroDivisionError)
    agent.close()  # the failure was raised once, in the loop, not again here


def test_background_plans_are_finished_before_the_next_trial_and_used_when_ready():
    from eed.learning.starts import reset_kwargs, trial_seed
    from eed.learning.trial import run_trial

    cfg, env, agent = _agent_after_one_trial()
    r = run_trial(_RealTime(env, []), agent, trial=1, seed=trial_seed(cfg, 1), target_distance=20.0,
                  max_steps=40, reset_kwargs=reset_kwargs(cfg, trial_seed(cfg, 1)))
    assert agent.plan_in_background and len(r.log["plan_late"]) == r.steps
    # the steps whose plan was done used it, and a late one never
    used = [s == 0 for s in r.log["source"]]
    assert sum(used) > 10 and not any(u and late for u, late in zip(used, r.log["plan_late"]))
    assert sum(r.log["plan_late"]) == agent.plans_late
    agent.begin_trial(env.reset(seed=5), trial=2)  # waits for the last plan of trial 1
    assert agent.ahead._job is None and agent.ahead._pool._work_queue.empty()
    agent.close()
    assert agent.ahead._pool is None


def test_a_late_background_plan_is_logged_with_its_wait_and_run_time_once_it_has_ended():
    import concurrent.futures

    from eed.learning.ahead import Plan, ThreadedAhead

    _late_plan_fields = ThreadedAhead().record
    assert _late_plan_fields(None) == {"plan_late": False, "late_plan_wait_ms": pytest.approx(np.nan, nan_ok=True),
                                       "late_plan_ms": pytest.approx(np.nan, nan_ok=True), "late_plan_evals": -1}
    running = concurrent.futures.Future()
    f = _late_plan_fields(running)
    assert f["plan_late"] and np.isnan(f["late_plan_ms"]) and f["late_plan_evals"] == -1
    done = concurrent.futures.Future()
    done.set_result(Plan(phase="SS", support=0, u=np.zeros(2), means=np.zeros((4, 9)), covs=np.zeros((4, 9, 9)),
                             hit_bound=False, evaluations=7, elapsed=0.031, waited=0.004))
    f = _late_plan_fields(done)
    assert f == {"plan_late": True, "late_plan_wait_ms": pytest.approx(4.0), "late_plan_ms": pytest.approx(31.0),
                 "late_plan_evals": 7}
    cancelled = concurrent.futures.Future()
    cancelled.cancel()
    assert np.isnan(_late_plan_fields(cancelled)["late_plan_ms"])


def test_a_late_background_plan_that_fails_is_raised_at_a_later_step():
    from eed.learning.starts import reset_kwargs, trial_seed
    from eed.learning.trial import run_trial

    cfg, env, agent = _agent_after_one_trial()
    calls = []
    for planner in agent.planners.values():
        def late_then_broken(*a, _plan=planner.plan, **k):
            calls.append(1)
            if len(calls) == 1:
                time.sleep(0.060)  # not done by the next step (25 ms): left running, not waited for
                raise ZeroDivisionError("a bug in the planner, found late")
            return _plan(*a, **k)
        planner.plan = late_then_broken
    with pytest.raises(RuntimeError, match="background ahead plan failed") as info:
        run_trial(_RealTime(env, []), agent, trial=1, seed=trial_seed(cfg, 1), target_distance=20.0,
                  max_steps=40, reset_kwargs=reset_kwargs(cfg, trial_seed(cfg, 1)))
    assert isinstance(info.value.__cause__, ZeroDivisionError) and agent.plans_late >= 1
    agent.close()  # raised once, in the loop; not again


class _Deferred:
    """An executor that only records what it is given (the test runs it later, by hand)."""

    def __init__(self):
        self.calls = []

    def submit(self, fn, *args, **kwargs):
        import concurrent.futures

        self.calls.append((fn, args, kwargs))
        return concurrent.futures.Future()


def test_a_background_plan_uses_the_gait_of_its_step_even_if_the_distance_changes_before_it_runs():
    import dataclasses

    from eed.learning.starts import reset_kwargs, trial_seed

    cfg, env, agent = _agent_after_one_trial()
    agent.config = dataclasses.replace(cfg, speed="alternating")  # 0.3 m/s below 5 m, 0.7 from 5 m
    frame = env.reset(seed=trial_seed(cfg, 1), **reset_kwargs(cfg, trial_seed(cfg, 1)))
    agent.begin_trial(frame, 1)
    agent.plan_in_background = True
    pool = _Deferred()
    agent.ahead._executor = lambda: pool
    gaits = []
    problem = agent._horizon_problem
    agent._horizon_problem = lambda s, mu: (gaits.append(s.gait), problem(s, mu))[1]
    for _ in range(200):  # until a step plans (the first DS step has no plan: u* until one exists)
        command = agent.act(frame)
        if pool.calls:
            break
        frame = env.step(command)
        agent.observe(frame)
    assert pool.calls, "no step planned"
    agent.distance = 7.0  # the loop moves on (alternating v_p: 0.7 m/s now) before the plan runs
    fn, args, kwargs = pool.calls[0]
    fn(*args, **kwargs)
    assert gaits and gaits[-1].v_p == 0.3


@settings(max_examples=30)
@given(st.lists(st.floats(-50.0, 50.0, allow_nan=False), min_size=20, max_size=20))
def test_frame_vector_round_trips(values):
    from eed.observation import frame_from_vector, frame_vector

    v = np.array(values)
    frame = frame_from_vector(v, t=1.25)
    np.testing.assert_array_equal(frame_vector(frame), v)
    assert frame.t == 1.25
    with pytest.raises(ValueError):
        frame_from_vector(v[:19])
