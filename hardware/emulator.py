"""A robot emulator behind the wire protocol: the replica as a UDP robot (Sec. IV-A1, V-B).

Serves, at f = 40 Hz on 127.0.0.1, what a robot driver would:

* each tick k (robot clock ``t_k = t_0 + k / f``): sample the replica's sensors, add noise and
  encoder quantisation (``q = 2 pi / 2^bits`` on actuator and spring encoders), send the
  SENSOR_FRAME after a latency of a few ms, then step the replica with the applied command;
* applied command = the latest valid COMMAND, passed through
  :func:`eed.actuation.clamp_actuator_velocities` (a driver enforces limits too), or zero (hold
  position) when the e-stop is latched or when the watchdog fires: no valid command may act for
  more than ``watchdog_timeout`` = 100 ms, i.e. the tick holds when ``t_{k+1} - t_cmd > 0.1 s``;
* distance: the replica is sagittal, its forward hip travel x is mapped onto the boom circle,
  ``boom_angle = x / r_boom`` and the IMU reports ``psi_z = wrap(boom_angle)`` plus noise (Sec. V-B);
* every datagram is decoded strictly and passed through a :class:`SequenceGuard`; malformed,
  stale, out-of-order and replayed packets are counted in :attr:`Emulator.rejected` and never
  acted on.

The replica is ``eed.sim`` (the MuJoCo model) once it exists; until then, and whenever
``stand_in=True``, :class:`StandInDynamics` is used, which is NOT a robot model (see there).
"""

from __future__ import annotations

import heapq
import math
import random
import select
import socket
import time
from collections import Counter
from dataclasses import dataclass

import numpy as np

from eed.actuation import clamp_actuator_velocities, within_joint_limits
from eed.observation import SensorFrame
from eed.params import DEG, RobotParams, param
from hardware import protocol as P
from hardware.interface import (STATUS_ESTOP, STATUS_JOINT_LIMIT, STATUS_STAND_IN,
                                STATUS_WATCHDOG_HOLD, BoomParams, HardwareFrame, wrap_angle)
from hardware.safety import SafetyParams


@dataclass(frozen=True)
class EmulatorParams:
    """Sensor and link imperfections of the emulated robot (none are in the paper)."""

    encoder_bits: int = param(
        14, "-", "bit", "chosen here: a common absolute magnetic encoder resolution (issue 7 example)"
    )
    velocity_noise: float = param(
        0.01, "sigma", "rad/s", "chosen here: noise of a driver-side differentiated encoder rate"
    )
    imu_pitch_noise: float = param(0.002, "sigma", "rad", "chosen here: ~0.1 deg IMU pitch noise")
    imu_rate_noise: float = param(0.01, "sigma", "rad/s", "chosen here: IMU gyro noise")
    imu_yaw_noise: float = param(0.001, "sigma", "rad", "chosen here: IMU heading noise")
    force_noise: float = param(0.5, "sigma", "N", "chosen here: foot load-cell noise")
    latency_out: float = param(
        0.002, "-", "s", "chosen here: sensing + transport delay robot -> controller (a few ms)"
    )
    latency_in: float = param(0.001, "-", "s", "chosen here: transport delay controller -> robot")
    latency_jitter: float = param(0.0005, "-", "s", "chosen here: uniform +- jitter on both delays")
    watchdog_timeout: float = param(
        SafetyParams().watchdog_timeout, "-", "s", "issue 7: no valid command for 100 ms -> hold"
    )

    @property
    def encoder_step(self) -> float:
        """Encoder quantum q = 2 pi / 2^bits, rad (14 bit: 0.38 mrad)."""
        return 2.0 * math.pi / (1 << self.encoder_bits)


def quantise(x: np.ndarray, step: float) -> np.ndarray:
    """Encoder reading of angle x: round(x / q) * q."""
    return np.round(np.asarray(x, dtype=float) / step) * step


# ------------------------------------------------------------------------------------------------
# The replica behind the emulator
# ------------------------------------------------------------------------------------------------

def standing_pose(robot: RobotParams = RobotParams()) -> np.ndarray:
    """Joint angles of the double-support stand phi = 14 deg, psi = +-14 deg (Eq. 34-35 inverse):
    theta1 = pi/2 - phi - psi, theta2 = pi/2 - theta_knee + phi - psi; left leg behind."""
    phi = 14.0 * DEG
    out = []
    for psi in (14.0 * DEG, -14.0 * DEG):
        out += [math.pi / 2 - phi - psi, math.pi / 2 - robot.theta_knee + phi - psi]
    return np.array(out)


class StandInDynamics:
    """STAND-IN, NOT A ROBOT MODEL: exists only so that the wire, the safety layer, the watchdog and
    the logs can be exercised before ``eed.sim`` exists (or with ``--stand-in``).

    Each actuator is a velocity servo with a first-order lag (tau = 20 ms) integrating its angle;
    springs, torso and feet stay at a static stand (theta_spr = 0, theta_T = 0, each foot m g / 2);
    it does not walk (x = 0). Nothing learned on it means anything.
    """

    is_stand_in = True
    tau = 0.020

    def __init__(self, robot: RobotParams = RobotParams()) -> None:
        self.robot = robot
        self.reset()

    def reset(self, seed: int | None = None, terrain: str = "flat") -> SensorFrame:
        rng = np.random.default_rng(seed)
        self.t = 0.0
        self.theta_act = standing_pose(self.robot) + rng.uniform(-1.0, 1.0, 4) * DEG
        self.theta_act_dot = np.zeros(4)
        self.x = 0.0
        return self.frame()

    def frame(self) -> SensorFrame:
        w = 0.5 * self.robot.m * self.robot.g
        return SensorFrame(t=self.t, theta_act=self.theta_act.copy(), theta_spr=np.zeros(4),
                           theta_act_dot=self.theta_act_dot.copy(), theta_spr_dot=np.zeros(4),
                           theta_T=0.0, theta_T_dot=0.0, F_foot=np.array([w, w]),
                           extras={"stand_in": True, "P_x": self.x})

    def step(self, u: np.ndarray) -> SensorFrame:
        dt = self.robot.dt
        a = 1.0 - math.exp(-dt / self.tau)
        v0 = self.theta_act_dot
        v1 = v0 + a * (np.asarray(u, dtype=float) - v0)
        self.theta_act = self.theta_act + 0.5 * (v0 + v1) * dt
        self.theta_act_dot = v1
        self.t += dt
        return self.frame()


def forward_position(frame: SensorFrame) -> float:
    """Forward hip travel x (m) from the replica's ground-truth extras (0 when it has none)."""
    for key in ("P_x", "hip_x", "x"):
        if key in frame.extras:
            return float(frame.extras[key])
    hip = frame.extras.get("P_C", frame.extras.get("hip"))
    return float(np.asarray(hip)[0]) if hip is not None else 0.0


def make_replica(stand_in: bool = False, robot: RobotParams = RobotParams()):
    """The MuJoCo replica from ``eed.sim`` when it is available, else :class:`StandInDynamics`."""
    if not stand_in:
        try:
            from eed.sim import make_env  # type: ignore[attr-defined]
        except ImportError:
            make_env = None
        if make_env is not None:
            return make_env()
    return StandInDynamics(robot)


# ------------------------------------------------------------------------------------------------
# The emulated robot (transport-independent: datagrams in, datagrams out)
# ------------------------------------------------------------------------------------------------

class Emulator:
    """The robot side of the protocol, driven by :meth:`receive` and :meth:`tick` with explicit
    robot-clock times so it can be tested without sockets. :func:`serve` puts it on UDP."""

    def __init__(self, replica=None, params: EmulatorParams = EmulatorParams(),
                 robot: RobotParams = RobotParams(), boom: BoomParams = BoomParams(),
                 seed: int | None = None) -> None:
        self.replica = replica if replica is not None else make_replica(robot=robot)
        self.params = params
        self.robot = robot
        self.boom = boom
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.session = random.Random(seed).randrange(1, 2**32)
        self.guard = P.SequenceGuard()
        self.rejected: Counter[str] = Counter()
        self.accepted: Counter[str] = Counter()
        self.peer = None
        self.trial = 0
        self.seq = 0
        self.estopped = False
        self.u_cmd = np.zeros(4)
        self.cmd_seq = 0
        self.t_cmd = -math.inf
        self.holds = 0
        self.clamped = 0
        self.ticks = 0
        self.stand_in = bool(getattr(self.replica, "is_stand_in", False))
        self._sensor = self.replica.reset(seed=seed)

    # --- receive path ---------------------------------------------------------------------------
    def receive(self, data: bytes, addr, now: float) -> str | None:
        """Handle one datagram that became visible at robot time ``now``. Returns None when it was
        accepted, else the rejection reason (also counted). Never raises for any bytes."""
        try:
            msg = P.decode(data)
        except P.ProtocolError as exc:
            return self._reject(type(exc).__name__)
        if isinstance(msg, P.SensorMessage):
            return self._reject("unexpected_type")
        reason = self.guard.check(msg.header.session, msg.header.seq)
        if reason is not None:
            return self._reject(reason)
        self.peer = addr
        self.accepted[P.TYPE_NAMES[msg.header.type]] += 1
        if isinstance(msg, P.Command):
            self.u_cmd, self.cmd_seq, self.t_cmd = msg.u.copy(), msg.header.seq, now
        elif isinstance(msg, P.EStop):
            self.estopped = True
        elif isinstance(msg, P.Reset):
            self._sensor = self.replica.reset(seed=msg.seed, terrain=msg.terrain)
            self.trial += 1
            self.estopped = False
            self.u_cmd, self.t_cmd = np.zeros(4), -math.inf
        return None

    def _reject(self, reason: str) -> str:
        self.rejected[reason] += 1
        return reason

    # --- 40 Hz tick -----------------------------------------------------------------------------
    def applied_command(self, now: float) -> tuple[np.ndarray, int]:
        """Command for the tick at ``now`` and its status bits (watchdog / e-stop hold)."""
        status = 0
        if self.estopped:
            return np.zeros(4), STATUS_ESTOP
        if now + self.robot.dt - self.t_cmd > self.params.watchdog_timeout:
            return np.zeros(4), STATUS_WATCHDOG_HOLD
        u = clamp_actuator_velocities(self.u_cmd, self._sensor.theta, self.robot)
        if not np.array_equal(u, self.u_cmd):
            self.clamped += 1
        return u, status

    def tick(self, now: float) -> tuple[HardwareFrame, bytes]:
        """Sample, decide the command, step the replica; returns the frame and its datagram."""
        s = self._sensor
        u, status = self.applied_command(now)
        if status & STATUS_WATCHDOG_HOLD:
            self.holds += 1
        if not within_joint_limits(s.theta, self.robot):
            status |= STATUS_JOINT_LIMIT
        if self.stand_in:
            status |= STATUS_STAND_IN
        self.seq += 1
        frame = HardwareFrame(seq=self.seq, stamp=now, sensor=self.measure(s),
                              imu_yaw=self._imu_yaw(s), boom_angle=forward_position(s) / self.boom.radius,
                              u_applied=u, status=status, trial=self.trial, cmd_seq=self.cmd_seq,
                              cmd_age=now - self.t_cmd)
        self._sensor = self.replica.step(u)
        self.ticks += 1
        return frame, P.encode_sensor_frame(frame, session=self.session)

    def measure(self, s: SensorFrame) -> SensorFrame:
        """What the sensors report: 14-bit encoders, noisy rates, IMU and load cells."""
        p, n = self.params, self.rng.normal
        q = p.encoder_step
        return SensorFrame(
            t=s.t, theta_act=quantise(s.theta_act, q), theta_spr=quantise(s.theta_spr, q),
            theta_act_dot=s.theta_act_dot + n(0, p.velocity_noise, 4),
            theta_spr_dot=s.theta_spr_dot + n(0, p.velocity_noise, 4),
            theta_T=s.theta_T + n(0, p.imu_pitch_noise), theta_T_dot=s.theta_T_dot + n(0, p.imu_rate_noise),
            F_foot=np.maximum(s.F_foot + n(0, p.force_noise, 2), 0.0))

    def _imu_yaw(self, s: SensorFrame) -> float:
        return wrap_angle(forward_position(s) / self.boom.radius + self.rng.normal(0, self.params.imu_yaw_noise))

    def latency(self, mean: float) -> float:
        return max(0.0, mean + self.rng.uniform(-1, 1) * self.params.latency_jitter)

    def report(self) -> dict:
        return {"ticks": self.ticks, "trial": self.trial, "watchdog_hold_ticks": self.holds,
                "robot_side_clamps": self.clamped, "estop": self.estopped, "stand_in": self.stand_in,
                "accepted": dict(self.accepted), "rejected": dict(self.rejected),
                "rejected_total": sum(self.rejected.values())}


def serve(emulator: Emulator, host: str = "127.0.0.1", port: int = 0, max_seconds: float | None = None,
          ready=None, clock=time.monotonic, log=None) -> dict:
    """Run ``emulator`` on a UDP socket at 40 Hz until ``max_seconds`` (robot clock) have passed.

    ``ready(port)`` is called once the socket is bound; ``log`` (a :class:`hardware.log.TrialLog`)
    records every frame as sent, the robot-side black box. Inbound datagrams become visible to the
    emulator ``latency_in`` after arrival, outbound frames leave ``latency_out`` after sampling.
    Returns :meth:`Emulator.report` plus the tick overruns.
    """
    dt = emulator.robot.dt
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((host, port))
    sock.setblocking(False)
    if ready is not None:
        ready(sock.getsockname()[1])
    t0 = clock()
    next_tick = t0
    overruns = 0
    events: list = []  # heap of (time, order, kind, data, addr)
    order = 0
    due_in = due_out = -math.inf  # jittered delays never reorder a link (each direction is FIFO)
    try:
        while max_seconds is None or clock() - t0 < max_seconds:
            now = clock()
            timeout = max(0.0, min([next_tick] + [e[0] for e in events[:1]]) - now)
            readable, _, _ = select.select([sock], [], [], timeout)
            if readable:
                while True:
                    try:
                        data, addr = sock.recvfrom(65536)
                    except (BlockingIOError, InterruptedError):
                        break
                    order += 1
                    due_in = max(due_in, clock() + emulator.latency(emulator.params.latency_in))
                    heapq.heappush(events, (due_in, order, "in", data, addr))
            now = clock()
            while events and events[0][0] <= now:
                _, _, kind, data, addr = heapq.heappop(events)
                if kind == "in":
                    emulator.receive(data, addr, now)
                elif addr is not None:
                    try:
                        sock.sendto(data, addr)
                    except OSError:
                        emulator.rejected["send_failed"] += 1
            if now >= next_tick:
                frame, datagram = emulator.tick(now)
                if log is not None:
                    log.sensor(frame)
                order += 1
                due_out = max(due_out, now + emulator.latency(emulator.params.latency_out))
                heapq.heappush(events, (due_out, order, "out", datagram, emulator.peer))
                next_tick += dt
                if clock() > next_tick:  # fell more than a period behind: skip, do not burst
                    overruns += 1
                    next_tick = clock() + dt
    finally:
        sock.close()
    return {**emulator.report(), "tick_overruns": overruns}
