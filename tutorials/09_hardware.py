# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 09 · Hardware: the robot interface, the safety layer, and the emulator
#
# On the real robot (Sec. IV-A1, V-B) the actuators are velocity-controlled at 40 Hz with a ±6 rad/s limit,
# a trial ends when a joint leaves its hardware range (Sec. III-D: $\theta_1 \in [36.5°, 143.5°]$,
# $\theta_2 \in [-40.5°, 83.5°]$) or when the operator presses the emergency stop, and the distance is read from
# the boom the robot walks around (270° ≈ 8.23 m). `hardware/` implements that side: a `Robot`
# interface, the one safety layer every command passes, a UDP wire protocol, and an emulator that
# serves the MuJoCo replica behind that protocol, so the learning loop runs unchanged against either.
#
# **You will learn**
#
# 1. the layers: controller → `HardwareEnv` → `SafeRobot` → a `Robot` (UDP client, in-process link, or a
#    vendor's driver) → wire → robot/emulator;
# 2. what a hardware frame holds beyond the sensor frame (IMU yaw, boom angle, applied command, status);
# 3. the safety layer at work: the velocity clamp, a bad command, the e-stop latch and re-arm, and the
#    joint-limit end of a trial;
# 4. the boom distance of Sec. V-B;
# 5. a real UDP session with `eed hardware emulate` on 127.0.0.1, and the learning agent on the emulator.

# %%
import json
import subprocess
import sys
import time

import matplotlib.pyplot as plt
import numpy as np

from eed.actuation import CommandError
from eed.learning.agent import WalkingAgent
from eed.learning.config import LearnConfig
from eed.learning.trial import run_trial
from eed.params import DEG, RobotParams
from eed.sim.env import WalkerEnv
from hardware.emulator import Emulator, EmulatorParams, make_replica
from hardware.interface import BoomParams, distance_walked
from hardware.learning import HardwareEnv
from hardware.local import InProcessRobot
from hardware.safety import SafeRobot
from hardware.udp_robot import open_robot

from _figures import FAST, save

robot_params = RobotParams()

# %% [markdown]
# ## 1. A robot behind the safety layer
#
# The emulator is the robot side: each 40 Hz period it samples the replica's sensors, adds noise and
# quantises the encoders (14 bit here, a replica choice — the paper gives no sensor specs), sends the
# frame, and steps the replica with the command that answers it (or holds after 100 ms without one:
# the watchdog). `InProcessRobot` is its link without a socket, on a simulated clock — every frame is
# still encoded and decoded by the wire protocol. `SafeRobot` wraps any robot; a controller given only
# the wrapper cannot get around it.

# %%
emulator = Emulator(make_replica(), seed=0)
safe = SafeRobot(InProcessRobot(emulator))
safe.connect()
frame = safe.start_trial(seed=0)
print(f"trial {frame.trial}, frame {frame.seq} at robot time {frame.stamp:.3f} s, status {frame.status_names()}")
print(f"sensor: theta_act {np.round(frame.sensor.theta_act / DEG, 3)} deg, F_foot {np.round(frame.sensor.F_foot, 1)} N")
print(f"hardware only: imu_yaw {frame.imu_yaw:+.4f} rad, boom_angle {frame.boom_angle:+.4f} rad, "
      f"u_applied {frame.u_applied}")
step = EmulatorParams().encoder_step
print(f"encoder quantum 2 pi / 2^14 = {step * 1e3:.3f} mrad; theta_act / quantum = "
      f"{np.round(frame.sensor.theta_act / step, 6)}")
assert np.allclose(frame.sensor.theta_act / step, np.round(frame.sensor.theta_act / step))

# %% [markdown]
# ## 2. The safety layer at work
#
# `SafeRobot.send` makes every command safe, in this order: e-stop latched or trial ended → zeros; no
# frame yet → zeros; otherwise `eed.actuation.clamp_actuator_velocities` (the package's only clamp:
# ±6 rad/s, and never further beyond a joint limit) with $\theta = \theta^\mathrm{act} + \theta^\mathrm{spr}$ of the last frame (Eq. 38).
# A NaN or misshapen command sends zeros and raises. A command sent more than 25 ms after the frame it
# answers is counted as a deadline miss. We script a short session and record what was asked and what
# left for the wire:

# %%
asked, sent, events = [], [], []


def send_and_read(u, note=""):
    """Send one command through the safety layer, read the next frame, record both."""
    u = np.asarray(u, dtype=float)
    try:
        out = safe.send(u)
    except CommandError:
        out = safe.last_sent
        note = note or "CommandError"
    asked.append(np.where(np.isfinite(u), u, np.nan)), sent.append(out.copy())
    if note:
        events.append((len(sent) - 1, note))
    return safe.read()


for _ in range(10):
    send_and_read(np.zeros(4))
for _ in range(10):                                   # 10 rad/s on theta1 L: clamped to 6
    send_and_read([10.0, 0.0, 0.0, 0.0], "" if events and events[-1][1] == "10 rad/s asked" else "10 rad/s asked")
send_and_read([np.nan, 0, 0, 0], "NaN command")
for _ in range(5):
    send_and_read(np.zeros(4))
safe.estop()
events.append((len(sent), "e-stop"))
for _ in range(10):
    send_and_read([2.0, 0.0, 0.0, 0.0])
report = safe.report()
print(json.dumps(report, indent=1))
assert np.max(np.abs(sent)) <= robot_params.u_max
assert report["estop"] and report["trial_end"] == "estop" and report["commands_zero_estop"] == 10
try:
    safe.start_trial(seed=1)
    raise AssertionError("a new trial must be refused while the e-stop is latched")
except RuntimeError as refused:
    print(f"start_trial refused: {refused}")
safe.rearm()
frame = safe.start_trial(seed=1)
events.append((len(sent), "rearm, new trial"))
print(f"after the operator's rearm(): trial {frame.trial} started, status {frame.status_names()}")

# %% [markdown]
# **The joint-limit end of a trial.** Drive the left thigh backward at 3 rad/s: $\theta_1$ falls toward its lower
# limit of 36.5°. The clamp refuses to drive a joint further once it is beyond its limit, and the safety
# layer ends the trial the moment a frame shows a joint outside its range (Sec. III-D); from then on
# only zeros are sent until a new trial starts.

# %%
theta1_trace, end_step = [], None
for k in range(60):
    frame = send_and_read([-3.0, 0.0, 0.0, 0.0])
    theta1_trace.append(frame.sensor.theta[0])
    if safe.trial_end == "joint_limit" and end_step is None:
        end_step = k
        events.append((len(sent) - 1, "joint limit"))
print(f"theta1 L from {theta1_trace[0] / DEG:.1f} deg; trial ended ({safe.trial_end}) at step {end_step}, "
      f"theta1 = {theta1_trace[end_step] / DEG:.2f} deg (limit {robot_params.theta1_min / DEG} deg)")
assert safe.trial_end == "joint_limit" and theta1_trace[end_step] < robot_params.theta1_min
assert np.all(np.array(sent[-(59 - end_step):]) == 0.0)

# %% [markdown]
# ## 3. Distance on the boom (Sec. V-B)
#
# The robot walks around a boom; the paper counts 270° of boom rotation as ≈ 8.23 m, and measures the
# distance "by combining the IMU's z-rotation readouts and the boom length". The package reads the
# accumulated (unwrapped) IMU z-rotation $\psi_z$ and uses $d = r_\mathrm{boom}(\psi_z - \psi_{z,0})$ with
# $r_\mathrm{boom} = 8.23\ \mathrm{m} / 270°$ (interpretation H1: the boom length itself is not given).

# %%
boom = BoomParams()
print(f"r_boom = {boom.radius:.4f} m; 270 deg -> {distance_walked(270 * DEG, boom):.2f} m; "
      f"one full turn -> {distance_walked(2 * np.pi, boom):.2f} m")
assert abs(distance_walked(boom.target_angle, boom) - boom.target_distance) < 1e-12

# %% [markdown]
# ## 4. The learning agent on the emulated robot
#
# `HardwareEnv` gives a `SafeRobot` the replica's `reset / step / distance` interface, so
# `eed.learning.trial.run_trial` — the same function `eed learn` uses on the replica — runs on it
# unchanged (`eed learn --robot HOST:PORT` does exactly this over UDP). A robot cannot be reset to a
# moving start, so the trial starts from rest in the DS stance; with no model yet the agent explores
# inside the state-aware box (tutorials 07, 08). For comparison, the same agent on the replica itself,
# also from rest:

# %%
env = HardwareEnv(SafeRobot(InProcessRobot(Emulator(make_replica(), seed=3))))
agent = WalkingAgent(LearnConfig(samples_s=10.0, seed=0))
n_steps = 80 if FAST else 400
result = run_trial(env, agent, trial=0, seed=3, target_distance=boom.target_distance, max_steps=n_steps)
boom_distance = np.array(result.log["distance"])
print(f"emulated robot: {result.steps} steps, {result.distance_m:.2f} m along the boom, ended by "
      f"'{result.reason}'; safety layer: {env.robot.report()}")
on_replica = run_trial(WalkerEnv(), WalkingAgent(LearnConfig(samples_s=10.0, seed=0)), trial=0, seed=3,
                       target_distance=boom.target_distance, max_steps=n_steps, reset_kwargs={"initial_speed": 0.0})
print(f"replica from rest: {on_replica.steps} steps, {on_replica.distance_m:.2f} m, ended by '{on_replica.reason}'")
assert result.steps >= 1 and len(agent.dataset) == result.steps
assert result.reason in ("fall", "back", "target", "timeout", "joint_limit", "estop")

# %% [markdown]
# Read this honestly: from rest, the exploring agent does not get going — when we wrote this it was
# stopped within a second on both (on the emulated robot by the falling-back condition, $\dot P_x \le -0.75$ m/s,
# estimated from the noisy encoders; on the replica by a fall). The replica runs of tutorial 08 start
# each trial *moving* at about the speed that holds $E^*$ (interpretation L1), which a robot cannot be
# reset to.
# How the paper's robot got going is not said; the transitions recorded here still go into the DS and
# SS buffers like any others.

# %% [markdown]
# ## 5. A real UDP session on 127.0.0.1
#
# `eed hardware emulate` serves the same emulator on a UDP socket, in real time; it binds the loopback
# address unless told otherwise and stops by itself after `--max-seconds`. `open_robot` connects through
# the safety layer. Here 2 s of zero commands. On the robot clock the frames are exactly 25 ms apart; at
# the controller they arrive with the scheduling noise of this machine, and the emulator's report (printed
# when it stops) counts its tick overruns, the periods it had to step without an answer, watchdog holds
# and rejected datagrams. On a quiet machine the intervals cluster at 25 ms; under load the tail grows
# (when we wrote this, with other jobs running, the 95th percentile was ~100 ms and a few periods were
# held by the watchdog) — which is exactly what the watchdog and the deadline counter are for.

# %%
server = subprocess.Popen([sys.executable, "-m", "eed.cli", "hardware", "emulate", "--port", "0",
                           "--seed", "1", "--max-seconds", "12"], stdout=subprocess.PIPE, text=True)
try:
    listening = json.loads(server.stdout.readline())
    print(f"emulator listening: {listening}")
    udp = open_robot(f"{listening['host']}:{listening['port']}")
    udp.start_trial(seed=1)
    stamps, arrivals, ages = [], [], []
    for _ in range(80):
        frame = udp.read()
        arrivals.append(time.monotonic())
        stamps.append(frame.stamp)
        ages.append(frame.cmd_age)
        udp.send(np.zeros(4))
    udp_report = udp.report()
    udp.close()
finally:
    server.terminate()
    emulator_report = json.loads(server.communicate(timeout=20)[0].strip().splitlines()[-1])
intervals = np.diff(arrivals) * 1e3
print(f"frame interval: median {np.median(intervals):.1f} ms (robot clock {np.median(np.diff(stamps)) * 1e3:.1f} ms), "
      f"95th percentile {np.percentile(intervals, 95):.1f} ms; applied-command age median "
      f"{np.median(np.array(ages[1:])) * 1e3:.1f} ms; controller deadline misses {udp_report['deadline_misses']}")
print(f"emulator report: {emulator_report}")
assert abs(np.median(np.diff(stamps)) - robot_params.dt) < 1e-3

# %%
fig, (ax_s, ax_u, ax_d) = plt.subplots(1, 3, figsize=(13, 3.8), gridspec_kw={"width_ratios": [1.5, 1, 1]})
k = np.arange(len(sent))
ax_s.step(k, np.array(asked)[:, 0], where="post", color="0.6", lw=2, label=r"asked $\dot\theta_1^{act}$ L")
ax_s.step(k, np.array(sent)[:, 0], where="post", color="C0", lw=1.2, label="sent to the wire")
ax_s.axhline(robot_params.u_max, color="r", ls="--", lw=0.8)
ax_s.axhline(-robot_params.u_max, color="r", ls="--", lw=0.8)
for step_index, note in events:
    ax_s.annotate(note, (step_index, 7.5), rotation=90, fontsize=7, va="bottom", ha="center")
    ax_s.axvline(step_index, color="0.8", lw=0.8)
ax_s.set_ylim(-8, 14)
ax_s.set_xlabel("control step (40 Hz)")
ax_s.set_ylabel("rad/s")
ax_s.set_title("the safety layer: clamp, NaN, e-stop, joint limit", fontsize=10)
ax_s.legend(fontsize=7, loc="lower left")
ax_u.hist(intervals, bins=30, color="C0")
ax_u.axvline(1e3 * robot_params.dt, color="r", lw=1, label="25 ms")
ax_u.set_xlabel("frame interval at the controller (ms)")
ax_u.set_title("UDP link, 127.0.0.1", fontsize=10)
ax_u.legend(fontsize=7)
ax_d.plot(np.arange(boom_distance.size) * robot_params.dt, boom_distance, "C2")
ax_d.set_xlabel("time (s)")
ax_d.set_ylabel("distance along the boom (m)")
ax_d.set_title(f"agent on the emulated robot, from rest ('{result.reason}')", fontsize=10)
fig.tight_layout()
save(fig, "tutorial_09_hardware")

# %% [markdown]
# ## Exercise
#
# The paper's simulated robot walks 20 m (Sec. III-D); on the boom the target is 270°. **How many degrees
# of boom rotation would 20 m be**, with the package's boom radius? Compute it by hand from the 8.23 m ≈
# 270° equivalence and check it with `distance_walked`.

# %%
# --- your answer (solution filled in; cover it and try first) ---
my_degrees = 20.0 / 8.23 * 270.0
# --- self-check ---
assert abs(distance_walked(my_degrees * DEG, boom) - 20.0) < 1e-9
print(f"20 m = {my_degrees:.1f} deg of boom rotation ({my_degrees / 360:.2f} turns): correct")
