"""An emulated robot in the same process, on a simulated clock: the wire without the socket.

:class:`InProcessRobot` implements :class:`hardware.interface.Robot` over an
:class:`hardware.emulator.Emulator`: every frame and command is still encoded and decoded by
:mod:`hardware.protocol` (so the sensor read costs what it costs on hardware), but time advances by
exactly 1/f per read instead of waiting for a wall clock. For tests and for ``eed bench loop``.
"""

from __future__ import annotations

import random
import time

import numpy as np

from hardware import protocol as P
from hardware.emulator import Emulator
from hardware.interface import HardwareFrame

ADDRESS = ("in-process", 0)


class InProcessRobot:
    """A Robot whose link is a function call; ``now`` is the simulated robot clock (s)."""

    def __init__(self, emulator: Emulator, session: int | None = None) -> None:
        self.emulator = emulator
        self.session = session if session is not None else random.Random(0).randrange(1, 2**32)
        self.seq = 0
        self.now = 0.0
        self.guard = P.SequenceGuard()
        self.last_frame: HardwareFrame | None = None
        self.robot_side_s = 0.0
        """Wall time spent inside the emulator (the robot's side: replica steps, sensor model,
        encoding frames), so that a benchmark can leave it out of the controller's time."""
        self.robot_side_cpu_s = 0.0
        """The same in CPU time of this thread (``time.thread_time``)."""

    def _deliver(self, datagram: bytes) -> None:
        t0, c0 = time.perf_counter(), time.thread_time()
        self.emulator.receive(datagram, ADDRESS, self.now)
        self.robot_side_s += time.perf_counter() - t0
        self.robot_side_cpu_s += time.thread_time() - c0

    def _next(self) -> int:
        self.seq += 1
        return self.seq

    def connect(self) -> None:
        self._deliver(P.encode_heartbeat(session=self.session, seq=self._next(), stamp=self.now))

    def close(self) -> None:
        pass

    def read(self) -> HardwareFrame:
        """Finish the current period (step the replica) and sample the next frame, 1/f later."""
        if self.last_frame is not None:
            self.now += self.emulator.robot.dt
        t0, c0 = time.perf_counter(), time.thread_time()
        if self.emulator.step_pending:
            self.emulator.advance()
        _, datagram = self.emulator.sample(self.now)
        self.robot_side_s += time.perf_counter() - t0
        self.robot_side_cpu_s += time.thread_time() - c0
        msg = P.decode(datagram)
        if self.guard.check(msg.header.session, msg.header.seq) is not None:  # pragma: no cover
            raise RuntimeError("the emulator sent a frame out of sequence")
        self.last_frame = msg.frame
        return msg.frame

    def send(self, theta_act_dot_cmd) -> None:
        sensor_seq = self.last_frame.seq if self.last_frame is not None else 0
        self._deliver(P.encode_command(np.asarray(theta_act_dot_cmd, dtype=float), session=self.session,
                                       seq=self._next(), stamp=self.now, sensor_seq=sensor_seq))

    def estop(self) -> None:
        self._deliver(P.encode_estop(session=self.session, seq=self._next(), stamp=self.now,
                                     reason=P.ESTOP_CONTROLLER))

    def start_trial(self, seed: int | None = None, terrain: str = "flat",
                    initial_speed: float = 0.0) -> HardwareFrame:
        self._deliver(P.encode_reset(session=self.session, seq=self._next(), stamp=self.now, seed=seed,
                                     terrain=terrain, initial_speed=initial_speed))
        return self.read()
