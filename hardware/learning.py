"""The learning loop on a robot: the replica's step interface over any :class:`Robot` (Sec. III-D, V-B).

``eed learn --robot HOST:PORT`` calls :func:`robot_env`, which returns a :class:`HardwareEnv`.
It offers what :func:`eed.learning.trial.run_trial` asks of the MuJoCo replica, so the loop runs
unchanged:

* ``reset(seed) -> SensorFrame``: start a trial on the robot (RESET; on hardware the operator has
  placed the robot), first frame;
* ``step(u) -> SensorFrame``: send four actuator velocities through the safety layer, then block for
  the robot's next 40 Hz frame (the robot is the clock; the time from a frame's arrival to its
  command is what the 25 ms deadline counts, :mod:`hardware.safety`);
* ``send_now(u)``: the ahead scheme of Sec. III-D on hardware -- send the command of this period
  as soon as it is known, *before* planning the next one; the following ``step(u)`` with the same
  command then only waits for the next frame. A loop that plans before it returns the command
  (``WalkingAgent.act`` today) puts the whole pMPC inside the latency; one that calls ``send_now``
  between the command and the plan leaves only the energy state and the controller there;
* ``distance``: the distance walked along the boom, d = r_boom * accumulated IMU z-rotation (Sec. V-B);
* ``trial_end``: None, or why the safety layer ended the trial on hardware (``"joint_limit"``,
  ``"estop"``; Sec. III-D) -- the loop should stop the trial when it is set.

Every frame, command and timing is appended to a :class:`hardware.log.TrialLog` as it happens.
While a trial runs, automatic garbage collection is off (:class:`hardware.realtime.TrialGC`), and
:func:`robot_env` gives the controller real-time priority where the OS permits
(:func:`hardware.realtime.enter_realtime`), during the trials only (the refit between them runs at
the normal policy, :class:`hardware.realtime.TrialPriority`).
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from pathlib import Path

import numpy as np

from eed.observation import SensorFrame
from hardware.interface import BoomParams, HardwareFrame, YawAccumulator, distance_walked
from hardware.log import TrialLog
from hardware.realtime import (RealtimeParams, RealtimeStatus, StealClock, ThreadSchedClock, TrialGC,
                               TrialPriority, controller_cpus, enter_realtime, env_flag, thread_faults)
from hardware.safety import KeyboardEStop, SafeRobot


class HardwareEnv:
    """A :class:`SafeRobot` with the replica's ``reset/step/distance`` interface.

    It deliberately has no ``hip_state``: a robot knows its CoM only from the support leg (Table I),
    and ``run_trial`` then judges falls from that estimate, as on the paper's hardware."""

    is_hardware = True
    """Marker for the learning loop (e.g. to use PlannerParams.delta_hw = 0.6 rad/s, Sec. IV-C4)."""

    def __init__(self, robot: SafeRobot, log: TrialLog | None = None, boom: BoomParams = BoomParams(),
                 terrain: str = "flat", trial_gc: TrialGC | None = None) -> None:
        if not isinstance(robot, SafeRobot):
            raise TypeError("HardwareEnv needs the robot behind the safety layer (hardware.safety.SafeRobot)")
        self.robot = robot
        self.log = log
        self.boom = boom
        self.terrain = terrain
        self.yaw = YawAccumulator()
        self.frame: HardwareFrame | None = None
        self.trial = 0
        self._end_logged = False
        self._t_step = time.monotonic()
        self._sent: np.ndarray | None = None
        self._t_sent = 0.0
        self._arrival_answered: float | None = None
        self._plan_reserve = RealtimeParams().plan_reserve
        self.plan_thread_wanted = plan_thread_from_environment()
        """With a link on the wall clock: the agent plans ahead on a helper thread and does not wait
        for a late plan (:attr:`plan_in_background`)."""
        self.keyboard: KeyboardEStop | None = None
        self.gc = trial_gc if trial_gc is not None else TrialGC(enabled=False)
        """With ``TrialGC()`` (as :func:`robot_env` passes): collection off while a trial runs
        (collect + freeze at reset, back on at end_trial / close). Off by default, because a
        caller that never ends its trials would leave the process without collection."""
        self.realtime: RealtimeStatus | None = None
        self.priority = TrialPriority(None)
        """SCHED_FIFO during trials only (:class:`hardware.realtime.TrialPriority`): the refit between
        trials runs at the normal policy, so the kernel's 5 % reserve for normal tasks is not taken
        back inside the next trial."""
        self.realtime_wanted = False
        """Enter real-time scheduling at the first :meth:`reset`, in the thread that runs the loop
        (a thread's policy and affinity are its own: threads started before, e.g. a viewer's,
        keep theirs; threads started later by the loop inherit them)."""
        self.steal = StealClock()
        """Hypervisor steal of this process's CPUs, logged per step (the part of a late step no
        code or scheduling inside the machine can remove)."""
        self._steal_last = math.nan
        self.sched: ThreadSchedClock | None = None
        """The loop thread's CPU and run-queue time (created at the first :meth:`reset`, in that thread)."""
        self._sched_last = (math.nan, math.nan)
        self._faults_last = (0, 0)
        self._ready: dict = {}
        self.trace_path: str | None = None
        """With a path (``EED_HW_TRACE``), a :class:`hardware.trace.StackSampler` records the loop
        thread's stack and keeps each late step's samples, from its frame's arrival to its command
        (latency > 20 ms)."""
        self.sampler = None
        self.stallwatch = None
        """The stall watch process (:mod:`hardware.stalls`), started with real-time scheduling at the
        first :meth:`reset`: SCHED_FIFO 5 above the loop on its CPU, writing ``<log>.stalls.jsonl``."""

    def _sensor(self, frame: HardwareFrame) -> SensorFrame:
        """The frame for the learner, with the hardware-only readings in ``extras``."""
        extras = {"imu_yaw": frame.imu_yaw, "boom_angle": frame.boom_angle, "status": frame.status,
                  "seq": frame.seq, "stamp": frame.stamp, "distance": self.distance,
                  "u_applied": frame.u_applied}
        return dataclasses.replace(frame.sensor, extras=extras)

    def reset(self, seed: int = 0, initial_speed: float = 0.0, **kwargs) -> SensorFrame:
        """Start a trial, moving forward at ``initial_speed`` (m/s; the emulator's replica starts so,
        a robot's operator launches it so). The replica's ``initial_pose`` does not exist on a robot
        and is refused if given."""
        for key, value in kwargs.items():
            if value is not None:
                raise ValueError(f"a robot cannot be reset with {key}={value!r}")
        self.wait_for_rearm()
        if self.realtime_wanted and self.realtime is None:
            self.realtime = enter_realtime(RealtimeParams().controller_priority, controller_cpus())
            self.priority = TrialPriority(self.realtime)
            self.steal.close()
            self.steal = StealClock(self.realtime.cpus)
            if self.log is not None:
                self.log.event("realtime", **self.realtime.as_dict())
        # before the trial starts: starting a process takes tens of ms
        if (self.stallwatch is None and self.log is not None and self.realtime is not None
                and self.realtime.policy == "SCHED_FIFO" and stallwatch_from_environment()):
            from hardware.stalls import spawn

            self.stallwatch = spawn(str(self.log.path) + ".stalls.jsonl", self.realtime.cpus,
                                    self.realtime.level + 5)
        if self.trace_path is not None and self.sampler is None:
            from hardware.trace import StackSampler

            fifo = self.realtime is not None and self.realtime.policy == "SCHED_FIFO"
            self.sampler = StackSampler(self.trace_path).start(
                self.realtime.level + 5 if fifo else None, self.realtime.cpus if fifo else None)
        self.gc.begin()  # a full collection now, none inside the 40 Hz loop
        self.priority.begin()  # real-time again, for the trial only
        frame = self.robot.start_trial(seed=seed, terrain=self.terrain, initial_speed=float(initial_speed))
        clock = getattr(self.robot, "clock", time.monotonic)
        t_started, arrival = clock(), getattr(self.robot, "frame_arrival", None)
        self.trial = frame.trial
        self._end_logged = False
        self.yaw.reset()
        self.yaw.update(frame.imu_yaw)
        self.frame = frame
        if self.log is not None:
            self.log.trial_start(frame.trial, seed=seed, terrain=self.terrain, initial_speed=initial_speed)
            self.log.sensor(frame)
        self._t_step = time.monotonic()
        self._sent = None
        self._steal_last = self.steal.read() if self.log is not None else math.nan
        if self.sched is None and self.log is not None:
            self.sched = ThreadSchedClock()
        self._sched_last = self.sched.read() if self.sched is not None else (math.nan, math.nan)
        self._faults_last = thread_faults()
        # where the first step's latency went before its compute started: in its timing record
        self._ready = {"arrival_to_started": t_started - arrival if arrival is not None else math.nan,
                       "started_to_ready": clock() - t_started}
        starts = self.robot.link_start_times
        if starts and "woken" in starts and arrival is not None:
            # a UDP link: where the time from the RESET to the trial's start went
            self._ready.update(reset_to_arrival=arrival - starts["reset_sent"],
                               arrival_to_woken=starts["woken"] - arrival,
                               woken_to_started=t_started - starts["woken"],
                               resets_sent=starts["resets"], old_frames_after_reset=starts["old_frames"])
        return self._sensor(frame)

    def send_now(self, u_act) -> np.ndarray:
        """Send the command answering the current frame now (through the safety layer) and return
        what went to the wire; :meth:`step` with the same command then does not send it again."""
        self._misses_before = self.robot.deadline_misses
        self._arrival_answered = self.robot.frame_arrival
        t0 = time.monotonic()
        sent = self.robot.send(u_act)
        self._t_sent, self._t_send_call = time.monotonic(), t0
        self._sent, self._u_requested = sent, np.array(u_act, dtype=float)
        self._latency = self.robot.last_latency
        if self.log is not None:
            self.log.encode_deferred()  # the last frame's records, now that its command has left
        return sent

    @property
    def plan_in_background(self) -> bool:
        """Whether the learning loop should plan ahead on a helper thread (``WalkingAgent``; read by
        ``run_trial``): on a link whose frames arrive on the wall clock (``time.monotonic``: a
        robot, the UDP emulator), unless ``EED_HW_PLAN_THREAD=0``. A plan still running when the
        next frame arrives then never delays that frame's command (the step takes u*). Not on an
        in-process link, whose next frame is there at once."""
        return self.plan_thread_wanted and getattr(self.robot.robot, "clock", None) is time.monotonic

    def plan_until(self) -> float | None:
        """The ``time.monotonic()`` by which the work after this step's command (the ahead plan)
        must end: the next frame is due one period after this one arrived, less
        ``RealtimeParams.plan_reserve`` for the rest of the cycle. None before a command was sent
        or where the link keeps no arrival time on ``time.monotonic``."""
        arrival = self._arrival_answered
        if arrival is None or getattr(self.robot, "clock", None) is not time.monotonic:
            return None
        return arrival + self.robot.safety.deadline - self._plan_reserve

    def step(self, u_act) -> SensorFrame:
        """Send ``u_act`` (unless :meth:`send_now` already sent it for this frame), then block for
        the next frame. Its ``timing`` record (s): ``compute`` frame read -> command sent,
        ``latency`` frame arrival -> command sent (what the deadline counts), ``send`` the send
        call, ``after`` command sent -> this call (work done after sending: the plan, with
        send_now), ``wait`` blocked for the next frame, ``steal`` hypervisor steal of the
        controller's CPUs since the previous command (covers this command's latency; 10 ms ticks;
        NaN where unknown), ``cpu`` and ``runq`` the loop thread's time on a CPU and waiting on a run
        queue over the same window (:class:`hardware.realtime.ThreadSchedClock`), ``majflt``,
        ``minflt`` the loop thread's major and minor page faults since the previous step (and, on a
        trial's first step, ``arrival_to_started`` and ``started_to_ready``: from its frame's arrival
        to ``start_trial`` returning, then to the end of :meth:`reset`; on a UDP link also
        ``reset_to_arrival``, ``arrival_to_woken``, ``woken_to_started``, ``resets_sent``,
        ``old_frames_after_reset``), ``t_sent`` the
        command's time (``time.monotonic``; with the latency it places the step against the stall
        watch, :mod:`hardware.stalls`), ``misses``
        the safety layer's running deadline-miss count."""
        t_call = time.monotonic()
        requested = np.array(u_act, dtype=float)
        early = self._sent is not None and np.array_equal(requested, self._u_requested, equal_nan=True)
        if not early:
            self.send_now(requested)
        sent, t0, t1 = self._sent, self._t_send_call, self._t_sent
        misses = self._misses_before
        latency = self._latency
        # steal since the previous command: covers this command's latency window, off its path
        steal_now = self.steal.read() if self.log is not None else math.nan
        steal, self._steal_last = steal_now - self._steal_last, steal_now
        sched_now = self.sched.read() if self.sched is not None else (math.nan, math.nan)
        cpu, runq = (a - b for a, b in zip(sched_now, self._sched_last))
        self._sched_last = sched_now
        faults_now = thread_faults()
        majflt, minflt = (a - b for a, b in zip(faults_now, self._faults_last))
        self._faults_last = faults_now
        t_read0 = time.monotonic()
        frame = self.robot.read()
        t2 = time.monotonic()
        self._sent = None
        self.yaw.update(frame.imu_yaw)
        if self.log is not None:
            # deferred: encoded by the next send_now, after this frame's command has left
            self.log.command(frame.seq, u_act, sent, answered=self.frame.seq, defer=True,
                             deadline_miss=self.robot.deadline_misses > misses, sent_early=early)
            self.log.sensor(frame, defer=True)
            self.log.timing(frame.seq, defer=True, compute=t0 - self._t_step, send=t1 - t0,
                            after=t_call - t1 if early else 0.0, wait=t2 - t_read0,
                            latency=latency if latency is not None else float("nan"),
                            misses=self.robot.deadline_misses, steal=steal, cpu=cpu, runq=runq, t_sent=t1,
                            majflt=majflt, minflt=minflt, **self._ready)
            self._ready = {}
            if self.robot.trial_end is not None and not self._end_logged:
                self.log.event(self.robot.trial_end, trial=self.trial)
                self._end_logged = True
        if self.sampler is not None and latency is not None and latency > 0.020:
            self.sampler.keep(self.frame.seq, t1 - latency, t1)  # the late frame: arrival -> command
        self.frame = frame
        self._t_step = t2
        return self._sensor(frame)

    @property
    def distance(self) -> float:
        """Distance walked since the trial started, m: r_boom * accumulated IMU z-rotation."""
        return distance_walked(self.yaw.total, self.boom)

    @property
    def trial_end(self) -> str | None:
        return self.robot.trial_end

    def wait_for_rearm(self, poll: float = 0.05, timeout: float | None = None) -> None:
        """After an e-stop, block until the operator re-arms ('r' on the keyboard, or
        ``robot.rearm()`` from the viser page); an operator quit ('q') raises KeyboardInterrupt,
        which ``eed learn`` turns into "samples saved, continue with --resume"."""
        switch = self.robot.switch
        if not switch.engaged:
            return
        print(f"e-stop engaged ({switch.reason}): make the robot safe, then press 'r' to re-arm "
              "or 'q' to stop", flush=True)
        t_end = None if timeout is None else time.monotonic() + timeout
        while switch.engaged:
            if switch.quit_requested:
                raise KeyboardInterrupt("operator quit")
            if t_end is not None and time.monotonic() > t_end:
                raise TimeoutError("the e-stop was not re-armed")
            time.sleep(poll)
        self.robot.rearm()

    def log_step(self, record: dict) -> None:
        """Append the learning loop's per-step record (state, control, planner outputs such as
        ``plan_ms``, ``pred_E_mean``) as a ``planner`` record of the frame just read. Pass it as (part
        of) ``run_trial``'s ``on_step``."""
        if self.log is not None and self.frame is not None:
            small = {k: v for k, v in record.items() if k not in ("qpos", "trial")}
            self.log.planner(self.frame.seq, defer=True, **small)  # encoded after the command

    def end_trial(self, reason: str) -> None:
        """Record the end of a trial and hold the robot (zero velocity) until the next reset."""
        self.robot.send(np.zeros(4))
        self._sent = None
        self.gc.end()
        if self.log is not None:
            self.log.trial_end(self.trial, reason, distance=self.distance, **self.robot.report())
        self.priority.end()  # the refit that follows is not real-time work

    def close(self) -> None:
        self.gc.end()
        self.priority.end()
        self.steal.close()
        if self.sched is not None:
            self.sched.close()
        if self.sampler is not None:
            self.sampler.close()
        if self.stallwatch is not None:
            self.stallwatch.terminate()
            try:
                self.stallwatch.wait(timeout=2.0)
            except Exception:  # noqa: BLE001 - never let the watch keep a run from closing
                self.stallwatch.kill()
        try:
            self.robot.close()
        finally:
            if self.keyboard is not None:
                self.keyboard.stop()
            if self.log is not None:
                self.log.close()


def default_log_path() -> Path:
    """``runs/hardware/robot-<UTC time>.eedlog``: where :func:`robot_env` logs unless told otherwise."""
    return Path("runs") / "hardware" / time.strftime("robot-%Y%m%d-%H%M%S.eedlog", time.gmtime())


def realtime_from_environment() -> bool:
    """``EED_HW_REALTIME=0`` turns the controller's real-time setup off (default on)."""
    return env_flag("EED_HW_REALTIME", True)


def plan_thread_from_environment() -> bool:
    """``EED_HW_PLAN_THREAD=0`` makes the loop plan ahead in its own thread, waiting for each plan
    (default: on a helper thread, :attr:`HardwareEnv.plan_in_background`)."""
    return env_flag("EED_HW_PLAN_THREAD", True)


def stallwatch_from_environment() -> bool:
    """``EED_HW_STALLWATCH=0`` turns the stall watch off (default on, with real-time scheduling)."""
    return env_flag("EED_HW_STALLWATCH", True)


def robot_env(address: str, log_path: str | os.PathLike | None = None, timeout: float = 1.0,
              keyboard: bool = True, realtime: bool | None = None) -> HardwareEnv:
    """Connect to the robot at HOST:PORT behind the safety layer. Every trial is logged as it runs
    to ``log_path`` (default :func:`default_log_path`; a run directory should pass its own). With
    ``keyboard`` and a terminal on stdin, 'e'/space = e-stop, 'r' = re-arm, 'q' = quit.
    ``realtime`` (default: :func:`realtime_from_environment`): at the first trial the loop's thread
    gets SCHED_FIFO priority 20 pinned to CPU 0, or nice -10, or stays as it is; one line on stderr
    and a ``realtime`` event in the log say which."""
    from hardware.udp_robot import open_robot

    path = Path(log_path) if log_path is not None else default_log_path()
    path.parent.mkdir(parents=True, exist_ok=True)
    robot = open_robot(address, timeout=timeout)
    log = TrialLog(path, meta={"source": "robot", "address": address, "boom": dataclasses.asdict(BoomParams())})
    env = HardwareEnv(robot, log=log, trial_gc=TrialGC())
    env.realtime_wanted = realtime if realtime is not None else realtime_from_environment()
    env.trace_path = os.environ.get("EED_HW_TRACE") or None
    if keyboard:
        kb = KeyboardEStop(robot.switch)
        if kb.start():
            env.keyboard = kb
    return env
