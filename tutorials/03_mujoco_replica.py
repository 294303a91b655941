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
# # 03 · The MuJoCo replica: springs, linkage, foot forces, and a passive drop
#
# The paper trains in "a simulated replica of the robot built in MuJoCo (Fig. 3b), with friction and
# damping in all joints to mimic the real robot" (Sec. IV-A2). It gives the geometry, mass and
# springs (Fig. 3) but none of the rest; `eed.sim` builds the replica and names every number it had to
# choose. This tutorial opens it up.
#
# **You will learn**
#
# 1. how the replica realises Eq. (38), $\theta_i = \theta_i^\mathrm{act} + \theta_i^\mathrm{spr}$: a velocity-servoed
#    rotor in series with a 150 N m/rad spring, and the parallelogram linkage as a massless tendon;
# 2. that the simulated feet sit exactly where `eed.kinematics` puts them, and that the feet carry
#    $m|g|$ when the robot stands;
# 3. the energy exchange of a passive drop onto the springs — gravitational → kinetic → elastic — and
#    where the lost energy goes (a work-energy balance over every force in the model);
# 4. that the energy state of Eq. (18), "obtained from the support leg" (Table I), is only right once
#    that foot is on the ground.

# %%
import dataclasses

import matplotlib.pyplot as plt
import numpy as np

from eed import energy, kinematics, states
from eed.observation import LEFT, RIGHT
from eed.params import DEG, GaitParams, RobotParams, describe
from eed.sim import balance
from eed.sim.env import WalkerEnv
from eed.sim.robot import ReplicaParams

from _figures import FAST, save

robot, gait, replica = RobotParams(), GaitParams(), ReplicaParams()

# %% [markdown]
# ## 1. What the paper does not give
#
# Every physical number the replica needed beyond Fig. 3 is a field of `ReplicaParams`, with its
# symbol, unit and the reason for its value (`eed.params.describe` lists them):

# %%
for row in describe(replica):
    if row["name"] in ("m_thigh", "m_shin", "armature", "servo_kp", "spring_damping", "rotor_frictionloss",
                       "foot_radius", "foot_friction", "timestep", "integrator"):
        print(f"{row['name']:20s} {str(row['value']):>8s} {row['unit']:10s} {row['source'][:70]}")
print(f"torso mass {replica.torso_mass(robot):.2f} kg of m = {robot.m} kg: the legs are light (Table I: CoM ~ hip)")

# %% [markdown]
# ## 2. The model's structure
#
# * **Planar root**: slide $x$, slide $z$ and a hinge for the pitch, so `qpos[root_pitch]` is $\theta_T$ (sense
#   of Eq. 33: positive pitches the front down).
# * **Series elastic actuators** (Eq. 38): each thigh has a rotor hinge `theta1_act` (armature, an
#   `intvelocity` servo taking the 40 Hz velocity command, limited to ±6 rad/s by
#   `eed.actuation.clamp_actuator_velocities`) and, in series, a spring hinge `theta1_spr` of 150 N m/rad
#   carrying the thigh. The thigh's angle is their sum.
# * **The parallelogram** (Appendix A) is modelled with a massless lever and rod: the lever angle is
#   then a function of the others, $\theta_2 = \theta_1 + q_\mathrm{knee} - \theta_\mathrm{knee}$, and the
#   lever spring is a fixed *tendon* whose length minus $\theta_\mathrm{knee}$ is $\theta_2^\mathrm{spr}$.
#   The knee angle is exactly $q_\mathrm{knee} = 2\phi$ (Eq. 34).
#
# The environment steps at 40 Hz (25 physics steps of 1 ms) and returns an `eed.observation.SensorFrame`:
# actuator and spring encoders, IMU pitch, foot forces — what the hardware reads, nothing more
# (ground truth goes in `frame.extras`, for checks like the ones below). `reset` places the robot in
# the double-support pose and lets it settle for 0.5 s.

# %%
env = WalkerEnv(robot, replica)
frame = env.reset(seed=0)
print(f"{env.model.nq} position DoFs, {env.model.nu} actuators; control period {robot.dt * 1e3:.0f} ms "
      f"= {env.n_substeps} x {replica.timestep * 1e3:.0f} ms")
print("theta_act (deg):", np.round(frame.theta_act / DEG, 2))
print("theta_spr (deg):", np.round(frame.theta_spr / DEG, 2))
print("theta     (deg):", np.round(frame.theta / DEG, 2), " (Eq. 38: their sum)")

# %% [markdown]
# ## 3. Checks against the kinematics and against $m|g|$
#
# The MuJoCo feet must be where Appendix A says: foot $=$ hip $+ R(\theta_T)\,[l_\mathrm{thigh}u(\theta_1) + l_\mathrm{shin}u(\theta_2 + \theta_\mathrm{knee})]$,
# with the joint angles read from the encoders. And a robot standing still carries its weight on its
# feet: $|\mathbf F_L| + |\mathbf F_R| \approx m|g|$ (the feet's forces are the contact forces the phase switch
# of Sec. IV-C1 reads).

# %%
for _ in range(40):                        # stand one more second with zero velocity commands
    frame = env.step(np.zeros(4))
theta = frame.theta
feet_kin = kinematics.foot_position_world(frame.extras["hip_pos"], theta[[0, 2]], theta[[1, 3]], frame.theta_T)
err_feet = np.abs(feet_kin - frame.extras["foot_pos"]).max()
print(f"feet: MuJoCo vs eed.kinematics differ by {err_feet:.1e} m")
print(f"foot forces {np.round(frame.F_foot, 2)} N, sum {frame.F_foot.sum():.2f} N; m|g| = {robot.m * robot.g:.2f} N")
assert err_feet < 1e-9
assert abs(frame.F_foot.sum() - robot.m * robot.g) < 0.02 * robot.m * robot.g
for leg, name in ((LEFT, "left (rear)"), (RIGHT, "right (front)")):
    phi, psi = kinematics.task_from_local(*frame.theta[2 * leg:2 * leg + 2])
    phi_act, _ = kinematics.task_from_local(*frame.theta_act[2 * leg:2 * leg + 2])
    print(f"{name:14s} phi = {phi / DEG:5.2f} deg (actuators alone: {phi_act / DEG:5.2f} deg), psi = {psi / DEG:+6.2f} deg")

# %% [markdown]
# Each leg carries about half the weight, and its springs give: $\phi$ is about 1.4° larger than the
# actuators alone would make it. That is the compliance the learned model has to know about — and
# why the state uses the *joint* angles of Eq. (38), springs included.
#
# ## 4. A passive drop: energy exchange on the springs
#
# Now drop the robot. A replica with no settling time and the feet 5 cm above the ground starts in
# free fall with its springs relaxed; the actuators are commanded to stand still (zero velocity), so
# the springs, dampers and friction do all the work. We sample at 500 Hz (a control rate chosen for
# this plot: the stance spring mode is ~7 Hz, too fast for 40 Hz samples) and evaluate
#
# * the *lumped* energies of Eq. (3) from the true hip (the package's model of the robot: all mass at
#   the hip): $E_g = m|g|\,(z_\mathrm{hip} - r_\mathrm{foot})$ (height above a foot centre, as in deviation D3),
#   $E_k = \tfrac12 m|\dot{\mathbf p}_\mathrm{hip}|^2$, $E_s = \tfrac12(\mathbf K\Theta_S)^\top\Theta_S$ from the spring encoders;
# * MuJoCo's own energy (`mjData.energy`: gravity and springs of every body, kinetic energy with
#   the links and rotor inertia), shifted to agree at the start;
# * Eq. (18) as the learner sees it: `eed.states.measure`, support leg = the rear (left) leg.

# %%
drop_height = 0.05
fast_robot = dataclasses.replace(robot, f_control=500.0)          # 2 ms samples for the plot
drop_replica = dataclasses.replace(replica, settle_time=0.0, clearance=drop_height)
drop_env = WalkerEnv(fast_robot, drop_replica)
T_drop = 0.6 if FAST else 1.2
n_steps = int(round(T_drop / fast_robot.dt))
frames = [drop_env.reset(seed=0)]
frames += [drop_env.step(np.zeros(4)) for _ in range(n_steps)]

t = np.array([f.t for f in frames])
hip = np.array([f.extras["hip_pos"] for f in frames])
hip_vel = np.array([f.extras["hip_vel"] for f in frames])
E_g = energy.gravitational_energy(hip[:, 1] - replica.foot_radius, robot.m, robot.g)
E_k = energy.kinetic_energy(hip_vel, robot.m).sum(axis=1)
E_s = energy.elastic_energy(np.array([f.theta_spr for f in frames]), robot.spring_constants)
lumped = E_g + E_k + E_s
mujoco_total = np.array([f.extras["E_potential"] + f.extras["E_kinetic"] for f in frames])
mujoco_total += lumped[0] - mujoco_total[0]
eq18 = np.array([states.measure(f, LEFT, robot).E for f in frames])
F = np.array([f.F_foot for f in frames])

touchdown = int(np.argmax(F.sum(axis=1) > gait.F_touchdown))
print(f"touch-down (|F| > {gait.F_touchdown:.0f} N) at t = {t[touchdown]:.3f} s; "
      f"peak force {F.sum(axis=1).max():.0f} N = {F.sum(axis=1).max() / (robot.m * robot.g):.1f} m|g|")
print(f"peak spring energy {E_s.max():.2f} J; lumped energy lost {lumped[0] - lumped[-1]:.2f} J, "
      f"MuJoCo's {mujoco_total[0] - mujoco_total[-1]:.2f} J")
assert E_s.max() > 1.0 and (lumped[0] - lumped[-1]) > 1.0

# %% [markdown]
# Where did the energy go? `eed.sim.balance.work_energy_balance` repeats the drop one physics step at
# a time and books the work of every non-conservative force: servos (the actuators, Eq. 5's only
# source — here they resist), dampers, friction, joint limits and contacts. What it cannot explain is
# the residual:

# %%
drop_env.reset(seed=0)
budget = balance.work_energy_balance(drop_env, np.zeros((n_steps, 4)))
print(f"MuJoCo's Delta E = {budget.dE:+.3f} J over {budget.duration:.2f} s")
for term, work in budget.work.items():
    print(f"  work of {term:9s} {work:+.3f} J")
print(f"  residual          {budget.residual:+.4f} J")
assert abs(budget.residual) < 0.01 * abs(budget.dE)

# %%
fig, (ax_e, ax_f, ax_b) = plt.subplots(1, 3, figsize=(12, 3.8), gridspec_kw={"width_ratios": [1.6, 1.1, 0.8]})
ax_e.plot(t, E_g - E_g[-1], label=r"$E_g$ (true hip)")
ax_e.plot(t, E_k, label=r"$E_k$")
ax_e.plot(t, E_s, label=r"$E_s$ (springs)")
ax_e.plot(t, lumped - E_g[-1], "k-", lw=1.5, label=r"lumped $\mathbf{1}^\top\mathbf{E}$")
ax_e.plot(t, mujoco_total - E_g[-1], "k:", lw=1.5, label="MuJoCo energy (aligned)")
ax_e.plot(t, eq18[:, 0] - E_g[-1], "--", color="C0", lw=1, label=r"$E_g$ of Eq. (18), support leg")
ax_e.axvline(t[touchdown], color="0.6", lw=0.8)
ax_e.set_xlabel("time (s)")
ax_e.set_ylabel("energy (J); $E_g$ from its final value")
ax_e.set_title("5 cm passive drop", fontsize=10)
ax_e.legend(fontsize=7)
ax_f.plot(t, F[:, 0], label="left (rear)")
ax_f.plot(t, F[:, 1], label="right (front)")
ax_f.plot(t, F.sum(axis=1), "k", lw=1, label="sum")
ax_f.axhline(robot.m * robot.g, color="k", ls=":", label=r"$m|g|$")
ax_f.set_xlabel("time (s)")
ax_f.set_ylabel("foot force (N)")
ax_f.set_title("ground reaction forces", fontsize=10)
ax_f.legend(fontsize=7)
names = list(budget.work) + ["residual"]
values = list(budget.work.values()) + [budget.residual]
ax_b.barh(names, values, color=["C2", "C3", "C1", "C4", "C5", "k"])
ax_b.axvline(0.0, color="k", lw=0.8)
ax_b.set_xlabel("work (J)")
ax_b.set_title(f"where $\\Delta E$ = {budget.dE:.2f} J went", fontsize=10)
fig.tight_layout()
save(fig, "tutorial_03_passive_drop")

# %% [markdown]
# Read the left panel. In free fall $E_g$ turns into $E_k$ while the sum stays flat; at touch-down
# (grey line) the springs take the kinetic energy ($E_s$ peaks) and give it back in a few decaying
# bounces; the dampers (the spring damping gives the stance mode a damping ratio of 0.2) take most of
# the loss, as the bar chart books. The lumped sum and MuJoCo's full energy agree closely: the legs
# are light, so the point-mass model of Eq. (3) misses little here.
#
# The dashed $E_g$ of Eq. (18) is flat during the fall: it is computed from the *support leg's*
# geometry, $P_z = L\cos\psi^w$, which does not know the foot is in the air. Once the foot is down it
# follows the true $E_g$. That is why the learner only uses it in stance phases, and why the phase
# switches of Sec. IV-C1 read the foot forces (middle panel: after a short hop the feet carry $m|g|$
# together, the split between them rocking with the torso's pitch — nothing balances it here).
#
# ## Exercise
#
# Before touch-down the hip falls freely from rest through the 5 cm clearance. **Predict the hip's
# vertical speed at touch-down by hand** (energy conservation: $m|g|h = \tfrac12 mv^2$) and compare with
# the replica's last frame before the feet load. The samples are 2 ms apart, so allow 3 %.

# %%
# --- your answer (solution filled in; cover it and try first) ---
my_impact_speed = np.sqrt(2 * 9.81 * 0.05)
# --- self-check against the replica ---
first_contact = int(np.argmax(F.sum(axis=1) > 0.0))
simulated = -hip_vel[first_contact - 1, 1]
print(f"predicted {my_impact_speed:.3f} m/s, simulated {simulated:.3f} m/s (t = {t[first_contact - 1]:.3f} s)")
assert abs(my_impact_speed - simulated) < 0.03 * simulated, "use v = sqrt(2 |g| h)"
