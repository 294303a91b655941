"""A :class:`hardware.interface.Robot` over the UDP wire protocol (Sec. IV-A1).

Talks to ``eed hardware emulate`` or to any robot driver that speaks :mod:`hardware.protocol`:
a vendor's driver replaces the emulator, never this client or the loop above it. This class is the
raw link and does not make commands safe; controllers get it wrapped by
:class:`hardware.safety.SafeRobot` (use :func:`open_robot`).
"""

from __future__ import annotations

import math
import random
import socket
import struct
import sys
import time
from collections import Counter

import numpy as np

from hardware import protocol as P
from hardware.interface import HardwareFrame
from hardware.safety import SafeRobot


class RobotTimeout(TimeoutError):
    """No valid sensor frame arrived within the read timeout."""


# Linux: SO_TIMESTAMPNS (= SCM_TIMESTAMPNS) asks the kernel to stamp each datagram on arrival with
# CLOCK_REALTIME as a struct timespec; Python's socket module does not export the constant.
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35 if sys.platform.startswith("linux") else None)
_TIMESPEC = struct.Struct("@qq")


def kernel_arrival(ancdata, clock=time.monotonic) -> float | None:
    """Arrival time of a datagram on ``clock`` (s) from its SO_TIMESTAMPNS ancillary data, or None.

    The kernel stamps CLOCK_REALTIME; it is moved onto the monotonic clock by the offset between
    the two read now (both clocks advance at the same rate over one period; only a wall-clock step
    in between would show, and is refused below)."""
    if SO_TIMESTAMPNS is None or clock is not time.monotonic:
        return None
    for level, kind, data in ancdata:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(data) >= _TIMESPEC.size:
            sec, nsec = _TIMESPEC.unpack_from(data)
            offset = time.clock_gettime(time.CLOCK_REALTIME) - time.monotonic()
            t = sec + nsec * 1e-9 - offset
            now = time.monotonic()
            return t if now - 10.0 < t <= now + 1e-3 else None
    return None


def parse_address(address: str, default_port: int = 9740) -> tuple[str, int]:
    """``"HOST:PORT"``, ``"HOST"`` or ``"udp://HOST:PORT"`` -> (host, port)."""
    address = address.removeprefix("udp://")
    host, _, port = address.rpartition(":") if ":" in address else (address, "", "")
    try:
        return (host or "127.0.0.1"), int(port) if port else default_port
    except ValueError:
        raise ValueError(f"robot address must be HOST:PORT, got {address!r}") from None


class UdpRobot:
    """Client side of the wire: one session with a fresh random id, one seq counter for all
    controller -> robot messages, a :class:`SequenceGuard` on the robot's frames."""

    def __init__(self, host: str = "127.0.0.1", port: int = 9740, timeout: float = 1.0,
                 session: int | None = None, clock=time.monotonic, reset_timeout: float = 10.0) -> None:
        self.address = (host, port)
        self.timeout = timeout
        self.reset_timeout = reset_timeout
        """How long :meth:`start_trial` waits for the robot (a loaded machine, or an operator)."""
        self.session = session if session is not None else random.SystemRandom().randrange(1, 2**32)
        self.clock = clock
        self.seq = 0
        self.guard = P.SequenceGuard()
        self.rejected: Counter[str] = Counter()
        self.frames_superseded = 0
        self.frames_discarded = 0
        """Frames dropped undecoded at a trial start: queued since the last read, of the old trial."""
        self.last_frame: HardwareFrame | None = None
        self.last_arrival: float | None = None
        """When ``last_frame`` reached this host, on ``clock``: the kernel's receive stamp when the
        socket gives one (``kernel_stamps``), else when ``recvmsg`` returned. A frame that waited in
        the socket while the controller was busy is thus timed from its arrival, not from when it
        was read (see :mod:`hardware.safety`: what a deadline miss is)."""
        self._woken = math.nan
        self.trial_start_times: dict = {}
        """Of the last :meth:`start_trial` (this link's clock): ``reset_sent`` (the first RESET),
        ``resets`` sent, ``old_frames`` (of the old trial, read after the RESET) and ``woken``
        (when the read of the new trial's first frame returned)."""
        self.kernel_stamps = False
        self._arrival = 0.0
        self.sock: socket.socket | None = None

    def _next_seq(self) -> int:
        self.seq += 1
        return self.seq

    def _send(self, datagram: bytes) -> None:
        if self.sock is None:
            raise RuntimeError("UdpRobot is not connected")
        self.sock.sendto(datagram, self.address)

    def connect(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1" if self.address[0] in ("127.0.0.1", "localhost") else "0.0.0.0", 0))
        if SO_TIMESTAMPNS is not None and self.clock is time.monotonic:
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
                self.kernel_stamps = True
            except OSError:
                self.kernel_stamps = False
        self.heartbeat()

    def heartbeat(self) -> None:
        """Tell the robot where we are (it answers to the last accepted sender)."""
        self._send(P.encode_heartbeat(session=self.session, seq=self._next_seq(), stamp=self.clock()))

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def _discard_pending(self) -> int:
        """Drop every datagram already queued on the socket, undecoded; returns how many."""
        assert self.sock is not None
        self.sock.settimeout(0.0)
        n = 0
        while True:
            try:
                self.sock.recv(65536)
            except (socket.timeout, BlockingIOError):
                return n
            n += 1

    def _recv_frame(self, deadline: float, block: bool) -> HardwareFrame | None:
        """Next valid frame (its kernel arrival time in ``self._arrival``), or None."""
        assert self.sock is not None
        while True:
            remaining = deadline - self.clock()
            if block and remaining <= 0:
                return None
            self.sock.settimeout(max(remaining, 1e-4) if block else 0.0)
            try:
                if self.kernel_stamps:
                    data, ancdata, _, addr = self.sock.recvmsg(65536, socket.CMSG_SPACE(_TIMESPEC.size))
                    arrival = kernel_arrival(ancdata, self.clock)
                else:
                    data, addr = self.sock.recvfrom(65536)
                    arrival = None
            except (socket.timeout, BlockingIOError):
                return None
            self._woken = self.clock()
            self._arrival = arrival if arrival is not None else self._woken
            try:
                msg = P.decode(data)
            except P.ProtocolError as exc:
                self.rejected[type(exc).__name__] += 1
                continue
            if not isinstance(msg, P.SensorMessage):
                self.rejected["unexpected_type"] += 1
                continue
            reason = self.guard.check(msg.header.session, msg.header.seq)
            if reason is not None:
                self.rejected[reason] += 1
                continue
            return msg.frame

    def read(self) -> HardwareFrame:
        """Block for the next valid frame; if several are queued, return the newest (the others
        are counted in ``frames_superseded``: a late controller acts on the freshest reading)."""
        if self.sock is None:
            raise RuntimeError("UdpRobot is not connected")
        frame = self._recv_frame(self.clock() + self.timeout, block=True)
        if frame is None:
            raise RobotTimeout(f"no sensor frame from {self.address} within {self.timeout} s")
        arrival = self._arrival
        while (newer := self._recv_frame(0.0, block=False)) is not None:
            self.frames_superseded += 1
            frame, arrival = newer, self._arrival
        self.last_frame = frame
        self.last_arrival = arrival
        return frame

    def send(self, theta_act_dot_cmd) -> None:
        sensor_seq = self.last_frame.seq if self.last_frame is not None else 0
        self._send(P.encode_command(np.asarray(theta_act_dot_cmd, dtype=float), session=self.session,
                                    seq=self._next_seq(), stamp=self.clock(), sensor_seq=sensor_seq))

    def estop(self) -> None:
        """Send ESTOP three times (UDP may drop one); the robot latches it."""
        for _ in range(3):
            self._send(P.encode_estop(session=self.session, seq=self._next_seq(), stamp=self.clock(),
                                      reason=P.ESTOP_CONTROLLER))

    def start_trial(self, seed: int | None = None, terrain: str = "flat",
                    initial_speed: float = 0.0) -> HardwareFrame:
        """Send RESET until a frame of a newer trial arrives (resent every 0.2 s, up to reset_timeout)."""
        if self.sock is None:
            raise RuntimeError("UdpRobot is not connected")
        if self.last_frame is None:
            self.read()  # learn the robot's current trial number first
        # frames queued since the last read (the refit between trials: ~40 per second) belong to the
        # old trial; decoding them after the RESET would delay the new trial's first frame by ~0.1 ms
        # each, and its latency counts from its arrival
        self.frames_discarded += self._discard_pending()
        previous = self.last_frame.trial
        deadline = self.clock() + self.reset_timeout
        self.trial_start_times = {"reset_sent": self.clock(), "resets": 0, "old_frames": 0}
        while self.clock() < deadline:
            self._send(P.encode_reset(session=self.session, seq=self._next_seq(), stamp=self.clock(),
                                      seed=seed, terrain=terrain, initial_speed=initial_speed))
            self.trial_start_times["resets"] += 1
            resend = min(deadline, self.clock() + 0.2)
            while (frame := self._recv_frame(resend, block=True)) is not None:
                if frame.trial > previous:
                    self.last_frame, self.last_arrival = frame, self._arrival
                    self.trial_start_times["woken"] = self._woken
                    return frame
                self.trial_start_times["old_frames"] += 1
        raise RobotTimeout(f"robot at {self.address} did not start a new trial")

    def report(self) -> dict:
        return {"frames_rejected": dict(self.rejected), "frames_superseded": self.frames_superseded,
                "frames_discarded_between_trials": self.frames_discarded,
                "kernel_arrival_stamps": self.kernel_stamps}


def open_robot(address: str, timeout: float = 1.0, **safety_kwargs) -> SafeRobot:
    """Connect to the robot at ``address`` (HOST:PORT) and return it behind the safety layer."""
    host, port = parse_address(address)
    robot = SafeRobot(UdpRobot(host, port, timeout=timeout), **safety_kwargs)
    robot.connect()
    return robot
