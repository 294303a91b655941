"""Wire protocol v1: round trips, strict rejection of every corrupted packet, the sequence guard."""

import math
import struct
import zlib

import numpy as np
import pytest
from hypothesis import given, strategies as st

from hardware import protocol as P
from tests.hardware.hw_strategies import finite, make_frame


def valid_packets():
    f = make_frame(seq=7, stamp=12.5, trial=3, status=5, imu_yaw=-3.0, boom_angle=4.2, cmd_age=0.03)
    return {
        "sensor": P.encode_sensor_frame(f, session=99),
        "command": P.encode_command([1.0, -2.0, 3.0, -6.0], session=5, seq=8, stamp=1.25, sensor_seq=7),
        "heartbeat": P.encode_heartbeat(session=5, seq=1, stamp=0.5),
        "estop": P.encode_estop(session=5, seq=2, stamp=0.75, reason=P.ESTOP_OPERATOR),
        "reset": P.encode_reset(session=5, seq=3, stamp=1.0, seed=42, terrain="uneven10", initial_speed=0.7),
    }


def test_sizes_match_the_documented_tables():
    assert P.HEADER.size == 24
    assert P.SENSOR_PAYLOAD.size == 28 * 8 + 3 * 4 == 236
    assert P.COMMAND_PAYLOAD.size == 36
    sizes = {k: len(v) for k, v in valid_packets().items()}
    assert sizes == {"sensor": 264, "command": 64, "heartbeat": 28, "estop": 32, "reset": 64}
    assert P.MAX_PACKET == 264


def test_sensor_frame_round_trip_is_exact():
    f = make_frame(seq=7, stamp=12.5, trial=3, status=5, imu_yaw=-3.0, boom_angle=4.2, cmd_age=0.03)
    msg = P.decode(P.encode_sensor_frame(f, session=99))
    assert isinstance(msg, P.SensorMessage)
    g = msg.frame
    assert (msg.header.session, msg.header.seq, msg.header.stamp) == (99, 7, 12.5)
    for name in ("theta_act", "theta_spr", "theta_act_dot", "theta_spr_dot", "F_foot"):
        np.testing.assert_array_equal(getattr(g.sensor, name), getattr(f.sensor, name))
    assert (g.sensor.theta_T, g.sensor.theta_T_dot, g.imu_yaw, g.boom_angle) == (0.01, -0.02, -3.0, 4.2)
    np.testing.assert_array_equal(g.u_applied, f.u_applied)
    assert (g.status, g.trial, g.cmd_seq, g.cmd_age) == (5, 3, 7, 0.03)
    # "no command yet" travels as -1 and comes back as inf
    assert math.isinf(P.decode(P.encode_sensor_frame(make_frame(), session=1)).frame.cmd_age)


@given(u=st.lists(finite, min_size=4, max_size=4), session=st.integers(0, 2**32 - 1),
       seq=st.integers(0, 2**32 - 1), stamp=finite, sensor_seq=st.integers(0, 2**32 - 1))
def test_command_round_trip(u, session, seq, stamp, sensor_seq):
    msg = P.decode(P.encode_command(u, session=session, seq=seq, stamp=stamp, sensor_seq=sensor_seq))
    assert isinstance(msg, P.Command)
    assert msg.u.tolist() == [float(x) for x in u]
    assert (msg.header.session, msg.header.seq, msg.header.stamp, msg.sensor_seq) == (session, seq, stamp, sensor_seq)


def test_reset_estop_heartbeat_round_trip():
    m = {k: P.decode(v) for k, v in valid_packets().items()}
    assert (m["reset"].seed, m["reset"].terrain, m["reset"].initial_speed) == (42, "uneven10", 0.7)
    assert P.decode(P.encode_reset(session=1, seq=1, stamp=0.0)).seed is None
    assert m["estop"].reason == P.ESTOP_OPERATOR
    assert isinstance(m["heartbeat"], P.Heartbeat) and m["heartbeat"].header.seq == 1


def test_encoders_refuse_what_they_cannot_carry():
    with pytest.raises(ValueError):
        P.encode_command([np.nan, 0, 0, 0], session=1, seq=1, stamp=0.0)
    with pytest.raises(ValueError):
        P.encode_command([0, 0, 0], session=1, seq=1, stamp=0.0)
    with pytest.raises(ValueError):
        P.encode_reset(session=1, seq=1, stamp=0.0, terrain="x" * 17)
    with pytest.raises(ValueError):
        P.encode_heartbeat(session=2**32, seq=1, stamp=0.0)


def test_every_single_bit_flip_of_every_message_type_is_rejected():
    """CRC32 detects all single-bit errors; flips in magic/version are caught even before it."""
    rejected = 0
    for name, pkt in valid_packets().items():
        for i in range(len(pkt) * 8):
            bad = bytearray(pkt)
            bad[i // 8] ^= 1 << (i % 8)
            with pytest.raises(P.ProtocolError):
                P.decode(bytes(bad))
            rejected += 1
    assert rejected == 8 * (264 + 64 + 28 + 32 + 64)


def test_each_rejection_has_its_own_error_class():
    cmd = valid_packets()["command"]
    with pytest.raises(P.TruncatedPacket):
        P.decode(cmd[:10])
    with pytest.raises(P.TruncatedPacket):
        P.decode(cmd + b"\0")
    with pytest.raises(P.BadMagic):
        P.decode(b"XXXX" + cmd[4:])
    with pytest.raises(P.UnsupportedVersion):
        P.decode(cmd[:4] + bytes([2]) + cmd[5:])
    with pytest.raises(P.BadCRC):
        P.decode(cmd[:-1] + bytes([cmd[-1] ^ 0xFF]))

    def resign(body: bytes) -> bytes:
        return body + struct.pack("<I", zlib.crc32(body))

    head = list(P.HEADER.unpack_from(cmd))
    with pytest.raises(P.UnknownType):
        head[2] = 77
        P.decode(resign(P.HEADER.pack(*head) + cmd[24:-4]))
    # a correctly framed COMMAND carrying NaN (a sender that skipped the encoder's check)
    payload = P.COMMAND_PAYLOAD.pack(np.nan, 0.0, 0.0, 0.0, 1)
    with pytest.raises(P.BadPayload):
        P.decode(resign(P.HEADER.pack(P.MAGIC, 1, P.COMMAND, len(payload), 1, 1, 0.0) + payload))
    # a HEARTBEAT with a payload of the wrong length for its type
    with pytest.raises(P.BadPayload):
        P.decode(resign(P.HEADER.pack(P.MAGIC, 1, P.HEARTBEAT, 4, 1, 1, 0.0) + b"abcd"))


@given(st.binary(max_size=400))
def test_random_bytes_only_ever_raise_protocol_errors(data):
    try:
        P.decode(data)
    except P.ProtocolError:
        pass  # the only acceptable failure; any other exception fails the test


@given(st.sampled_from(sorted(valid_packets())), st.lists(st.integers(0, 263 * 8), min_size=1, max_size=8),
       st.integers(0, 300))
def test_multi_bit_flips_and_truncations_never_crash_the_decoder(name, bits, cut):
    original = valid_packets()[name]
    pkt = bytearray(original)
    for b in bits:
        pkt[(b // 8) % len(pkt)] ^= 1 << (b % 8)
    for data in (bytes(pkt), bytes(pkt[:cut])):
        try:
            P.decode(data)
        except P.ProtocolError:
            continue
        # a survivor must be the original (flips that cancelled): CRC32 misses <= 8 flips only
        # with probability ~2^-32
        assert data == original


def test_sequence_guard_reasons_and_counts():
    g = P.SequenceGuard(window=4)
    assert [g.check(1, s) for s in (1, 2, 5)] == [None, None, None]
    assert g.check(1, 5) == "replayed"
    assert g.check(1, 2) == "replayed"
    assert g.check(1, 4) == "out_of_order"
    assert g.check(1, 6) is None and g.check(1, 20) is None
    assert g.check(1, 10) == "stale"          # more than window=4 below the highest (20)
    assert g.check(1, 0) == "invalid_seq"
    assert g.check(2, 1) is None               # a restarted sender: new session
    assert g.check(1, 21) == "retired_session"
    assert g.accepted == 6
    assert dict(g.rejected) == {"replayed": 2, "out_of_order": 1, "stale": 1, "invalid_seq": 1,
                                "retired_session": 1}
    assert g.total_rejected == 6


@given(st.lists(st.tuples(st.integers(1, 3), st.integers(0, 60)), max_size=120))
def test_sequence_guard_accepts_each_packet_once_in_order(stream):
    g = P.SequenceGuard(window=16)
    accepted = []
    for session, seq in stream:
        if g.check(session, seq) is None:
            accepted.append((session, seq))
    assert g.accepted + g.total_rejected == len(stream)
    assert len(set(accepted)) == len(accepted)             # nothing accepted twice
    for (s0, q0), (s1, q1) in zip(accepted, accepted[1:]):
        assert s0 != s1 or q1 > q0                         # strictly increasing within a session
    sessions = [s for s, _ in accepted]
    # once a session is left it never comes back (retired)
    runs = [s for i, s in enumerate(sessions) if i == 0 or sessions[i - 1] != s]
    assert len(runs) == len(set(runs))


def test_protocol_md_states_the_sizes_the_code_produces():
    import pathlib
    import re

    text = (pathlib.Path(P.__file__).parent / "PROTOCOL.md").read_text()
    line = re.search(r"Sizes: SENSOR_FRAME (\d+) bytes, COMMAND (\d+), HEARTBEAT (\d+), ESTOP (\d+), "
                     r"RESET (\d+)\.", text)
    assert line is not None
    sizes = {k: len(v) for k, v in valid_packets().items()}
    assert [int(g) for g in line.groups()] == [sizes[k] for k in ("sensor", "command", "heartbeat",
                                                                   "estop", "reset")]
    assert f"`<{P.SENSOR_PAYLOAD.format.lstrip('<')}`" in text and "`<Iq16sd`" in text and "`<4dI`" in text
