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
# # 01 · Energy states: what the robot's energy is, and why it is a smaller state
#
# Kuo, Shin & Matsubara (RA-L 2023) learn the *energy-exchange dynamics* (EED) of a spring-loaded
# biped: instead of positions and velocities, the learned model sees how energy moves between
# gravity, motion and the springs. This tutorial builds that state by hand with the package.
#
# **You will learn**
#
# 1. the system energy of Eq. (3) — gravitational $E_g$, kinetic $\mathbf E_k$, elastic $E_s$ — evaluated on
#    the robot in its double-support pose (Eq. 16-18: $E_g, E_R, E_T, E_S$);
# 2. how energy is *exchanged* in a spring-loaded inverted pendulum (the support leg of Fig. 3c),
#    integrated with `scipy`, while the sum stays constant;
# 3. why the energy state of Eq. (6) has $2k-1$ dimensions fewer than the standard state of
#    Eq. (7), and how that becomes 9 versus 16 on the robot (Eq. 16, 31);
# 4. the target energy $E^*$ of Eq. (8)/(19), and why we print 54.442 J where the paper prints 54.426 J.
#
# Everything numeric comes from `eed`; this notebook only wires it together.

# %%
import dataclasses

import matplotlib.pyplot as plt
import numpy as np
from scipy.integrate import solve_ivp

from eed import energy, kinematics, states
from eed.observation import LEFT, RIGHT, SensorFrame
from eed.params import DEG, GaitParams, RobotParams

from _figures import FAST, save

robot, gait = RobotParams(), GaitParams()
print(f"m = {robot.m} kg, g = {robot.g} m/s^2, springs k_thigh = k_lever = {robot.k_thigh} N m/rad")

# %% [markdown]
# ## 1. The system energy, Eq. (3)
#
# For a point mass $m$ at CoM height $h$ with velocity $\mathbf v \in \mathbb R^V$ and $k$ springs
# of stiffness matrix $\mathbf K$ deflected by $\Theta_S$, Eq. (3) collects
#
# $$\mathbf E = [E_g,\ \mathbf E_k,\ E_s]^\top = [\,m|g|h,\ \tfrac12 m\,\mathbf v^{\circ 2},\ \tfrac12(\mathbf K\Theta_S)^\top\Theta_S\,]^\top \in \mathbb R^{V+2},$$
#
# where $\circ 2$ squares element-wise, so there is one kinetic entry per velocity component.
# Without an external source $\mathbf 1^\top\mathbf E$ is constant. `eed.energy.system_energy` is
# Eq. (3) as written. Take the robot standing tall ($h = L_\mathrm{stan}$), moving at the gait's peak
# speed $v_p = 0.4$ m/s forward, with the four springs slightly deflected:

# %%
L_stan = energy.stance_length(robot, gait)              # (l_thigh + l_shin) cos(phi_min), Eq. (36)
theta_S = np.array([0.02, -0.01, 0.0, 0.015])             # rad, joint order (th1 L, th2 L, th1 R, th2 R)
E = energy.system_energy(L_stan, [gait.v_p, 0.0], theta_S, robot.spring_constants, robot.m, robot.g)
for name, value in zip(["E_g", "E_k,x", "E_k,z", "E_s"], E):
    print(f"{name:6s} = {value:8.4f} J")
print(f"1^T E  = {E.sum():8.4f} J")

# %% [markdown]
# Gravity dominates: $E_g \approx 53.5$ J against $E_k = 0.9$ J and $E_s$ of a few hundredths of a joule.
# The walking controller works in that small remainder.
#
# ## 2. The robot's energy vector, Eq. (16)-(18)
#
# On the robot the CoM is approximated by the hip and obtained *from the support leg* (Table I).
# Its velocity is split along the support leg (radial, $\dot P_R$) and across it (tangential,
# $\dot P_T$), Fig. 3(c), and Eq. (18) keeps
#
# $$\mathbf E = \left[E_g,\ E_R,\ \tfrac{\dot P_T}{|\dot P_T|}E_T,\ E_S\right]^\top,\qquad
# E_R = \tfrac12 m\dot P_R^2,\ E_T = \tfrac12 m \dot P_T^2,$$
#
# with a *sign* on $E_T$ (positive walking forward). With the task angles
# $\Theta = [\phi_\mathrm{swg}, \psi_\mathrm{swg}, \phi_\mathrm{sup}, \psi_\mathrm{sup}]$ (Eq. 17) and the torso
# pitch $\theta_T$ this is the 9-D energy state of Eq. (16).
#
# Build the double-support pose of Sec. III-A3: both legs at the stance length ($\phi = 14°$), the
# rear (support) leg at $\psi^w = +14°$ (foot behind the hip), the front leg at $-14°$, torso level.
# The joint angles come from the inverse of Eq. (34)-(35); the sensor frame is what the robot reads.

# %%
theta1_rear, theta2_rear = kinematics.local_from_task(gait.phi_min, +0.5 * gait.theta_stride)
theta1_front, theta2_front = kinematics.local_from_task(gait.phi_min, -0.5 * gait.theta_stride)
theta = np.array([theta1_rear, theta2_rear, theta1_front, theta2_front])
# The support leg's hip moves forward over its foot: psi_sup_dot = 0.8 rad/s, leg length held.
theta_dot = np.zeros(4)
theta_dot[0:2] = kinematics.local_rates_from_task(0.0, 0.8)
frame = SensorFrame(t=0.0, theta_act=theta, theta_spr=np.zeros(4), theta_act_dot=theta_dot,
                    theta_spr_dot=np.zeros(4), theta_T=0.0, theta_T_dot=0.0, F_foot=np.array([60.0, 50.0]))
x = states.build_state("eed", frame, support=LEFT, robot=robot)
for name, value in zip(x.names(), x.to_vector()):
    print(f"{name:8s} = {value: .4f}")

# %% [markdown]
# The rear-leg hip is lower than $L_\mathrm{stan}$: $P_z = L\cos\psi^w = L_\mathrm{stan}\cos 14°$, so
# $E_g$ is $m|g|L_\mathrm{stan}(1-\cos 14°) \approx 1.6$ J below its value at the top of the vault. The whole
# motion is tangential: the leg keeps its length, so $E_R = 0$, and $E_T = \tfrac12 m (L\dot\psi^w)^2$ is
# positive (forward). Swap the support leg and the same frame gives a different state — the energy
# is measured *with respect to the support leg*:

# %%
x_right = states.build_state("eed", frame, support=RIGHT, robot=robot)
print(f"support LEFT : psi_sup = {x.psi_sup / DEG:+.1f} deg, E_g = {x.E_g:.3f} J, E_T = {x.E_T:+.3f} J")
print(f"support RIGHT: psi_sup = {x_right.psi_sup / DEG:+.1f} deg, E_g = {x_right.E_g:.3f} J, E_T = {x_right.E_T:+.3f} J")
assert abs(x.E_g - robot.m * robot.g * L_stan * np.cos(14 * DEG)) < 1e-9

# %% [markdown]
# ## 3. Energy exchange in a spring-loaded inverted pendulum
#
# Between touch-downs the robot vaults over its support leg like a spring-loaded inverted pendulum
# (SLIP). Model it with the robot's own numbers: a point mass $m$ on the support leg, the foot pinned,
# the leg length $L = (l_\mathrm{thigh}+l_\mathrm{shin})\cos\phi$ (Eq. 36) and its spring the two
# joint springs in series with *locked* actuators. Compressing the leg by $\Delta\phi$ at fixed $\psi$
# deflects the joints by $\Delta\theta_1 = -\Delta\phi$, $\Delta\theta_2 = +\Delta\phi$ (inverse of
# Eq. 34-35), so
#
# $$E_S = \tfrac12(\mathbf K\Theta_S)^\top\Theta_S = \tfrac12(k_\mathrm{thigh}+k_\mathrm{lever})\,\Delta\phi^2 .$$
#
# (We let the actuators follow $\psi$, so only the length spring works; the torso is massless here.)
# In polar coordinates about the foot, hip $= (L\sin\psi^w, L\cos\psi^w)$, the equations of motion are
#
# $$\ddot L = L\dot\psi^{w2} - g\cos\psi^w + F_S/m,\qquad
# \ddot\psi^w = (g\sin\psi^w - 2\dot L\dot\psi^w)/L,\qquad
# F_S = -\frac{\partial E_S}{\partial L} = \frac{(k_\mathrm{thigh}+k_\mathrm{lever})\,\Delta\phi}{(l_\mathrm{thigh}+l_\mathrm{shin})\sin\phi}.$$
#
# The dynamics are this toy's own (the package has no SLIP); every *energy* below is the package's
# Eq. (18) via `eed.energy.energy_vector`, fed by `eed.kinematics`.

# %%
k_phi = robot.k_thigh + robot.k_lever            # task-space stiffness of the leg length, N m/rad
# The actuators preload the springs so that the leg is at L_stan when it carries the weight upright:
# F_S(phi_min) = m g  =>  phi_rest = phi_min - m g (l_thigh + l_shin) sin(phi_min) / k_phi.
phi_rest = gait.phi_min - robot.m * robot.g * robot.l_leg * np.sin(gait.phi_min) / k_phi
print(f"spring rest angle phi_rest = {phi_rest / DEG:.2f} deg (stance phi_min = {gait.phi_min / DEG:.0f} deg)")


def slip_rhs(t, y):
    """Point-mass SLIP about a pinned foot: y = (L, psi_w, dL/dt, dpsi_w/dt)."""
    L, psi_w, L_dot, psi_w_dot = y
    phi = kinematics.phi_from_length(L, robot.l_leg)
    F_S = k_phi * (phi - phi_rest) / (robot.l_leg * np.sin(phi))
    L_ddot = L * psi_w_dot**2 - robot.g * np.cos(psi_w) + F_S / robot.m
    psi_w_ddot = (robot.g * np.sin(psi_w) - 2.0 * L_dot * psi_w_dot) / L
    return [L_dot, psi_w_dot, L_ddot, psi_w_ddot]


def passed_rear_stance(t, y):
    """Stop when the hip is 14 deg past the foot (the support leg reaches the rear DS pose)."""
    return y[1] - 0.5 * gait.theta_stride


passed_rear_stance.terminal = True

# Touch-down of the front leg at psi^w = -14 deg and stance length, with the forward speed of a robot
# that holds exactly E* (section 5: at the top of the vault it would move at v_p), and a small
# downward radial velocity from the landing.
E_g_touchdown = energy.gravitational_energy(L_stan * np.cos(0.5 * gait.theta_stride), robot.m, robot.g)
v_touchdown = np.sqrt(2.0 * (energy.target_energy(robot, gait) - E_g_touchdown) / robot.m)
y0 = [L_stan, -0.5 * gait.theta_stride, -0.1, v_touchdown / L_stan]
t_end = 0.4 if FAST else 1.5
sol = solve_ivp(slip_rhs, (0.0, t_end), y0, method="DOP853", rtol=1e-10, atol=1e-12,
                max_step=2e-3, events=passed_rear_stance, dense_output=True)
assert sol.success, sol.message
t = np.linspace(0.0, sol.t[-1], 800)
L, psi_w, L_dot, psi_w_dot = sol.sol(t)
print(f"touch-down speed {v_touchdown:.3f} m/s; integrated {sol.t[-1]:.3f} s; the vault "
      f"{'ended at psi^w = +14 deg' if sol.status == 1 else 'is cut short (EED_FAST)'}")

# %% [markdown]
# Now evaluate Eq. (18) along the trajectory: $P_z$ from `hip_relative_to_foot`, the rates
# $(\dot P_R, \dot P_T) = (\dot L, L\dot\psi^w)$ from `radial_tangential_rates`, and the spring
# deflections from the leg's inner angle.

# %%
phi = kinematics.phi_from_length(L, robot.l_leg)
P_z = kinematics.hip_relative_to_foot(L, psi_w)[:, 1]
P_R_dot, P_T_dot = kinematics.radial_tangential_rates(L_dot, L, psi_w_dot)
d_phi = phi - phi_rest
theta_spr = np.column_stack([-d_phi, d_phi])       # (theta1^spr, theta2^spr) of the support leg
E_slip = energy.energy_vector(P_z, P_R_dot, P_T_dot, theta_spr, (robot.k_thigh, robot.k_lever),
                              robot.m, robot.g)
E_g, E_R, E_T_signed, E_S = E_slip.T
total = E_slip.sum(axis=1)
print(f"E_g swings by {np.ptp(E_g):.3f} J, E_T by {np.ptp(E_T_signed):.3f} J, "
      f"E_R by {np.ptp(E_R):.4f} J, E_S by {np.ptp(E_S):.4f} J")
print(f"1^T E stays at {total[0]:.6f} J, peak-to-peak {np.ptp(total):.2e} J")
assert np.all(P_T_dot > 0)                          # moving forward: the signed E_T is the full E_T
assert np.ptp(total) < 1e-6 * total[0]              # conserved to the integrator's accuracy
assert np.ptp(E_g) > 1.0 and np.ptp(E_S) > 1e-3      # ... while the parts exchange energy
if np.any(psi_w > 0):
    top = np.argmin(np.abs(psi_w))                  # the hip right above the foot
    P_x_dot = kinematics.hip_velocity_relative_to_foot(L, L_dot, psi_w, psi_w_dot)[top, 0]
    print(f"top of the vault (psi^w = {psi_w[top] / DEG:+.2f} deg): forward speed {P_x_dot:.3f} m/s, "
          f"target v_p = {gait.v_p} m/s")
    assert abs(P_x_dot - gait.v_p) < 0.02           # E* of Eq. (8) delivers v_p at the top

# %%
fig, (ax_big, ax_small) = plt.subplots(2, 1, figsize=(7.5, 5.2), sharex=True,
                                       gridspec_kw={"height_ratios": [1.3, 1]})
ax_big.plot(t, E_g, label=r"$E_g$")
ax_big.plot(t, total, "k--", label=r"$\mathbf{1}^\top\mathbf{E}$")
ax_big.set_ylabel("energy (J)")
ax_big.legend(loc="center right")
ax_big.set_title("SLIP on the robot's support leg: energy exchange, Eq. (18)")
ax_small.plot(t, E_T_signed, label=r"$\mathrm{sign}(\dot P_T)\,E_T$")
ax_small.plot(t, E_R, label=r"$E_R$")
ax_small.plot(t, E_S, label=r"$E_S$")
ax_small.plot(t, total - total[0], "k--", label=r"$\mathbf{1}^\top\mathbf{E} - $ start")
ax_small.set_xlabel("time since touch-down (s)")
ax_small.set_ylabel("energy (J)")
ax_small.legend(loc="upper right", ncol=2, fontsize=8)
fig.tight_layout()
save(fig, "tutorial_01_slip_energy")

# %% [markdown]
# Read the figure: the hip rises to the top of the vault and falls again, so $E_g$ and the tangential
# energy trade about 1.6 J; at the top $E_T$ bottoms out at $0.9$ J $= E_k^*$ (Eq. 10): the robot that
# holds $E^*$ passes over its foot at $v_p = 0.4$ m/s, which is what Eq. (8) designs. On top of that the
# preloaded leg spring bounces at 6-7 Hz ($\sqrt{k_\mathrm{radial}/m}$ with
# $k_\mathrm{radial} = k_\phi / (l\sin\phi)^2 \approx 20$ kN/m), trading $E_S$ with $E_g$ and $E_R$. The
# dashed sum does not move. That is the structure the learned EED model has to capture — plus the
# losses (damping, friction, impacts) and the actuators' input, which make the sum move on the real
# robot (Fig. 6).
#
# A trap to remember: the sum of Eq. (18)'s entries equals the true energy only while walking
# *forward*; with $\dot P_T < 0$ the signed entry subtracts $E_T$. Eq. (21) compares $E^*$ with
# exactly this signed sum, which is how the loss "encourages gaining energy by kicking forward".
#
# ## 4. Why the energy state is smaller: $2k-1$ dimensions, Eq. (4)-(7)
#
# The actuators are the only energy source. Integrating their equation of motion
# $\tau = \mathbf J\ddot\Theta + \mathbf K\Theta + \mathbf D\dot\Theta$ gives Eq. (4), and the energy balance is Eq. (5):
#
# $$\mathbf 1^\top\mathbf E = E_\mathrm{act} + \mathrm{const} = \tfrac12(\mathbf J\dot\Theta)^\top\dot\Theta + \tfrac12(\mathbf K\Theta)^\top\Theta + \mathrm{const}.$$
#
# Since $\mathbf E$ is measured (CoM state, springs), $\Theta$ and $\dot\Theta$ are tied together:
# given $\mathbf E$ and $\Theta$, $\dot\Theta$ is implied (tutorial 02 solves Eq. 5 for it). So the state
# can drop $\dot\Theta$. Counting for $k$ spring-loaded actuators and $V$ velocity components:
#
# * standard state, Eq. (7): $[\Theta, \dot\Theta, h, \mathbf v, \Theta_S]$ has $k + k + 1 + V + k = 3k+V+1$ entries;
# * energy state, Eq. (6): $[\Theta, \mathbf E]$ has $k + (V+2)$ entries.
#
# The saving is $2k-1$: the $k$ rates go, and the $k$ spring deflections collapse into one $E_s$
# (while $h, \mathbf v$ become $E_g, \mathbf E_k$ one for one). The package builds both vectors:

# %%
k_act, V = 2, 2
rng = np.random.default_rng(0)
Theta, Theta_dot, Theta_S = rng.normal(size=(3, k_act))
h, v = 0.48, np.array([0.4, -0.05])
x6 = states.point_mass_energy_state(Theta, h, v, Theta_S, np.full(k_act, 150.0), robot.m, robot.g)
x7 = states.point_mass_standard_state(Theta, Theta_dot, h, v, Theta_S)
print(f"k = {k_act}, V = {V}: Eq. (6) has {x6.size} entries, Eq. (7) has {x7.size}; "
      f"saved {x7.size - x6.size} = 2k - 1 = {states.dimension_reduction(k_act, V)}")
print(" k | Eq.(7) | Eq.(6) | saved")
for k_ in range(1, 7):
    n7, n6 = 3 * k_ + V + 1, k_ + V + 2
    print(f"{k_:2d} | {n7:6d} | {n6:6d} | {states.dimension_reduction(k_, V):5d}")

# %% [markdown]
# The robot's three formulations, compared in Sec. V-A1, in the package:

# %%
for name, cls in states.STATE_FORMULATIONS.items():
    print(f"{name:8s} {cls.equation:14s} D = {cls.dim():2d}: {', '.join(cls.names())}")

# %% [markdown]
# ## 5. The target energy $E^*$, Eq. (8)-(10) and (19)
#
# To walk the gait of Sec. IV-C1, the robot must hold, at the top of each vault, the gravitational
# energy of standing at $L_\mathrm{stan}$ plus the kinetic energy of the peak speed $v_p$:
#
# $$E^* = E_g^* + \mathbf 1^\top\mathbf E_k^* = m|g|L_\mathrm{stan} + \tfrac12 m\,\mathbf 1^\top\mathbf v_p^{\circ2}.$$
#
# With $m = 11.25$ kg, $L_\mathrm{stan} = 0.5\cos 14° = 0.48515$ m and $v_p = 0.4$ m/s the paper prints
# $E^* \approx 54.426$ J (Eq. 19). The value depends on $g$:

# %%
E_star = energy.target_energy(robot, gait)
E_star_std_g = energy.target_energy(dataclasses.replace(robot, g=9.80665), gait)
g_paper = (54.426 - energy.target_kinetic_energy(robot, gait)) / (robot.m * L_stan)
print(f"E_g* = {energy.target_gravitational_energy(robot, gait):.4f} J, E_k* = {energy.target_kinetic_energy(robot, gait):.4f} J")
print(f"E* with g = 9.81    : {E_star:.4f} J   (used everywhere in this package)")
print(f"E* with g = 9.80665 : {E_star_std_g:.4f} J")
print(f"the paper's 54.426 J needs g = {g_paper:.5f} m/s^2; our gap is {E_star - 54.426:+.4f} J "
      f"({100 * (E_star - 54.426) / 54.426:+.3f} %)")

# %% [markdown]
# The paper's number sits between standard gravity and MuJoCo's 9.81; the package uses 9.81 everywhere
# (deviation D2 in `papers/kuo2023_eed/deviations.md`). A 0.016 J gap is 0.03 % of $E^*$ and about
# 2 % of the kinetic part — invisible in walking, but a test comparing to the paper must know it.
#
# In the double-support pose of section 2 the robot holds only $E_g = m|g|L_\mathrm{stan}\cos 14°$:
# the kick has to supply the difference (Eq. 25-26 turn it into a kick velocity, tutorial 07).

# %%
E_missing = E_star - x.E_g
print(f"in the double-support pose: E_g = {x.E_g:.3f} J, missing {E_missing:.3f} J to reach E*")

# %% [markdown]
# ## Exercise
#
# Sec. V-A3 walks at $v_p = 0.3$ and $0.7$ m/s (Fig. 10). **Compute $E^*$ at 0.7 m/s by hand** from
# Eq. (8), with the robot's $m$, $g$, $l_\mathrm{thigh}$, $l_\mathrm{shin}$ and $\phi_\mathrm{min}$ — not with
# `eed.energy`. Then answer: how much more energy must the kick supply per step at 0.7 m/s than at
# 0.4 m/s? (A solution is filled in; cover it and try first.) The check compares with the package.

# %%
# --- your answer (solution filled in) ---
my_E_star_07 = robot.m * robot.g * (robot.l_thigh + robot.l_shin) * np.cos(14 * DEG) + 0.5 * robot.m * 0.7**2
my_extra = 0.5 * robot.m * (0.7**2 - 0.4**2)
# --- self-check ---
reference_07 = energy.target_energy(robot, gait.with_speed(0.7))
assert abs(my_E_star_07 - reference_07) < 1e-9, f"E*(0.7 m/s) should be {reference_07:.4f} J"
assert abs(my_extra - (reference_07 - E_star)) < 1e-9, "the extra energy is E*(0.7) - E*(0.4)"
print(f"E*(0.7 m/s) = {my_E_star_07:.4f} J, {my_extra:.4f} J more than at 0.4 m/s: correct")

# %% [markdown]
# **Second exercise.** The robot has $k = 4$ spring-loaded actuators and a planar CoM ($V = 2$).
# Predict the sizes of Eq. (7) and Eq. (6) for it, add the torso pitch $\theta_T$ to both, and check that
# you land on the 16-D standard state of Eq. (31) and the 9-D energy state of Eq. (16).

# %%
my_standard, my_energy = 3 * 4 + 2 + 1 + 1, 4 + 2 + 2 + 1
assert my_standard == states.StandardState.dim() and my_energy == states.EnergyState.dim()
assert my_standard - my_energy == states.dimension_reduction(4, 2)
print(f"robot: {my_standard}-D standard vs {my_energy}-D energy state, 2k - 1 = 7 fewer: correct")
