"""A robot emulator behind the wire protocol: the replica as a UDP robot (Sec. IV-A1, V-B).

Serves, at f = 40 Hz on 127.0.0.1, what a robot driver would:

* each period k (robot clock ``t_k = t_0 + k / f``): sample the replica's sensors, add noise and
  encoder quantisation (``q = 2 pi / 2^bits`` on actuator and spring encoders), send the
  SENSOR_FRAME after a latency of a few ms; then step the replica over [t_k, t_k+1] as soon as the
  command answering frame k arrives (the paper's ahead pMPC has the command ready at once, Sec.
  III-D), or at the latest ``step_margin`` before t_k+1 with the last valid command;
* applied command = that COMMAND, passed through :func:`eed.actuation.clamp_actuator_velocities`
  (a driver enforces limits too), or zero (hold position) when the e-stop is latched or when the
  watchdog fires: no valid command may act for more than ``watchdog_timeout`` = 100 ms, i.e. the
  period holds when ``t_k+1 - t_cmd > 0.1 s``; a frame's ``u_applied`` is the command of the period
  that led to it;
* distance: the replica is sagittal, its forward hip travel x is mapped onto the boom circle,
  ``boom_angle = x / r_boom`` and the IMU reports ``psi_z = wrap(boom_angle)`` plus noise (Sec. V-B);
* every datagram is decoded strictly and passed through a :class:`SequenceGuard`; malformed,
  stale, out-of-order and replayed packets are counted in :attr:`Emulator.rejected` and never
  acted on.

The replica is the MuJoCo model :class:`eed.sim.env.WalkerEnv` (:class:`SimReplica`); with
``stand_in=True`` (``--stand-in``), :class:`StandInDynamics` is used instead, which is NOT a robot
model (see there) and only exercises the wire, the watchdog and the logs quickly.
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
from hardware.interface import (STATUS_ESTOP, STATUS_FAULT, STATUS_JOINT_LIMIT, STATUS_STAND_IN,
                                STATUS_WATCHDOG_HOLD, BoomParams, HardwareFrame, wrap_angle)
from hardware.safety import SafetyParams


# Deviation (deviations.md H3): the paper gives no sensor or link characteristics; these are chosen.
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
    step_margin: float = param(
        0.004, "-", "s",
        "chosen here: a period's replica step starts at the latest this long before the next sample "
        "(one WalkerEnv step takes ~1-2 ms on this machine)",
    )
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

    def reset(self, seed: int | None = None, terrain: str = "flat", initial_speed: float = 0.0) -> SensorFrame:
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
    """Forward hip travel x since the reset (m), from the replica's ground truth (0 without one):
    ``extras["distance"]`` of :class:`eed.sim.env.WalkerEnv`, ``extras["P_x"]`` of the stand-in."""
    for key in ("distance", "P_x"):
        if key in frame.extras:
            return float(frame.extras[key])
    return 0.0


def terrain_height_range(name: str) -> float:
    """Terrain name of a RESET -> maximum ground height h_max (m): "flat" -> 0, "roughNN" -> NN mm
    (Sec. V-A3 uses 0-10 mm and 0-15 mm)."""
    if name == "flat":
        return 0.0
    if name.startswith("rough") and name[5:].isdigit():
        return int(name[5:]) * 1e-3
    raise ValueError(f"unknown terrain {name!r} (flat, rough10, rough15, ...)")


class SimReplica:
    """The MuJoCo replica (:class:`eed.sim.env.WalkerEnv`) behind the emulator; one compiled env per
    terrain, chosen by each RESET. ``command_latency`` (ms): the servo side's own delay
    (``eed.sim.robot.ReplicaParams.command_latency``), on top of the link's."""

    is_stand_in = False

    def __init__(self, robot: RobotParams = RobotParams(), command_latency: float = 0.0) -> None:
        self.robot = robot
        self.command_latency = float(command_latency)
        self._envs: dict[str, object] = {}
        self.env = self._get("flat")

    def _get(self, terrain: str):
        if terrain not in self._envs:
            from eed.sim.env import WalkerEnv
            from eed.sim.robot import ReplicaParams
            from eed.sim.terrain import TerrainParams

            self._envs[terrain] = WalkerEnv(robot=self.robot, replica=ReplicaParams(command_latency=self.command_latency),
                                            terrain=TerrainParams(h_max=terrain_height_range(terrain)))
        return self._envs[terrain]

    def reset(self, seed: int | None = None, terrain: str = "flat", initial_speed: float = 0.0) -> SensorFrame:
        self.env = self._get(terrain)
        return self.env.reset(seed=0 if seed is None else int(seed), initial_speed=initial_speed)

    def step(self, u: np.ndarray) -> SensorFrame:
        return self.env.step(u)


def make_replica(stand_in: bool = False, robot: RobotParams = RobotParams(), command_latency: float = 0.0):
    """The MuJoCo replica (:class:`SimReplica`, with the servo-side ``command_latency`` in ms), or
    :class:`StandInDynamics` when asked for or when ``eed.sim`` cannot be imported."""
    if not stand_in:
        try:
            return SimReplica(robot, command_latency)
        except ImportError:
            pass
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
        self.fault = False
        """The replica failed (diverged): hold, report STATUS_FAULT until the next RESET."""
        self.u_cmd = np.zeros(4)
        self.cmd_seq = 0
        self.t_cmd = -math.inf
        self.holds = 0
        self.clamped = 0
        self.ticks = 0
        self.cmd_answers = 0
        self.stand_in = bool(getattr(self.replica, "is_stand_in", False))
        self._sensor = self.replica.reset(seed=seed)
        self._t_sample = -math.inf
        self._last_u, self._last_status = np.zeros(4), 0
        self.step_pending = False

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
            self.cmd_answers = msg.sensor_seq
        elif isinstance(msg, P.EStop):
            self.estopped = True
        elif isinstance(msg, P.Reset):
            try:
                self._sensor = self.replica.reset(seed=msg.seed, terrain=msg.terrain,
                                                  initial_speed=msg.initial_speed)
            except ValueError:  # e.g. an unknown terrain name: refuse, keep the current trial
                self.accepted["RESET"] -= 1
                return self._reject("bad_reset")
            self.trial += 1
            self.estopped = self.fault = False
            self.u_cmd, self.t_cmd = np.zeros(4), -math.inf
            self._last_u, self._last_status = np.zeros(4), 0
            self.step_pending = False
        return None

    def _reject(self, reason: str) -> str:
        self.rejected[reason] += 1
        return reason

    # --- 40 Hz period: sample at t_k, then one replica step for [t_k, t_k+1] ------------------------
    def applied_command(self, t_sample: float) -> tuple[np.ndarray, int]:
        """Command for the period that starts at ``t_sample`` and its status bits. Watchdog: it is
        applied only if it will not have acted past ``t_cmd + watchdog_timeout``, i.e. when
        ``t_sample + dt - t_cmd <= 0.1 s``; otherwise zero velocity (hold position)."""
        if self.fault:
            return np.zeros(4), STATUS_FAULT
        if self.estopped:
            return np.zeros(4), STATUS_ESTOP
        if t_sample + self.robot.dt - self.t_cmd > self.params.watchdog_timeout:  # also in `commanded`
            return np.zeros(4), STATUS_WATCHDOG_HOLD
        u = clamp_actuator_velocities(self.u_cmd, self._sensor.theta, self.robot)
        if not np.array_equal(u, self.u_cmd):
            self.clamped += 1
        return u, 0

    @property
    def commanded(self) -> bool:
        """A controller is commanding the period sampled last: no e-stop, no fault, and the
        watchdog would let its last command act (the test of :meth:`applied_command`)."""
        return (not self.fault and not self.estopped
                and self._t_sample + self.robot.dt - self.t_cmd <= self.params.watchdog_timeout)

    def sample(self, now: float) -> tuple[HardwareFrame, bytes]:
        """Sample the sensors at ``now`` = t_k; returns the frame and its SENSOR_FRAME datagram.
        ``u_applied`` and the hold bits describe the period that led to this state."""
        if self.step_pending:  # the previous period was never stepped (only if driven by hand)
            self.advance()
        s = self._sensor
        status = self._last_status
        if not within_joint_limits(s.theta, self.robot):
            status |= STATUS_JOINT_LIMIT
        if self.stand_in:
            status |= STATUS_STAND_IN
        self.seq += 1
        frame = HardwareFrame(seq=self.seq, stamp=now, sensor=self.measure(s),
                              imu_yaw=self._imu_yaw(s), boom_angle=forward_position(s) / self.boom.radius,
                              u_applied=self._last_u, status=status, trial=self.trial, cmd_seq=self.cmd_seq,
                              cmd_age=now - self.t_cmd)
        self._t_sample = now
        self.step_pending = True
        self.ticks += 1
        return frame, P.encode_sensor_frame(frame, session=self.session)

    @property
    def answered(self) -> bool:
        """True once a valid command answering the latest frame (its ``sensor_seq``) has arrived."""
        return self.cmd_answers == self.seq

    def advance(self) -> None:
        """Step the replica over the period sampled last, with :meth:`applied_command`.

        # Deviation (deviations.md H2): a command that arrives a few ms into its period (latency +
        # the controller's compute) acts from the period's start: MuJoCo's 25 ms step is one call
        # of eed.sim and is not split here. A command later than ``step_deadline`` acts only from
        # the next period.
        """
        u, status = self.applied_command(self._t_sample)
        if status & STATUS_WATCHDOG_HOLD:
            self.holds += 1
        if not self.fault:
            try:
                self._sensor = self.replica.step(u)
            except FloatingPointError:  # the simulation diverged: a fault, as a driver would report
                self.fault = True
                status, u = STATUS_FAULT, np.zeros(4)
        self._last_u, self._last_status = u, status
        self.step_pending = False
        self.last_period = {"seq": self.seq, "t_start": self._t_sample, "t_cmd": self.t_cmd,
                            "cmd_seq": self.cmd_seq, "answered": self.answered, "u": u, "status": status}

    def tick(self, now: float) -> tuple[HardwareFrame, bytes]:
        """:meth:`sample` then :meth:`advance` at once (commands must have been received before)."""
        out = self.sample(now)
        self.advance()
        return out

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
        return {"ticks": self.ticks, "trial": self.trial, "watchdog_hold_ticks": self.holds, "fault": self.fault,
                "robot_side_clamps": self.clamped, "estop": self.estopped, "stand_in": self.stand_in,
                "accepted": dict(self.accepted), "rejected": dict(self.rejected),
                "rejected_total": sum(self.rejected.values())}


def serve(emulator: Emulator, host: str = "127.0.0.1", port: int = 0, max_seconds: float | None = None,
          ready=None, clock=time.monotonic, log=None) -> dict:
    """Run ``emulator`` on a UDP socket at 40 Hz until ``max_seconds`` (robot clock) have passed.

    ``ready(port)`` is called once the socket is bound; ``log`` (a :class:`hardware.log.TrialLog`)
    records every frame as sent and every period as stepped (``period`` records), the robot-side
    black box. Inbound datagrams become visible to the
    emulator ``latency_in`` after arrival, outbound frames leave ``latency_out`` after sampling.
    After a sample the replica is stepped as soon as the command answering that frame arrives, or at
    ``step_deadline = t_k + dt - step_margin`` with the last valid command (watchdog permitting).
    Returns :meth:`Emulator.report` plus the tick overruns and the periods stepped without an answer
    (all of them, and those while a controller was commanding, i.e. not in a watchdog hold: the
    robot's view of late commands; :mod:`hardware.safety` defines the controller's deadline miss).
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
    step_deadline = -math.inf
    late_commands = 0
    late_while_commanded = 0  # the same, only while a controller is commanding (no watchdog hold)
    try:
        while max_seconds is None or clock() - t0 < max_seconds:
            now = clock()
            wake = [next_tick]
            if events:
                wake.append(events[0][0])
            if emulator.step_pending:
                wake.append(step_deadline)
            readable, _, _ = select.select([sock], [], [], max(0.0, min(wake) - now))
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
            if emulator.step_pending and (emulator.answered or now >= step_deadline):
                late_commands += not emulator.answered
                commanded = emulator.commanded
                late_while_commanded += commanded and not emulator.answered
                emulator.advance()
                if log is not None:
                    log.append({"kind": "period", **emulator.last_period})
            if now >= next_tick:
                frame, datagram = emulator.sample(now)
                step_deadline = now + dt - emulator.params.step_margin
                if log is not None:
                    log.sensor(frame)
                order += 1
                due_out = max(due_out, now + emulator.latency(emulator.params.latency_out))
                heapq.heappush(events, (due_out, order, "out", datagram, emulator.peer))
                next_tick += dt
                if clock() > next_tick:  # fell more than a period behind: skip, do not burst
                    overruns += 1
                    next_tick = clock() + dt
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM (see hardware.cli): stop and report
        pass
    finally:
        sock.close()
    return {**emulator.report(), "tick_overruns": overruns, "periods_without_answer": late_commands,
            "periods_without_answer_while_commanded": late_while_commanded}
