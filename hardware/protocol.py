"""The wire format between a controller and a robot, version 1 (Sec. IV-A1: 40 Hz velocity control).

Every datagram (UDP, little-endian, ``struct``) is::

    header (24 bytes) | payload (payload_len bytes) | CRC32 (4 bytes, zlib.crc32 of header+payload)

    header = magic b"EEDW" | version u8 | type u8 | payload_len u16 | session u32 | seq u32 | stamp f64

Message types: SENSOR_FRAME (robot -> controller), COMMAND, HEARTBEAT, ESTOP, RESET (controller ->
robot). ``session`` is chosen at random by each sender when it starts, ``seq`` counts from 1 within
a session, ``stamp`` is the sender's monotonic clock in seconds. The byte tables are in
``hardware/PROTOCOL.md``.

Decoding is strict: any malformed, truncated, wrong-version, bad-CRC, unknown-type or non-finite
packet raises a subclass of :class:`ProtocolError` (and nothing else). :class:`SequenceGuard`
then rejects stale, out-of-order and replayed packets and counts every rejection by reason.
The CRC detects corruption; it is not authentication (the link is loopback or a private wire).
"""

from __future__ import annotations

import math
import struct
import zlib
from collections import Counter, deque
from dataclasses import dataclass
from typing import Union

import numpy as np

from eed.observation import SensorFrame
from hardware.interface import HardwareFrame

MAGIC = b"EEDW"
VERSION = 1

SENSOR_FRAME = 1
COMMAND = 2
HEARTBEAT = 3
ESTOP = 4
RESET = 5
TYPE_NAMES = {SENSOR_FRAME: "SENSOR_FRAME", COMMAND: "COMMAND", HEARTBEAT: "HEARTBEAT",
              ESTOP: "ESTOP", RESET: "RESET"}

HEADER = struct.Struct("<4sBBHIId")
CRC = struct.Struct("<I")
# SENSOR_FRAME payload: t, theta_act[4], theta_spr[4], theta_act_dot[4], theta_spr_dot[4],
# theta_T, theta_T_dot, F_foot[2], imu_yaw, boom_angle, u_applied[4], cmd_age | status, trial, cmd_seq
SENSOR_PAYLOAD = struct.Struct("<28d3I")
# COMMAND payload: theta_act_dot_cmd[4] (rad/s) | sensor_seq (the frame it answers)
COMMAND_PAYLOAD = struct.Struct("<4dI")
# ESTOP payload: reason code
ESTOP_PAYLOAD = struct.Struct("<I")
# RESET payload: has_seed, seed, terrain (ASCII, NUL-padded), initial_speed (m/s)
RESET_PAYLOAD = struct.Struct("<Iq16sd")
PAYLOADS = {SENSOR_FRAME: SENSOR_PAYLOAD, COMMAND: COMMAND_PAYLOAD, HEARTBEAT: None,
            ESTOP: ESTOP_PAYLOAD, RESET: RESET_PAYLOAD}

MAX_PACKET = HEADER.size + SENSOR_PAYLOAD.size + CRC.size
"""Largest valid datagram, bytes (the sensor frame)."""
CMD_AGE_NONE = -1.0
"""cmd_age on the wire when no command has been received (decoded as +inf)."""


class ProtocolError(ValueError):
    """A datagram that is not a valid message of this protocol version."""


class TruncatedPacket(ProtocolError):
    """Shorter than header + CRC, or shorter/longer than its declared payload."""


class BadMagic(ProtocolError):
    """Does not start with b"EEDW"."""


class UnsupportedVersion(ProtocolError):
    """A version this decoder does not speak."""


class BadCRC(ProtocolError):
    """CRC32 trailer does not match the bytes."""


class UnknownType(ProtocolError):
    """Message type not in the table."""


class BadPayload(ProtocolError):
    """Payload of the wrong length for its type, or with non-finite / out-of-range values."""


@dataclass(frozen=True)
class Header:
    type: int
    session: int
    seq: int
    stamp: float


@dataclass(frozen=True)
class MessageBase:
    """What every decoded message has: its header."""

    header: Header


@dataclass(frozen=True)
class Heartbeat(MessageBase):
    """HEARTBEAT: no payload; tells the robot where the controller is."""


@dataclass(frozen=True)
class Command(MessageBase):
    """COMMAND: four actuator velocities theta_dot^act (rad/s) answering sensor frame ``sensor_seq``."""

    u: np.ndarray
    sensor_seq: int


@dataclass(frozen=True)
class SensorMessage(MessageBase):
    """SENSOR_FRAME: one :class:`HardwareFrame` (robot -> controller)."""

    frame: HardwareFrame


@dataclass(frozen=True)
class EStop(MessageBase):
    """ESTOP: latch zero velocity until the next RESET; ``reason`` one of ``ESTOP_*``."""

    reason: int


@dataclass(frozen=True)
class Reset(MessageBase):
    """RESET: start a new trial (``seed`` None = robot's choice; ``terrain`` a replica terrain name;
    ``initial_speed`` the forward hip speed to start with, m/s: the emulator starts its replica so,
    a real robot's operator launches it so, 0 = from rest)."""

    seed: int | None
    terrain: str
    initial_speed: float = 0.0


Message = Union[SensorMessage, Command, Heartbeat, EStop, Reset]

ESTOP_OPERATOR = 1
ESTOP_JOINT_LIMIT = 2
ESTOP_CONTROLLER = 3


def _pack(msg_type: int, session: int, seq: int, stamp: float, payload: bytes) -> bytes:
    if not (0 <= session < 2**32 and 0 <= seq < 2**32):
        raise ValueError(f"session and seq must be u32, got {session}, {seq}")
    if not math.isfinite(stamp):
        raise ValueError(f"stamp must be finite, got {stamp!r}")
    head = HEADER.pack(MAGIC, VERSION, msg_type, len(payload), session, seq, float(stamp))
    body = head + payload
    return body + CRC.pack(zlib.crc32(body))


def encode_command(u, *, session: int, seq: int, stamp: float, sensor_seq: int = 0) -> bytes:
    """COMMAND datagram carrying four actuator velocities (rad/s). Encodes exactly what it is given:
    making ``u`` safe is :mod:`hardware.safety`'s job, done before this call."""
    u = np.asarray(u, dtype=float)
    if u.shape != (4,) or not np.all(np.isfinite(u)):
        raise ValueError(f"command must be 4 finite velocities, got {u!r}")
    return _pack(COMMAND, session, seq, stamp, COMMAND_PAYLOAD.pack(*u.tolist(), int(sensor_seq)))


def encode_sensor_frame(frame: HardwareFrame, *, session: int, stamp: float | None = None) -> bytes:
    """SENSOR_FRAME datagram for ``frame`` (its ``seq`` becomes the header's seq)."""
    s = frame.sensor
    cmd_age = CMD_AGE_NONE if not math.isfinite(frame.cmd_age) else float(frame.cmd_age)
    values = [s.t, *s.theta_act, *s.theta_spr, *s.theta_act_dot, *s.theta_spr_dot, s.theta_T,
              s.theta_T_dot, *s.F_foot, frame.imu_yaw, frame.boom_angle, *frame.u_applied, cmd_age]
    payload = SENSOR_PAYLOAD.pack(*map(float, values), frame.status, frame.trial, frame.cmd_seq)
    return _pack(SENSOR_FRAME, session, frame.seq, frame.stamp if stamp is None else stamp, payload)


def encode_heartbeat(*, session: int, seq: int, stamp: float) -> bytes:
    return _pack(HEARTBEAT, session, seq, stamp, b"")


def encode_estop(*, session: int, seq: int, stamp: float, reason: int = ESTOP_OPERATOR) -> bytes:
    return _pack(ESTOP, session, seq, stamp, ESTOP_PAYLOAD.pack(int(reason)))


def encode_reset(*, session: int, seq: int, stamp: float, seed: int | None = None,
                 terrain: str = "flat", initial_speed: float = 0.0) -> bytes:
    name = terrain.encode("ascii")
    if len(name) > 16 or b"\0" in name:
        raise ValueError(f"terrain name must be at most 16 ASCII characters, got {terrain!r}")
    if not math.isfinite(initial_speed):
        raise ValueError(f"initial_speed must be finite, got {initial_speed!r}")
    payload = RESET_PAYLOAD.pack(0 if seed is None else 1, 0 if seed is None else int(seed), name,
                                 float(initial_speed))
    return _pack(RESET, session, seq, stamp, payload)


def decode_header(data: bytes) -> tuple[Header, bytes]:
    """Check framing, magic, version, length and CRC; return the header and the raw payload."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise TruncatedPacket(f"expected bytes, got {type(data).__name__}")
    data = bytes(data)
    if len(data) < HEADER.size + CRC.size:
        raise TruncatedPacket(f"{len(data)} bytes is shorter than header + CRC ({HEADER.size + CRC.size})")
    magic, version, msg_type, n, session, seq, stamp = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise BadMagic(f"magic {magic!r} != {MAGIC!r}")
    if version != VERSION:
        raise UnsupportedVersion(f"protocol version {version}, this decoder speaks {VERSION}")
    if len(data) != HEADER.size + n + CRC.size:
        raise TruncatedPacket(f"declared payload {n} bytes, datagram has {len(data) - HEADER.size - CRC.size}")
    (crc,) = CRC.unpack_from(data, HEADER.size + n)
    if crc != zlib.crc32(data[: HEADER.size + n]):
        raise BadCRC("CRC32 mismatch")
    if msg_type not in PAYLOADS:
        raise UnknownType(f"message type {msg_type}")
    expected = PAYLOADS[msg_type]
    if n != (0 if expected is None else expected.size):
        raise BadPayload(f"{TYPE_NAMES[msg_type]} payload must be {0 if expected is None else expected.size} bytes, got {n}")
    if not math.isfinite(stamp):
        raise BadPayload("non-finite stamp")
    return Header(msg_type, session, seq, stamp), data[HEADER.size: HEADER.size + n]


def decode(data: bytes) -> Message:
    """Decode one datagram into a typed message, or raise a :class:`ProtocolError` subclass."""
    header, payload = decode_header(data)
    t = header.type
    if t == COMMAND:
        *u, sensor_seq = COMMAND_PAYLOAD.unpack(payload)
        u = np.array(u)
        if not np.all(np.isfinite(u)):
            raise BadPayload("non-finite actuator command")
        return Command(header, u, sensor_seq)
    if t == SENSOR_FRAME:
        return SensorMessage(header, _frame_from_payload(header, payload))
    if t == HEARTBEAT:
        return Heartbeat(header)
    if t == ESTOP:
        return EStop(header, ESTOP_PAYLOAD.unpack(payload)[0])
    has_seed, seed, name, initial_speed = RESET_PAYLOAD.unpack(payload)
    if not math.isfinite(initial_speed):
        raise BadPayload("RESET initial_speed is not finite")
    if has_seed not in (0, 1):
        raise BadPayload(f"RESET has_seed must be 0 or 1, got {has_seed}")
    try:
        terrain = name.rstrip(b"\0").decode("ascii")
    except UnicodeDecodeError as exc:
        raise BadPayload("RESET terrain is not ASCII") from exc
    if "\0" in terrain or not terrain.isprintable():
        raise BadPayload("RESET terrain is not a printable name")
    return Reset(header, seed if has_seed else None, terrain, initial_speed)


def _frame_from_payload(header: Header, payload: bytes) -> HardwareFrame:
    *v, status, trial, cmd_seq = SENSOR_PAYLOAD.unpack(payload)
    v = np.array(v)
    cmd_age = v[27]
    if not np.all(np.isfinite(v)):
        raise BadPayload("non-finite sensor reading")
    try:
        sensor = SensorFrame(t=v[0], theta_act=v[1:5], theta_spr=v[5:9], theta_act_dot=v[9:13],
                             theta_spr_dot=v[13:17], theta_T=v[17], theta_T_dot=v[18], F_foot=v[19:21])
        return HardwareFrame(seq=header.seq, stamp=header.stamp, sensor=sensor, imu_yaw=v[21],
                             boom_angle=v[22], u_applied=v[23:27], status=status, trial=trial,
                             cmd_seq=cmd_seq, cmd_age=math.inf if cmd_age < 0 else float(cmd_age))
    except ValueError as exc:  # pragma: no cover - guarded by the finiteness check above
        raise BadPayload(str(exc)) from exc


class SequenceGuard:
    """Accepts each (session, seq) once and in order; counts every rejection by reason.

    Rules, for packets that already decoded cleanly:

    * a new ``session`` starts a new stream (a restarted sender) and retires the previous one;
      packets of a retired session are rejected as ``"retired_session"``;
    * within the current session, ``seq`` must exceed every accepted seq: an already accepted seq
      is ``"replayed"``, a lower never-seen one is ``"out_of_order"``, one more than ``window``
      below the highest is ``"stale"``; seq 0 is ``"invalid_seq"`` (senders count from 1).
    """

    REASONS = ("replayed", "out_of_order", "stale", "retired_session", "invalid_seq")

    def __init__(self, window: int = 1024, remember_sessions: int = 64) -> None:
        if window < 1:
            raise ValueError("window must be >= 1")
        self.window = window
        self.session: int | None = None
        self.highest = 0
        self._seen: deque[int] = deque(maxlen=window)
        self._seen_set: set[int] = set()
        self._retired: deque[int] = deque(maxlen=remember_sessions)
        self.accepted = 0
        self.rejected: Counter[str] = Counter()

    def check(self, session: int, seq: int) -> str | None:
        """None if (session, seq) is accepted (and recorded), else the reason it is rejected."""
        reason = self._classify(session, seq)
        if reason is None:
            if session != self.session:
                if self.session is not None:
                    self._retired.append(self.session)
                self.session, self.highest = session, 0
                self._seen.clear()
                self._seen_set.clear()
            if len(self._seen) == self._seen.maxlen:
                self._seen_set.discard(self._seen[0])
            self._seen.append(seq)
            self._seen_set.add(seq)
            self.highest = max(self.highest, seq)
            self.accepted += 1
        else:
            self.rejected[reason] += 1
        return reason

    def _classify(self, session: int, seq: int) -> str | None:
        if seq == 0:
            return "invalid_seq"
        if session != self.session:
            return "retired_session" if session in self._retired else None
        if seq in self._seen_set:
            return "replayed"
        if seq < self.highest - self.window:
            return "stale"
        if seq < self.highest:
            return "out_of_order"
        return None

    @property
    def total_rejected(self) -> int:
        return sum(self.rejected.values())
