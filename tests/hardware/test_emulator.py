"""The emulator's receive path, watchdog and sensor model, in process with explicit robot times.

These run on the STAND-IN dynamics (hardware.emulator.StandInDynamics), which is not a robot
model: they test the wire, the watchdog and the sensor imperfections, not walking.
"""

import numpy as np
import pytest
from hypothesis import given, strategies as st

from eed.params import RobotParams
from hardware import protocol as P
from hardware.emulator import (Emulator, EmulatorParams, StandInDynamics, quantise, standing_pose,
                               terrain_height_range)
from hardware.interface import STATUS_ESTOP, STATUS_STAND_IN, STATUS_WATCHDOG_HOLD

DT = RobotParams().dt
ADDR = ("127.0.0.1", 5555)


def emulator(seed=0):
    return Emulator(StandInDynamics(), seed=seed)


def command(u, seq, session=11, stamp=0.0):
    return P.encode_command(np.asarray(u, float), session=session, seq=seq, stamp=stamp)


def frames_of(em, times):
    return [P.decode(em.tick(t)[1]).frame for t in times]


def test_watchdog_never_lets_a_command_act_past_100_ms():
    em = emulator()
    em.receive(command([1.0, 0, 0, 0], seq=1), ADDR, now=0.0)
    frames = frames_of(em, [k * DT for k in range(9)])
    # frame k reports the period [t_k-1, t_k]: the periods starting at 0, 25, 50, 75 ms end by
    # 100 ms and apply the command; the one starting at 100 ms would end at 125 ms, so it and all
    # later ones hold
    applied = [f.u_applied[0] for f in frames[1:]]
    assert applied == [1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0]
    assert [f.has(STATUS_WATCHDOG_HOLD) for f in frames[1:]] == [False] * 4 + [True] * 4
    assert all(f.has(STATUS_STAND_IN) for f in frames)
    assert [round(f.cmd_age, 6) for f in frames[:5]] == [0.0, 0.025, 0.05, 0.075, 0.1]
    em.receive(command([2.0, 0, 0, 0], seq=2), ADDR, now=9 * DT)
    assert frames_of(em, [9 * DT, 10 * DT])[1].u_applied[0] == 2.0  # a fresh command ends the hold


def test_no_command_yet_means_hold():
    em = emulator()
    f = frames_of(em, [0.0, DT])[1]
    assert f.has(STATUS_WATCHDOG_HOLD) and f.u_applied.tolist() == [0.0] * 4 and f.cmd_seq == 0


def test_a_command_acts_in_the_period_of_the_frame_it_answers():
    em = emulator()
    frame, _ = em.sample(0.0)
    assert em.step_pending and not em.answered
    em.receive(P.encode_command(np.array([0.5, 0, 0, 0]), session=11, seq=1, stamp=0.0,
                                sensor_seq=frame.seq), ADDR, now=0.004)
    assert em.answered
    em.advance()
    nxt, _ = em.sample(DT)
    assert nxt.u_applied[0] == 0.5 and nxt.cmd_seq == 1
    # the stand-in servo (tau 20 ms) moved during that period
    assert nxt.sensor.theta_act_dot[0] > 0.2


def test_robot_side_clamp_and_estop_latch():
    em = emulator()
    em.receive(command([9.0, -9.0, 0.5, 0], seq=1), ADDR, now=0.0)
    assert frames_of(em, [0.0, DT])[1].u_applied.tolist() == [6.0, -6.0, 0.5, 0.0]
    assert em.clamped >= 1
    em.receive(P.encode_estop(session=11, seq=2, stamp=0.0), ADDR, now=0.03)
    em.receive(command([1.0, 1.0, 1.0, 1.0], seq=3), ADDR, now=0.04)
    f = frames_of(em, [2 * DT, 3 * DT])[1]
    assert f.has(STATUS_ESTOP) and f.u_applied.tolist() == [0.0] * 4
    em.receive(P.encode_reset(session=11, seq=4, stamp=0.0, seed=3), ADDR, now=0.08)
    f = frames_of(em, [4 * DT, 5 * DT])[1]
    assert not f.has(STATUS_ESTOP) and f.trial == 1 and f.has(STATUS_WATCHDOG_HOLD)


def test_replayed_stale_and_out_of_order_commands_are_counted_and_not_acted_on():
    em = emulator()
    assert em.receive(command([1.0, 0, 0, 0], seq=5), ADDR, now=0.0) is None
    assert em.receive(command([3.0, 0, 0, 0], seq=5), ADDR, now=0.001) == "replayed"
    assert em.receive(command([4.0, 0, 0, 0], seq=4), ADDR, now=0.002) == "out_of_order"
    assert em.receive(P.encode_sensor_frame(frames_of(em, [0.0])[0], session=11), ADDR, now=0.003) \
        == "unexpected_type"
    assert em.u_cmd[0] == 1.0 and em.cmd_seq == 5 and em.t_cmd == 0.0
    assert em.rejected == {"replayed": 1, "out_of_order": 1, "unexpected_type": 1}


def _valid_controller_packets():
    return [command([0.5, 0.5, -0.5, 0.25], seq=1),
            P.encode_heartbeat(session=11, seq=1, stamp=0.0),
            P.encode_estop(session=11, seq=1, stamp=0.0),
            P.encode_reset(session=11, seq=1, stamp=0.0, seed=1, terrain="flat")]


@given(st.lists(st.one_of(
    st.binary(max_size=300),
    st.tuples(st.sampled_from(range(4)), st.lists(st.integers(0, 8 * 64 - 1), min_size=1, max_size=6)),
), min_size=1, max_size=30))
def test_fuzzed_packets_never_crash_the_receive_path_and_are_all_counted(items):
    """Random datagrams and bit-flipped valid packets: none is accepted, each rejection is counted,
    the applied command and the trial never change."""
    em = emulator()
    base = _valid_controller_packets()
    sent = 0
    for item in items:
        if isinstance(item, bytes):
            data = item
        else:
            idx, bits = item
            pkt = bytearray(base[idx])
            for b in set(bits):
                pkt[(b // 8) % len(pkt)] ^= 1 << (b % 8)
            data = bytes(pkt)
            if data == base[idx]:
                continue  # flips cancelled out: this is a valid packet, not a fuzzed one
        reason = em.receive(data, ADDR, now=0.001 * sent)
        sent += 1
        assert reason is not None
    assert sum(em.rejected.values()) == sent
    assert sum(em.accepted.values()) == 0
    f = frames_of(em, [0.1, 0.125])[1]
    assert f.u_applied.tolist() == [0.0] * 4 and f.trial == 0 and not f.has(STATUS_ESTOP)


def test_encoders_are_14_bit_quantised_and_other_sensors_noisy():
    params = EmulatorParams()
    q = 2 * np.pi / 2**14
    assert params.encoder_step == pytest.approx(q)
    em = emulator(seed=4)
    em.receive(command([0.3, -0.2, 0.1, 0.05], seq=1), ADDR, now=0.0)
    frames = frames_of(em, [k * DT for k in range(3)])
    for f in frames:
        k = f.sensor.theta_act / q
        np.testing.assert_allclose(k, np.round(k), atol=1e-6)
    true = StandInDynamics().reset(seed=4)  # the emulator resets its replica with its seed
    np.testing.assert_allclose(frames[0].sensor.theta_act, true.theta_act, atol=q / 2 + 1e-12)
    # the IMU and load cells carry noise of the documented size (sigma 0.002 rad, 0.5 N)
    em2 = emulator(seed=5)
    pitch = [P.decode(em2.tick(k * DT)[1]).frame.sensor.theta_T for k in range(400)]
    assert 0.0015 < np.std(pitch) < 0.0025
    assert np.allclose(quantise([0.0, q * 0.49, q * 0.51], q), [0.0, 0.0, q])


def test_terrain_names_of_a_reset():
    assert terrain_height_range("flat") == 0.0
    assert terrain_height_range("rough10") == pytest.approx(0.010)
    assert terrain_height_range("rough15") == pytest.approx(0.015)
    with pytest.raises(ValueError):
        terrain_height_range("lava")


class RefusingReplica(StandInDynamics):
    def reset(self, seed=None, terrain="flat", initial_speed=0.0):
        terrain_height_range(terrain)
        return super().reset(seed, terrain, initial_speed)


def test_a_reset_the_replica_refuses_is_counted_and_keeps_the_trial():
    em = Emulator(RefusingReplica(), seed=0)
    assert em.receive(P.encode_reset(session=11, seq=1, stamp=0.0, terrain="lava"), ADDR, now=0.0) \
        == "bad_reset"
    assert em.trial == 0 and em.rejected == {"bad_reset": 1} and em.accepted["RESET"] == 0
    assert em.receive(P.encode_reset(session=11, seq=2, stamp=0.0, terrain="rough10"), ADDR, now=0.0) is None
    assert em.trial == 1


def test_stand_in_servo_tracks_velocity_and_starts_in_the_stand():
    s = StandInDynamics()
    s.reset(seed=None)
    np.testing.assert_allclose(standing_pose(), np.deg2rad([62, -20, 90, 8]), atol=1e-12)
    for _ in range(40):  # 1 s at 1 rad/s on theta1 L
        f = s.step(np.array([1.0, 0, 0, 0]))
    assert f.theta_act_dot[0] == pytest.approx(1.0, abs=1e-6)
    assert f.t == pytest.approx(1.0)


@given(st.lists(st.tuples(st.lists(st.floats(-1e3, 1e3), min_size=4, max_size=4), st.booleans(),
                          st.integers(0, 8 * 64 - 1)), min_size=1, max_size=60))
def test_no_packet_sequence_makes_the_robot_apply_an_unsafe_command(items):
    """Valid commands of any size, and bit-flipped ones, over many periods: what the emulated robot
    applies is within +-6 rad/s and never drives a joint further beyond its limit."""
    from eed.actuation import joint_limits

    lo, hi = joint_limits(RobotParams())
    em = emulator()
    for k, (u, corrupt, bit) in enumerate(items):
        frame, _ = em.sample(k * DT)
        data = P.encode_command(np.array(u), session=11, seq=k + 1, stamp=0.0, sensor_seq=frame.seq)
        if corrupt:
            bad = bytearray(data)
            bad[bit // 8] ^= 1 << (bit % 8)
            data = bytes(bad)
        em.receive(data, ADDR, now=k * DT + 0.003)
        theta = em._sensor.theta.copy()          # the true joint angles the period starts from
        em.advance()
        applied = em.last_period["u"]
        assert np.all(np.abs(applied) <= 6.0)
        assert not np.any((theta <= lo) & (applied < 0)) and not np.any((theta >= hi) & (applied > 0))
        if corrupt:
            assert em.last_period["cmd_seq"] != k + 1   # a corrupted packet is never the one applied
