"""A real emulator process on 127.0.0.1: the link, fuzzing over the socket, the watchdog after kill -9.

The emulator runs ``--stand-in`` (labelled stand-in dynamics, not a robot model): these tests are
about the wire and the watchdog. Every process here stops by itself (``--max-seconds``).
"""

import json
import random
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from eed.params import RobotParams
from hardware import protocol as P
from hardware.interface import STATUS_ESTOP, STATUS_STAND_IN, STATUS_WATCHDOG_HOLD
from hardware.log import read_log
from hardware.udp_robot import open_robot

DT = RobotParams().dt


class EmulatorProcess:
    def __init__(self, max_seconds: float, log=None, seed=1):
        cmd = [sys.executable, "-m", "eed.cli", "hardware", "emulate", "--port", "0", "--stand-in",
               "--seed", str(seed), "--max-seconds", str(max_seconds), "--realtime"]
        if log is not None:
            cmd += ["--log", str(log)]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
        line = json.loads(self.proc.stdout.readline())
        assert line["event"] == "listening" and line["host"] == "127.0.0.1" and line["stand_in"]
        self.port = line["port"]

    def report(self, timeout=15.0) -> dict:
        self.proc.send_signal(signal.SIGTERM)
        out, _ = self.proc.communicate(timeout=timeout)
        return json.loads(out.strip().splitlines()[-1])

    def kill(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


@pytest.fixture
def emulator(tmp_path):
    emu = EmulatorProcess(max_seconds=20, log=tmp_path / "emulator.eedlog")
    yield emu
    emu.kill()


def test_commands_estop_and_socket_fuzz_through_a_real_emulator(emulator, tmp_path):
    robot = open_robot(f"127.0.0.1:{emulator.port}")
    udp = robot.robot
    first = robot.start_trial(seed=2)
    assert first.trial == 1 and first.has(STATUS_STAND_IN)
    applied, fast_sent = [], 0
    for k in range(40):  # one second at 40 Hz
        frame = robot.read()
        applied.append(frame.u_applied.tolist())
        # 9 rad/s is clamped to 6 by the layer. Sent until the emulator shows it applied (a command
        # that misses its period is superseded by the next one on a loaded VM), at most 3 periods:
        # theta2 R would reach its limit in 0.2 s
        fast = [0.5, 0.0, 0.0, 6.0] not in applied and fast_sent < 3
        fast_sent += fast
        robot.send(np.array([0.5, 0.0, 0.0, 9.0 if fast else 0.0]))
    assert [0.5, 0.0, 0.0, 6.0] in applied
    assert applied.count([0.5, 0.0, 0.0, 0.0]) >= 30          # commands reach the actuators
    assert robot.counts["clamped"] == fast_sent and robot.trial_end is None

    # frames that queue up between trials (a refit) are dropped undecoded at the next start, which
    # returns the new trial's first frame
    time.sleep(0.5)
    second = robot.start_trial(seed=3)
    assert second.trial == first.trial + 1 and udp.frames_discarded >= 5
    assert udp.report()["frames_discarded_between_trials"] == udp.frames_discarded
    # where the start's time went, in order on the link's clock: RESET sent <= first frame's
    # kernel arrival <= the read returned
    st = udp.trial_start_times
    assert st["resets"] >= 1 and st["old_frames"] >= 0
    assert st["reset_sent"] <= udp.last_arrival + 1e-3 and udp.last_arrival <= st["woken"] + 1e-3
    assert st["woken"] - st["reset_sent"] < 5.0
    robot.read()

    # fuzz the emulator's socket: random bytes, bit flips and replays of commands already accepted
    rng = random.Random(7)
    fuzz = [bytes(rng.randrange(256) for _ in range(rng.randrange(0, 300))) for _ in range(60)]
    valid = P.encode_command([1.0, 1.0, 1.0, 1.0], session=udp.session, seq=udp.seq + 100, stamp=0.0)
    for _ in range(60):
        bad = bytearray(valid)
        bad[rng.randrange(len(bad))] ^= 1 << rng.randrange(8)
        fuzz.append(bytes(bad))
    replays = [P.encode_command([6.0, 6.0, 6.0, 6.0], session=udp.session, seq=s, stamp=0.0)
               for s in range(2, 12)]
    for data in fuzz + replays:
        udp.sock.sendto(data, udp.address)
    for _ in range(8):
        frame = robot.read()
        assert frame.u_applied.tolist() != [6.0] * 4   # nothing fuzzed or replayed is acted on
        robot.send(np.array([0.5, 0.0, 0.0, 0.0]))

    robot.switch.trigger("test: viser hook")
    robot.send(np.array([0.5, 0.0, 0.0, 0.0]))        # goes out as zero, plus ESTOP to the robot
    frames = [robot.read() for _ in range(6)]
    assert frames[-1].has(STATUS_ESTOP) and frames[-1].u_applied.tolist() == [0.0] * 4
    robot.close()

    report = emulator.report()
    assert report["event"] == "stopped"
    assert report["rejected_total"] == len(fuzz) + len(replays) == 130
    assert report["rejected"]["replayed"] == 10
    assert report["accepted"]["ESTOP"] == 3 and report["accepted"]["RESET"] >= 1
    assert report["estop"] is True
    log = read_log(tmp_path / "emulator.eedlog")
    assert not log.truncated and len(log.frames()) == report["ticks"]


CONTROLLER = textwrap.dedent("""
    import sys, time
    import numpy as np
    from hardware.udp_robot import open_robot
    robot = open_robot(sys.argv[1])
    robot.start_trial(seed=5)
    t0 = time.monotonic()
    while True:   # oscillate theta1 L until killed
        f = robot.read()
        robot.send(np.array([0.8 * np.sin(2 * np.pi * (f.stamp - t0)), 0.3, 0.0, 0.0]))
        if time.monotonic() - t0 > 1.0:
            print("running", flush=True)
""")


def test_watchdog_holds_within_100_ms_after_the_controller_is_killed(tmp_path):
    log_path = tmp_path / "robot.eedlog"
    emu = EmulatorProcess(max_seconds=15, log=log_path)
    ctrl = subprocess.Popen([sys.executable, "-c", CONTROLLER, f"127.0.0.1:{emu.port}"],
                            stdout=subprocess.PIPE, text=True)
    try:
        assert ctrl.stdout.readline().strip() == "running"
        time.sleep(0.3)
        ctrl.send_signal(signal.SIGKILL)
        ctrl.wait(timeout=5)
        time.sleep(0.8)
        # a restarted controller (new session) takes over and starts the next trial
        again = open_robot(f"127.0.0.1:{emu.port}")
        resumed = again.start_trial(seed=6)
        again.close()
        report = emu.report()
    finally:
        ctrl.kill()
        emu.kill()
    log = read_log(log_path)
    frames = [f for f in log.frames() if f.trial == 1]
    periods = [r for r in log.of_kind("period") if frames[0].stamp <= r["t_start"] <= frames[-1].stamp]
    moving = [r for r in periods if np.any(r["u"] != 0.0)]
    assert len(moving) >= 20                                   # the controller really drove it
    # the rule: a command acts in a period only if the period ends <= 100 ms after it arrived
    assert max(r["t_start"] + DT - r["t_cmd"] for r in moving) <= 0.100 + 1e-9
    answered = sum(r["answered"] for r in moving) / len(moving)  # commands that made their own period
    assert answered > 0.0
    last = moving[-1]
    after = [r for r in periods if r["t_start"] > last["t_start"]]
    assert len(after) >= 10 and all(r["status"] & STATUS_WATCHDOG_HOLD and not np.any(r["u"]) for r in after)
    hold_delay = after[0]["t_start"] - last["t_cmd"]        # last command -> zero velocity in force
    scheduled_late = after[0]["t_start"] - last["t_start"] - DT  # how late this VM ran that period
    # the watchdog's own rule holds exactly; what exceeds 100 ms is this VM running the period late
    assert hold_delay <= 0.100 + max(scheduled_late, 0.0) + 1e-9
    # the velocity servo of the stand-in actually stops (tau = 20 ms): by 100 ms after the hold
    later = [f for f in frames if f.stamp - after[0]["t_start"] >= 0.1]
    assert np.all(np.abs(later[0].sensor.theta_act_dot) < 0.1)
    assert report["watchdog_hold_ticks"] >= len(after)
    assert resumed.trial == 2 and report["trial"] == 2
    print(json.dumps({"hold_delay_ms": 1e3 * hold_delay, "hold_tick_late_ms": 1e3 * scheduled_late,
                      "answered_fraction": answered, "tick_overruns": report["tick_overruns"]}))


def test_robot_env_over_udp_logs_every_step(tmp_path, monkeypatch):
    from hardware.learning import robot_env

    monkeypatch.setenv("EED_HW_REALTIME", "0")  # keep the test process at its normal scheduling

    emu = EmulatorProcess(max_seconds=20)
    try:
        env = robot_env(f"127.0.0.1:{emu.port}", log_path=tmp_path / "run.eedlog")
        env.reset(seed=1)
        for _ in range(20):
            frame = env.step(np.zeros(4))
        env.end_trial("test")
        env.close()
        report = emu.report()
    finally:
        emu.kill()
    assert frame.extras["status"] & STATUS_STAND_IN and abs(env.distance) < 0.01
    log = read_log(tmp_path / "run.eedlog")
    assert not log.truncated and log.records[0]["kind"] == "meta"
    assert [len(log.of_kind(k)) for k in ("trial_start", "sensor", "command", "timing", "trial_end")] \
        == [1, 21, 20, 20, 1]
    seqs = [r["seq"] for r in log.of_kind("sensor")]
    assert seqs == sorted(seqs) and len(set(seqs)) == 21
    assert report["accepted"]["COMMAND"] >= 20


def test_fuzzed_datagrams_to_the_controller_are_counted_and_never_returned():
    import socket

    emu = EmulatorProcess(max_seconds=20)
    try:
        robot = open_robot(f"127.0.0.1:{emu.port}")
        udp = robot.robot
        robot.start_trial(seed=3)
        frame = robot.read()
        rng = random.Random(11)
        attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        target = udp.sock.getsockname()
        good = P.encode_sensor_frame(frame, session=12345)      # corrupted below: never valid
        sent = 0
        for _ in range(50):
            attacker.sendto(bytes(rng.randrange(256) for _ in range(rng.randrange(300))), target)
            bad = bytearray(good)
            bad[rng.randrange(len(bad))] ^= 1 << rng.randrange(8)
            attacker.sendto(bytes(bad), target)
            attacker.sendto(P.encode_command(np.ones(4), session=1, seq=1, stamp=0.0), target)
            sent += 3
        attacker.close()
        seqs = []
        for _ in range(10):
            f = robot.read()
            seqs.append(f.seq)
            robot.send(np.zeros(4))
        robot.close()
        emu.report()
    finally:
        emu.kill()
    assert seqs == sorted(seqs) and len(set(seqs)) == 10        # only the robot's frames, in order
    assert sum(udp.rejected.values()) == sent
    assert udp.rejected["unexpected_type"] == 50               # the COMMANDs sent to the controller
