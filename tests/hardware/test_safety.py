"""The safety layer: nothing beyond the limits reaches the wire, whatever the controller does."""

import os
import time

import numpy as np
import pytest
from hypothesis import given, strategies as st

from eed.actuation import CommandError, joint_limits
from eed.params import DEG, RobotParams
from hardware import protocol as P
from hardware.safety import EStopSwitch, KeyboardEStop, SafeRobot
from tests.hardware.hw_strategies import commands, make_frame, thetas

ROBOT = RobotParams()
LO, HI = joint_limits(ROBOT)


class WireRobot:
    """A Robot whose send() goes through the real encoder; the test decodes what was 'on the wire'."""

    def __init__(self, frames):
        self.frames = list(frames)
        self.wire: list[bytes] = []
        self.estops = 0
        self.seq = 0

    def connect(self):
        pass

    def close(self):
        pass

    def start_trial(self, seed=None, terrain="flat", initial_speed=0.0):
        return self.read()

    def read(self):
        return self.frames.pop(0)

    def send(self, u):
        self.seq += 1
        self.wire.append(P.encode_command(u, session=1, seq=self.seq, stamp=0.0))

    def estop(self):
        self.estops += 1
        self.seq += 1
        self.wire.append(P.encode_estop(session=1, seq=self.seq, stamp=0.0))


def decoded_commands(robot: WireRobot):
    return [m for m in map(P.decode, robot.wire) if isinstance(m, P.Command)]


step = st.tuples(thetas, commands, st.booleans(), st.sampled_from(["send", "estop_hook", "nothing"]))


@given(st.lists(step, min_size=1, max_size=40))
def test_no_sequence_of_states_and_commands_puts_an_unsafe_command_on_the_wire(steps):
    frames = [make_frame(theta_act=theta - 0.01, theta_spr=np.full(4, 0.01), seq=i + 1)
              for i, (theta, *_rest) in enumerate(steps)]
    wire = WireRobot(frames)
    safe = SafeRobot(wire)
    estopped = False
    ended = False
    expected_zero = []
    for i, (theta, u, read_first, action) in enumerate(steps):
        if read_first:
            frame = safe.read()
            inside = bool(np.all((frame.sensor.theta >= LO) & (frame.sensor.theta <= HI)))
            ended = ended or not inside
        if action == "estop_hook":
            safe.switch.trigger("viser button")
            estopped = True
        if action == "nothing":
            continue
        seen = safe.last_frame
        try:
            sent = safe.send(u)
        except CommandError:
            assert not np.all(np.isfinite(u))
            sent = np.zeros(4)
        expected_zero.append(estopped or ended or seen is None or not np.all(np.isfinite(u)))
        on_wire = decoded_commands(wire)[-1].u
        np.testing.assert_array_equal(on_wire, sent)
        assert np.all(np.abs(on_wire) <= ROBOT.u_max)
        if seen is not None:
            th = seen.sensor.theta
            assert not np.any((th <= LO) & (on_wire < 0)), "drives further below a lower limit"
            assert not np.any((th >= HI) & (on_wire > 0)), "drives further beyond an upper limit"
        if expected_zero[-1]:
            assert np.all(on_wire == 0.0)
    assert len(decoded_commands(wire)) == len(expected_zero)
    # an "estop_hook" step also sends, so the latched e-stop reached the robot exactly once
    assert wire.estops == (1 if estopped else 0)


def test_joint_limit_ends_the_trial_and_holds_until_a_new_trial():
    inside = make_frame(seq=1)
    beyond = make_frame(theta_act=np.array([36.0, -20, 90, 8]) * DEG, seq=2)  # theta1 L < 36.5 deg
    wire = WireRobot([inside, beyond, inside, inside])
    safe = SafeRobot(wire)
    safe.read()
    assert safe.send(np.array([1.0, 2.0, 3.0, 9.0])).tolist() == [1.0, 2.0, 3.0, 6.0]
    safe.read()
    assert safe.trial_end == "joint_limit"
    assert safe.send(np.array([1.0, 1.0, 1.0, 1.0])).tolist() == [0.0] * 4
    safe.read()  # back inside: the trial stays ended
    assert safe.send(np.array([1.0, 1.0, 1.0, 1.0])).tolist() == [0.0] * 4
    safe.start_trial()
    assert safe.trial_end is None
    assert safe.send(np.array([1.0, 1.0, 1.0, 1.0])).tolist() == [1.0] * 4
    assert safe.counts["joint_limit"] == 1 and safe.counts["zero_trial_ended"] == 2


def test_estop_latches_until_rearm_and_reaches_the_robot_once():
    wire = WireRobot([make_frame(seq=i) for i in range(1, 6)])
    safe = SafeRobot(wire)
    safe.read()
    safe.switch.trigger("viser")          # the hook the viser page calls
    for _ in range(3):
        assert safe.send(np.ones(4)).tolist() == [0.0] * 4
    assert wire.estops == 1 and safe.trial_end == "estop"
    with pytest.raises(RuntimeError):
        safe.start_trial()
    safe.rearm()
    safe.start_trial()
    assert safe.send(np.ones(4)).tolist() == [1.0] * 4
    assert safe.report()["commands_zero_estop"] == 3


def test_bad_command_sends_a_hold_then_raises():
    wire = WireRobot([make_frame()])
    safe = SafeRobot(wire)
    safe.read()
    with pytest.raises(CommandError):
        safe.send(np.array([np.nan, 0, 0, 0]))
    with pytest.raises(CommandError):
        safe.send(np.zeros(3))
    assert [m.u.tolist() for m in decoded_commands(wire)] == [[0.0] * 4] * 2


def test_missed_deadlines_are_counted_against_the_frame_read():
    now = [0.0]
    wire = WireRobot([make_frame(seq=i) for i in range(1, 5)])
    safe = SafeRobot(wire, clock=lambda: now[0])
    for latency in (0.010, 0.0249, 0.0251, 0.100):
        safe.read()
        now[0] += latency
        safe.send(np.zeros(4))
    assert safe.deadline_misses == 2
    safe.send(np.zeros(4))  # a second command for the same frame is not a second miss
    assert safe.deadline_misses == 2


def test_keyboard_estop_thread_reads_keys_from_a_pipe():
    r, w = os.pipe()
    switch = EStopSwitch()
    kb = KeyboardEStop(switch, fd=r, require_tty=False)
    assert KeyboardEStop(EStopSwitch(), fd=r).start() is False  # a pipe is not a tty
    assert kb.start() is True
    try:
        os.write(w, b"x")
        time.sleep(0.2)
        assert not switch.engaged and kb.keys_seen == 1
        os.write(w, b"e")
        deadline = time.monotonic() + 2.0
        while not switch.engaged and time.monotonic() < deadline:
            time.sleep(0.01)
        assert switch.engaged and switch.reason == "keyboard"
        os.write(w, b"r")                      # the operator re-arms
        while switch.engaged and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not switch.engaged
        os.write(w, b"q")
        while not switch.quit_requested and time.monotonic() < deadline:
            time.sleep(0.01)
        assert switch.quit_requested and switch.engaged and switch.count == 2
    finally:
        kb.stop()
        os.close(r)
        os.close(w)


def test_keyboard_estop_on_a_real_terminal_uses_cbreak_and_restores_it():
    import termios

    master, slave = os.openpty()
    before = termios.tcgetattr(slave)
    switch = EStopSwitch()
    kb = KeyboardEStop(switch, fd=slave)
    try:
        assert kb.start() is True
        during = termios.tcgetattr(slave)
        assert not during[3] & termios.ICANON          # single keys, no Enter needed
        os.write(master, b"e")                          # no newline
        deadline = time.monotonic() + 2.0
        while not switch.engaged and time.monotonic() < deadline:
            time.sleep(0.01)
        assert switch.engaged
    finally:
        kb.stop()
        after = termios.tcgetattr(slave)
        os.close(master)
        os.close(slave)
    assert after == before
