"""HardwareEnv: the learning loop's reset/step/distance over a Robot behind the safety layer."""

import math
import sys
import time

import numpy as np
import pytest

from eed.observation import SensorFrame
from eed.params import DEG
from hardware import protocol as P
from hardware.emulator import Emulator, StandInDynamics
from hardware.interface import BoomParams
from hardware.learning import HardwareEnv
from hardware.local import InProcessRobot
from hardware.log import TrialLog, read_log
from hardware.safety import SafeRobot


class Conveyor(StandInDynamics):
    """Stand-in test double whose hip travels forward at a constant 2 m/s (it does not walk)."""

    speed = 2.0

    def step(self, u):
        frame = super().step(u)
        self.x += self.speed * self.robot.dt
        return self.frame()


class Drifter(StandInDynamics):
    """Stand-in test double whose theta1 L creeps past its lower limit (36.5 deg) whatever it is told."""

    def step(self, u):
        super().step(u)
        self.theta_act[0] -= 2.0 * DEG
        return self.frame()


def env_over(replica, log=None, seed=0):
    return HardwareEnv(SafeRobot(InProcessRobot(Emulator(replica, seed=seed))), log=log)


def test_distance_is_boom_radius_times_accumulated_imu_yaw_across_the_wrap():
    env = env_over(Conveyor())
    first = env.reset(seed=1)
    assert isinstance(first, SensorFrame) and env.distance == 0.0
    r = BoomParams().radius
    crossed = False
    for k in range(1, 171):                 # 4.25 s at 2 m/s: 8.5 m, i.e. 279 deg of boom
        frame = env.step(np.zeros(4))
        true_x = frame.extras["boom_angle"] * r
        crossed |= frame.extras["imu_yaw"] < 0 < true_x   # the IMU heading wrapped past +pi
        assert env.distance == pytest.approx(true_x, abs=0.01)  # IMU yaw noise 1 mrad -> ~2 mm
    assert crossed
    assert env.distance == pytest.approx(8.5, abs=0.02)
    assert env.distance >= BoomParams().target_distance  # the 270 deg success criterion (Sec. V-B)


def test_joint_limit_ends_the_trial_holds_and_is_logged(tmp_path):
    log = TrialLog(tmp_path / "trial.eedlog", meta={"test": True})
    env = env_over(Drifter(), log=log)
    env.reset(seed=2)
    ends = []
    for _ in range(60):
        env.step(np.full(4, 0.5))
        ends.append(env.trial_end)
    env.end_trial(env.trial_end or "timeout")
    env.close()
    assert ends[0] is None and ends[-1] == "joint_limit"
    first_end = ends.index("joint_limit")
    c = read_log(tmp_path / "trial.eedlog")
    cmds = c.of_kind("command")
    assert len(cmds) == 60 and len(c.of_kind("sensor")) == 61 and len(c.of_kind("timing")) == 60
    assert all(np.all(r["u_sent"] == 0.5) for r in cmds[:first_end + 1])
    assert all(np.all(r["u_sent"] == 0.0) for r in cmds[first_end + 1:])
    assert [e["name"] for e in c.of_kind("event")] == ["joint_limit"]
    assert c.of_kind("trial_end")[0]["reason"] == "joint_limit"


def test_reset_refuses_what_a_robot_cannot_do():
    env = env_over(StandInDynamics())
    with pytest.raises(ValueError):
        env.reset(seed=0, initial_pose="crouch")
    with pytest.raises(TypeError):
        HardwareEnv(InProcessRobot(Emulator(StandInDynamics())))  # not behind the safety layer


def test_the_learning_loop_runs_unchanged_on_the_emulated_robot():
    """One exploration trial of eed.learning's run_trial on (a) the replica directly and (b) the same
    replica behind the wire format and the safety layer, with the emulator's noise switched off and
    48-bit encoders: the loop code is the same and so are the commands, step for step."""
    trial = pytest.importorskip("eed.learning.trial")
    from eed.learning.agent import WalkingAgent
    from eed.learning.config import LearnConfig
    from eed.sim.env import WalkerEnv

    from hardware.emulator import EmulatorParams, SimReplica

    config = LearnConfig(samples_s=2.0, target_distance=8.23)
    direct = trial.run_trial(WalkerEnv(), WalkingAgent(config), trial=0, seed=0,
                             target_distance=8.23, max_steps=40)
    ideal = EmulatorParams(encoder_bits=48, velocity_noise=0.0, imu_pitch_noise=0.0, imu_rate_noise=0.0,
                           imu_yaw_noise=0.0, force_noise=0.0)
    env = HardwareEnv(SafeRobot(InProcessRobot(Emulator(SimReplica(), params=ideal, seed=0))))
    wired = trial.run_trial(env, WalkingAgent(config), trial=0, seed=0, target_distance=8.23,
                            max_steps=40)
    # the trials may end at different steps by design: run_trial judges a simulator's fall from its
    # true hip state, a robot's from the support-leg CoM estimate (Table I); until then they agree
    n = min(wired.steps, direct.steps)
    assert n >= 10
    np.testing.assert_allclose(np.asarray(wired.log["command"][:n]), np.asarray(direct.log["command"][:n]),
                               atol=1e-6)
    np.testing.assert_allclose(wired.log["distance"][:n], direct.log["distance"][:n], atol=1e-6)  # boom yaw vs hip x
    assert env.robot.counts["zero_trial_ended"] == 0 and env.robot.trial_end is None


def test_planner_outputs_go_into_the_trial_log(tmp_path):
    log = TrialLog(tmp_path / "p.eedlog")
    env = env_over(StandInDynamics(), log=log)
    env.reset(seed=0)
    env.step(np.zeros(4))
    env.log_step({"x": np.arange(9.0), "plan_ms": 3.5, "pred_E_mean": np.full(4, np.nan), "qpos": np.ones(11)})
    env.close()
    rec = read_log(tmp_path / "p.eedlog").of_kind("planner")[0]
    assert rec["seq"] == env.frame.seq and rec["plan_ms"] == 3.5
    assert rec["x"].tolist() == list(range(9)) and np.all(np.isnan(rec["pred_E_mean"]))
    assert "qpos" not in rec


def test_each_trial_start_logs_where_the_first_frames_time_went(tmp_path):
    log = TrialLog(tmp_path / "r.eedlog")
    env = env_over(StandInDynamics(), log=log)
    for seed in (0, 1):
        env.reset(seed=seed)
        env.step(np.zeros(4))
    env.reset(seed=2)
    env.step(np.zeros(4))
    env.step(np.zeros(4))  # a later step has no such fields
    env.close()
    timing = read_log(tmp_path / "r.eedlog").of_kind("timing")
    ready = [r for r in timing if "arrival_to_started" in r]
    assert len(timing) == 4 and len(ready) == 3 and "arrival_to_started" not in timing[-1]
    for r in ready:  # from the first frame's arrival to start_trial returning, then to the end of reset
        assert 0.0 <= r["arrival_to_started"] < 5.0 and 0.0 <= r["started_to_ready"] < 5.0


def test_after_an_estop_the_next_trial_waits_for_the_operator():
    import threading

    env = env_over(StandInDynamics())
    env.reset(seed=0)
    env.robot.switch.trigger("viser")              # the hook a viser button calls
    env.step(np.ones(4))
    assert env.trial_end == "estop"
    timer = threading.Timer(0.15, env.robot.switch.clear)  # the operator re-arms ('r')
    timer.start()
    t0 = time.monotonic()
    frame = env.reset(seed=1)
    waited = time.monotonic() - t0
    assert 0.1 < waited < 2.0 and env.trial_end is None and env.trial == 2
    assert frame.extras["u_applied"].tolist() == [0.0] * 4
    env.robot.switch.request_quit()                # 'q': the run stops at the next reset
    with pytest.raises(KeyboardInterrupt):
        env.reset(seed=2)


def test_log_summary_counts_steps_deadlines_and_trial_ends(tmp_path):
    from hardware.log import summary

    log = TrialLog(tmp_path / "s.eedlog")
    env = env_over(Drifter(), log=log)
    env.reset(seed=0)
    for k in range(30):
        if k == 5:
            time.sleep(0.03)                       # one slow controller step: a deadline miss
        env.step(np.zeros(4))
    env.end_trial(env.trial_end or "timeout")
    env.close()
    out = summary(read_log(tmp_path / "s.eedlog"))
    assert out["steps"] == 30 and out["trials"] == 1 and out["deadline_misses"] >= 1
    assert out["trial_ends"] == {"joint_limit": 1} and out["events"] == {"joint_limit": 1}
    assert out["compute_ms_max"] >= 30.0 > out["compute_ms_median"]


def test_a_trial_can_start_moving_as_the_learning_loop_asks():
    """eed.learning starts trials at the DS entry speed (its interpretation L1): the RESET carries
    it to the emulator's replica."""
    pytest.importorskip("eed.sim.env")
    from hardware.emulator import SimReplica

    env = env_over(SimReplica(), seed=0)
    env.reset(seed=0, initial_speed=0.6)
    x0 = env.distance
    for _ in range(4):
        env.step(np.zeros(4))
    assert 0.03 < env.distance - x0 < 0.1          # ~0.6 m/s for 0.1 s, slowed by the zero command
    rest = env_over(SimReplica(), seed=0)
    rest.reset(seed=0)
    for _ in range(4):
        rest.step(np.zeros(4))
    assert abs(rest.distance) < 0.01


def test_a_steps_records_are_encoded_after_its_command_has_left(tmp_path):
    log = TrialLog(tmp_path / "s.eedlog")
    env = env_over(StandInDynamics(), log=log)
    env.reset(seed=0)
    env.step(np.zeros(4))  # reads the next frame: its command, sensor and timing records wait
    env.log_step({"x": np.arange(3.0)})
    encoded_at_send = []
    send = env.robot.send
    env.robot.send = lambda u: (encoded_at_send.append(log.records), send(u))[1]
    before = log.records
    env.send_now(np.zeros(4))  # this frame's command leaves, then its records are encoded
    assert encoded_at_send == [before] and log.records == before + 4
    env.step(np.zeros(4))  # already sent: not sent again; the new frame's records wait for close
    assert encoded_at_send == [before]
    env.close()
    kinds = [r["kind"] for r in read_log(tmp_path / "s.eedlog").records]
    assert kinds == ["trial_start", "sensor", "command", "sensor", "timing", "planner",
                     "command", "sensor", "timing"]


def test_plan_until_is_one_period_after_the_answered_frames_arrival_less_the_reserve():
    from hardware.realtime import RealtimeParams

    env = env_over(StandInDynamics())
    env.reset(seed=0)
    assert env.plan_until() is None          # no command sent yet in this run
    arrival = env.robot.frame_arrival
    env.send_now(np.zeros(4))
    assert env.plan_until() == arrival + 0.025 - RealtimeParams().plan_reserve
    env.step(np.zeros(4))
    arrival = env.robot.frame_arrival
    env.send_now(np.zeros(4))
    assert env.plan_until() == arrival + 0.025 - RealtimeParams().plan_reserve
    env.close()


class PacedLink(InProcessRobot):
    """The in-process emulator on the wall clock, as a UDP link's frames come: frame k of a trial
    arrives at its start + k/f; ``read`` sleeps until the next one is due, and a reader more than a
    period late gets the newest frame due, stamped with its arrival (``last_arrival``), the older
    ones superseded (``frames_superseded``, deadline misses for the safety layer)."""

    def __init__(self, emulator):
        super().__init__(emulator)
        self.clock = time.monotonic
        self.last_arrival = None
        self.frames_superseded = 0
        self._t0, self._k = None, 0

    def start_trial(self, seed=None, terrain="flat", initial_speed=0.0):
        self._t0, self._k = None, 0
        return super().start_trial(seed=seed, terrain=terrain, initial_speed=initial_speed)

    def read(self):
        now, dt = time.monotonic(), self.emulator.robot.dt
        if self._t0 is None:
            self._t0 = now
        newest = int((now - self._t0) / dt)
        while self._k < newest:           # the robot went on: frames the loop was too late for
            super().read()
            self._k += 1
            self.frames_superseded += 1
        due = self._t0 + self._k * dt
        if now < due:
            time.sleep(due - now)
        self._k += 1
        self.last_arrival = due
        return super().read()


def test_the_loop_does_not_wait_for_a_plan_slowed_past_the_next_frame(monkeypatch):
    """On a link with the wall clock the ahead plan runs on a helper thread: a plan slowed by 60 ms
    (2.4 periods) delays the next command in the loop's thread, and does not when planned in the
    background, where that step takes u* and counts as a late plan."""
    from eed.learning.agent import WalkingAgent
    from eed.learning.config import LearnConfig
    from eed.learning.mbrl import fit_models, make_env
    from eed.learning.starts import reset_kwargs, trial_seed
    from eed.learning.trial import run_trial

    from eed.planner import fast
    from hardware.emulator import SimReplica

    fast.warm_up()  # as eed learn does before its first trial: no compiling inside the timed trials
    cfg = LearnConfig(samples_s=3.0, seed=1, max_trial_s=3.0, target_distance=8.23)
    explorer = WalkingAgent(cfg)
    run_trial(make_env(cfg), explorer, trial=0, seed=trial_seed(cfg, 0), target_distance=8.23, max_steps=120,
              reset_kwargs=reset_kwargs(cfg, trial_seed(cfg, 0)))
    models = fit_models(explorer.dataset, cfg)

    def run(background):
        monkeypatch.setenv("EED_HW_PLAN_THREAD", "1" if background else "0")
        env = HardwareEnv(SafeRobot(PacedLink(Emulator(SimReplica(), seed=1))))
        assert env.plan_in_background is background
        agent = WalkingAgent(cfg, models, explore=False)
        slowed = []
        for planner in agent.planners.values():
            def plan(*a, _plan=planner.plan, **k):
                if len(slowed) < 4 and sum(p[1] for p in slowed) < 4 and len(agent.dataset) % 7 == 3:
                    time.sleep(0.060)  # like a slowed evaluation in the kernel, which leaves the GIL
                    slowed.append((len(agent.dataset), 1))
                return _plan(*a, **k)
            planner.plan = plan
        latencies = []
        send = env.send_now

        def send_now(u):
            out = send(u)
            latencies.append(env.robot.last_latency)
            return out
        env.send_now = send_now
        result = run_trial(env, agent, trial=1, seed=trial_seed(cfg, 1), target_distance=8.23, max_steps=60,
                           reset_kwargs=reset_kwargs(cfg, trial_seed(cfg, 1)))
        agent.close()
        env.close()
        assert None not in latencies and len(latencies) == result.steps  # one command per step
        return latencies, len(slowed), agent.plans_late, env.robot.deadline_misses, result.log

    interval = sys.getswitchinterval()
    sys.setswitchinterval(0.0005)  # as hardware.realtime.enter_realtime sets it
    try:
        lat_fg, slowed_fg, late_fg, misses_fg, log_fg = run(background=False)
        lat_bg, slowed_bg, late_bg, misses_bg, log_bg = run(background=True)
    finally:
        sys.setswitchinterval(interval)
    print(f"misses: in the loop's thread {misses_fg}, in the background {misses_bg}; late plans {late_bg}")
    assert slowed_fg >= 2 and slowed_bg >= 2
    # in the loop's thread each slowed plan passes the next frame: its command is late or the frame
    # is superseded by the next one, each a deadline miss (hardware.safety)
    assert misses_fg >= slowed_fg and late_fg == 0 and "plan_late" not in log_fg
    # on the helper thread no command waits for it (this process is not real-time, and the machine
    # may be busy, so a step may still be late now and then, but not for the plan); the steps it
    # would have planned took u*
    late_steps = [v for v, late in zip(lat_bg, log_bg["plan_late"]) if late]  # step by step
    assert late_steps and max(late_steps) < 0.035 and misses_bg < max(1, misses_fg // 2), sorted(lat_bg)[-5:]
    assert late_bg >= slowed_bg and sum(log_bg["plan_late"]) == late_bg
    assert sum(1 for s in log_bg["source"] if s == 0) > 10  # most steps still use their plan


def test_a_learned_frame_agent_sees_the_same_latency_on_the_emulated_robot():
    """Option L26 under a 25 ms servo-side latency: the emulated robot (wire format, safety layer,
    the replica with the same command latency) and the replica directly get the same commands step
    for step from an agent with a frame model; and the model is in use (the commands differ from
    L19's)."""
    trial = pytest.importorskip("eed.learning.trial")
    from eed.learning.agent import WalkingAgent
    from eed.learning.config import LearnConfig
    from eed.learning.mbrl import make_env
    from eed.options import controls
    from eed.options.frame import FRAME, N_FEATURES, FrameModel

    from hardware.emulator import EmulatorParams, SimReplica

    rng = np.random.default_rng(0)
    keys = [f"{p}{leg}" for p in ("ds", "ss") for leg in (0, 1)]
    model = FrameModel(0.025, {k: (np.zeros(N_FEATURES), np.ones(N_FEATURES), rng.normal(size=(N_FEATURES, 18)) * 1e-4)
                               for k in keys})
    config = LearnConfig(control_space="none", predict="learned", predict_switch="ds-duration", command_latency=25.0,
                         samples_s=2.0, target_distance=8.23)

    def walk(env, models):
        agent = WalkingAgent(config, models, explore=False, controls=controls(config))
        return trial.run_trial(env, agent, trial=0, seed=0, target_distance=8.23, max_steps=40)

    direct = walk(make_env(config), {FRAME: model})
    ideal = EmulatorParams(encoder_bits=48, velocity_noise=0.0, imu_pitch_noise=0.0, imu_rate_noise=0.0,
                           imu_yaw_noise=0.0, force_noise=0.0)
    env = HardwareEnv(SafeRobot(InProcessRobot(Emulator(SimReplica(command_latency=25.0), params=ideal, seed=0))))
    wired = walk(env, {FRAME: model})
    # the robot judges "back" from the support-leg CoM estimate (Table I), which dips at this
    # start's first lift-off under 25 ms (on the replica with L19: -0.63 m/s while the true hip moves
    # forward at +0.29 m/s) and reaches -0.75 m/s here: the wired trial ends after 6 steps; until
    # then the two agree
    n = min(wired.steps, direct.steps)
    assert n >= 5
    np.testing.assert_allclose(np.asarray(wired.log["command"][:n]), np.asarray(direct.log["command"][:n]), atol=1e-6)
    plain = walk(make_env(config), {})  # no model: L19's frame
    m = min(n, plain.steps)
    assert not np.allclose(np.asarray(plain.log["command"][:m]), np.asarray(direct.log["command"][:m]), atol=1e-3)
