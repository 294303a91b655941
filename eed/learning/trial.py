"""One trial of the MBRL loop (Sec. III-D, Fig. 4): 40 Hz steps until a termination condition.

A trial resets the robot, lets it settle (the environment does), starts the gait in DS and repeats

1. the agent reads the sensor frame and returns four actuator velocity commands (its ahead plan of
   the previous step, or the theoretical control u*, mapped through the controller and the clamp);
2. the robot executes them for 25 ms;
3. the agent records the transition ``(x_t, u_t, x_{t+1})``;
4. the termination conditions of Sec. III-D are checked with the CoM from the support leg
   (``P_z <= 0.35 m`` fall, ``P_x_dot <= -0.75 m/s`` falling back, target distance reached).

Everything needed to replay the trial (per-step time, MuJoCo qpos when the robot is simulated, phase,
energies, the planner's predicted energies) goes into the trial log.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from eed.observation import SensorFrame
from eed.params import RobotParams


class Agent(Protocol):
    """What a trial needs from the learning agent (implemented by :class:`eed.learning.agent.WalkingAgent`)."""

    def begin_trial(self, frame: SensorFrame, trial: int) -> None: ...

    def act(self, frame: SensorFrame) -> np.ndarray: ...

    def observe(self, next_frame: SensorFrame) -> dict: ...

    def com_from_support(self, frame: SensorFrame) -> tuple[float, float]: ...


class Robot(Protocol):
    """What a trial needs from a robot (the MuJoCo replica ``eed.sim.env.WalkerEnv``, or hardware)."""

    def reset(self, seed: int = 0, **kwargs) -> SensorFrame: ...

    def step(self, u_act) -> SensorFrame: ...

    @property
    def distance(self) -> float: ...


@dataclass
class TrialResult:
    """Outcome of one trial."""

    steps: int
    distance_m: float
    reason: str
    success: bool
    wall_s: float
    log: dict = field(default_factory=dict)

    @property
    def samples_s(self) -> float:
        return self.steps / RobotParams().f_control

    def metrics(self) -> dict:
        return {"samples_s": self.samples_s, "distance_m": round(self.distance_m, 4),
                "success": self.success, "reason": self.reason, "wall_s": round(self.wall_s, 3)}


def termination(distance: float, P_z: float, P_x_dot: float, target: float,
                P_z_fall: float = 0.35, P_x_dot_back: float = -0.75) -> str | None:
    """Sec. III-D: ``"fall"`` (P_z <= 0.35 m), ``"back"`` (P_x_dot <= -0.75 m/s), ``"target"``."""
    if not np.isfinite(P_z) or P_z <= P_z_fall:
        return "fall"
    if P_x_dot <= P_x_dot_back:
        return "back"
    if distance >= target:
        return "target"
    return None


def run_trial(robot: Robot, agent: Agent, *, trial: int, seed: int, target_distance: float,
              max_steps: int, on_step: Callable[[dict], None] | None = None,
              on_flush: Callable[[dict, bool], None] | None = None, flush_every: int = 200,
              reset_kwargs: dict | None = None) -> TrialResult:
    """Run one trial; ``on_step(record)`` sees every step's log record (the live viewer),
    ``on_flush(log, final)`` receives the log so far every ``flush_every`` steps (crash safety;
    ``final`` False: the caller may write it in the background) and once more with ``final`` True when
    a Ctrl-C or a crash ends the trial (write it before returning: the process is about to end)."""
    t0 = time.perf_counter()
    frame = robot.reset(seed=seed, **(reset_kwargs or {}))
    agent.begin_trial(frame, trial)
    if hasattr(agent, "on_command"):
        # a robot with a real-time link takes the command before the agent plans the next step
        agent.on_command = getattr(robot, "send_now", None)
        agent.plan_until = getattr(robot, "plan_until", None)  # and tells when the plan must end
        # ... and may have it made on a helper thread, not waited for (a late plan: u* that step)
        agent.plan_in_background = bool(getattr(robot, "plan_in_background", False))
    log: dict[str, list] = {}
    steps = 0
    try:
        steps, reason = _steps(robot, agent, frame, trial, target_distance, max_steps, on_step,
                               on_flush, flush_every, log)
    except BaseException:
        # Ctrl-C or a crash: hand the samples so far to the caller (partial.npz) before giving up
        if on_flush is not None and log:
            on_flush(log, True)
        raise
    end = getattr(robot, "end_trial", None)
    if callable(end):
        end(reason)
    return TrialResult(steps=steps, distance_m=float(_distance(robot)), reason=reason,
                       success=reason == "target", wall_s=time.perf_counter() - t0, log=log)


def _steps(robot, agent, frame, trial, target_distance, max_steps, on_step, on_flush, flush_every,
           log) -> tuple[int, str]:
    reason, steps = "timeout", 0
    for steps in range(1, max_steps + 1):
        command = agent.act(frame)
        next_frame = robot.step(command)
        record = agent.observe(next_frame)
        P_z, P_x_dot = agent.com_from_support(next_frame)
        distance = _distance(robot)
        agent.distance = distance  # the gait speed may depend on it (alternating v_p, Fig. 10)
        record.update(t=next_frame.t, distance=distance, command=command)
        qpos = getattr(getattr(robot, "data", None), "qpos", None)
        if qpos is not None:
            record["qpos"] = np.array(qpos)
        for key, value in record.items():
            log.setdefault(key, []).append(value)
        if on_step is not None:
            on_step({**record, "trial": trial})
        if on_flush is not None and steps % flush_every == 0:
            on_flush(log, False)
        frame = next_frame
        # Interpretation L2: a simulator judges falling from the true hip state (the experimenter's
        # view); a robot without one uses the CoM from the support leg (Table I).
        truth = getattr(robot, "hip_state", None)
        if callable(truth):
            hip = truth()
            P_z, P_x_dot = hip.z, hip.x_dot  # hip height above the floor z = 0 (terrain <= 15 mm)
        why = termination(distance, P_z, P_x_dot, target_distance)
        # a robot's safety layer may end the trial itself (joint limit, e-stop: Sec. III-D)
        why = why or getattr(robot, "trial_end", None)
        if why is not None:
            reason = why
            break
    return steps, reason


def _distance(robot) -> float:
    """Distance walked (m): the replica's ``distance`` property, or a robot's ``distance()`` method."""
    d = robot.distance
    return float(d() if callable(d) else d)


def log_arrays(log: dict) -> dict[str, np.ndarray]:
    """Stack a trial log into ``log_<key>`` arrays for :class:`eed.learning.rundir.RunDir`."""
    out = {}
    for key, values in log.items():
        try:
            out[f"log_{key}"] = np.asarray(values)
        except ValueError:  # ragged (e.g. predictions missing on some steps): pad with NaN
            width = max(np.size(v) for v in values)
            arr = np.full((len(values), width), np.nan)
            for i, v in enumerate(values):
                v = np.ravel(np.asarray(v, dtype=float))
                arr[i, :v.size] = v
            out[f"log_{key}"] = arr
    return out
