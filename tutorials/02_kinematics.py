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
# # 02 · Kinematics: local, task and world space of the parallelogram leg
#
# The energy state of tutorial 01 is built from *task-space* leg angles $\phi, \psi$ and the
# support leg's *world* orientation $\psi^w$, while the robot measures *local* joint angles. Appendix A
# of the paper (Eq. 33-38) converts between them. The equations are short; their signs are not.
#
# **You will learn**
#
# 1. the three spaces of Table I and the conventions the package fixes (angle origin and sense);
# 2. Eq. (34)-(36): inner angle $\phi$, orientation $\psi$ and length $L$ of the parallelogram leg,
#    drawn from `eed.kinematics.leg_points` in the double-support, swing and pitched-torso poses;
# 3. the sign traps: Eq. (37) is a *compression* rate; $\psi > 0$ puts the foot *behind* the hip;
#    $\theta_T > 0$ pitches the front of the torso down (Eq. 33);
# 4. how the closed forms are checked against an independent CasADi twin, `eed.symbolic.kinematics()`
#    (values and Jacobians), and how Eq. (5) ties actuator position and velocity together
#    (`eed.symbolic.actuator_energy_relation()`).

# %%
import matplotlib.pyplot as plt
import numpy as np

from eed import actuation, kinematics, symbolic
from eed.params import DEG, GaitParams, RobotParams
from eed.sim.robot import ReplicaParams

from _figures import save

robot, gait = RobotParams(), GaitParams()
print(f"l_thigh = l_shin = l_rod = {robot.l_thigh} m, l_lever = l_knee = {robot.l_lever} m, "
      f"theta_knee = {robot.theta_knee / DEG:.0f} deg")

# %% [markdown]
# ## 1. Three spaces (Table I)
#
# | space | variables | from |
# |---|---|---|
# | local | $\theta_1$ (thigh), $\theta_2$ (lever) | encoders: $\theta_i = \theta_i^\mathrm{act} + \theta_i^\mathrm{spr}$, Eq. (38) |
# | task | $\phi$ (inner angle), $\psi$ (orientation w.r.t. the torso), $L$ (length) | Eq. (34)-(36) |
# | world | $\psi^w$ (orientation in the world), $\theta_T$ (torso pitch, IMU), $\mathbf P_C$ (CoM ≈ hip) | Eq. (33) |
#
# The paper gives no angle origin. The package fixes one (deviation row C1): in the torso frame
# ($x$ forward, $z$ up) both joint angles are measured from the torso's **backward** axis and grow
# back → down → forward, so a link at angle $t$ points along $u(t) = (-\cos t, -\sin t)$. A thigh
# at $\theta_1 = 90°$ hangs straight down.
#
# **The parallelogram.** The lever (angle $\theta_2$), the rod (as long as the thigh), the knee link (as
# long as the lever) and the thigh form a parallelogram, so the knee link stays parallel to the lever
# and the shin, rigid with the knee link at $\theta_\mathrm{knee} = 110°$, points along
# $\theta_2 + \theta_\mathrm{knee}$. The knee angle between thigh and shin is then
# $\theta_2 + \theta_\mathrm{knee} - \theta_1 = 2\phi$, which is where Eq. (34)-(36) come from:
#
# $$\phi = \tfrac12(\theta_\mathrm{knee} - \theta_1 + \theta_2),\qquad
# \psi = \tfrac12(\pi - \theta_\mathrm{knee} - \theta_1 - \theta_2),\qquad
# L = (l_\mathrm{thigh} + l_\mathrm{shin})\cos\phi .$$
#
# With equal thigh and shin, the hip-foot line bisects the knee, so $\phi$ is half the knee's bend and
# $\psi$ the direction of that line. Eq. (34)-(35) are affine and invert to
# $\theta_1 = \pi/2 - \phi - \psi$, $\theta_2 = \pi/2 - \theta_\mathrm{knee} + \phi - \psi$:

# %%
phi, psi = 14 * DEG, 14 * DEG
theta1, theta2 = kinematics.local_from_task(phi, psi)
print(f"phi = psi = 14 deg  ->  theta1 = {theta1 / DEG:.1f} deg, theta2 = {theta2 / DEG:.1f} deg")
phi_back, psi_back = kinematics.task_from_local(theta1, theta2)
print(f"and back: phi = {phi_back / DEG:.1f} deg, psi = {psi_back / DEG:.1f} deg")
foot = kinematics.foot_position_local(theta1, theta2)
print(f"foot from the linkage: {foot} m, |foot| = {np.linalg.norm(foot):.5f} m, "
      f"Eq. (36) L = {kinematics.leg_length(phi):.5f} m")
assert abs(np.linalg.norm(foot) - kinematics.leg_length(phi)) < 1e-12

# %% [markdown]
# ## 2. The leg in the poses of the gait
#
# Eq. (33) adds the torso pitch: $\psi^w = \psi + \theta_T$. The gait of Sec. III-A3 asks, in double
# support, for the rear (support) leg at $\psi^w_\mathrm{sup} = +\tfrac12\theta_\mathrm{stride} = +14°$ and
# the front leg at $\psi^w_\mathrm{swg} = -14°$, both at the stance length ($\phi_\mathrm{min} = 14°$); in single
# support the swing leg lifts to $\phi_\mathrm{max} = 37°$; and the torso is held at $\theta_T = -5°$
# (Sec. IV-C3). We draw each pose from the package: `leg_points` gives the linkage's points in the
# torso frame, `rotate_torso_to_world` applies $\theta_T$, and the hip is placed so that the support
# foot stands at the origin.

# %%
LINKS = [("hip", "knee", "thigh"), ("knee", "foot", "shin"), ("hip", "lever_tip", "lever"),
         ("lever_tip", "rod_end", "rod"), ("knee", "rod_end", "knee link")]
COLORS = {"thigh": "C0", "shin": "C0", "lever": "C3", "rod": "C1", "knee link": "C3"}


def draw_leg(ax, hip, phi, psi, theta_T, label, place=(0, -28, "center"), style="-"):
    """Draw one leg from eed.kinematics.leg_points at task angles (phi, psi) and torso pitch theta_T."""
    theta1, theta2 = kinematics.local_from_task(phi, psi)
    points = {k: hip + kinematics.rotate_torso_to_world(v, theta_T)
              for k, v in kinematics.leg_points(theta1, theta2, robot).items()}
    points["hip"] = hip
    for a, b, name in LINKS:
        ax.plot(*np.transpose([points[a], points[b]]), style, color=COLORS[name],
                lw=3 if name in ("thigh", "shin") else 1.8)
    ax.plot(*np.transpose([hip, points["foot"]]), ":", color="0.4", lw=1)
    psi_w = kinematics.world_orientation(psi, theta_T)
    dx, dy, ha = place
    ax.annotate(f"{label}\n$\\phi$={phi / DEG:.0f}°, $\\psi^w$={psi_w / DEG:+.0f}°",
                points["foot"], textcoords="offset points", xytext=(dx, dy), ha=ha, fontsize=8)
    return points


def draw_torso(ax, hip, theta_T):
    """The torso as a box around the hip, pitched by theta_T (sense of Eq. 33)."""
    corners = np.array([[-0.15, -0.03], [0.15, -0.03], [0.15, 0.12], [-0.15, 0.12], [-0.15, -0.03]])
    ax.fill(*(hip + kinematics.rotate_torso_to_world(corners, theta_T)).T, color="0.85", zorder=0)
    ax.plot(*hip, "ko", ms=5)


def hip_over_support_foot(phi_sup, psi_sup, theta_T):
    """World hip position that puts the support foot at the origin."""
    theta1, theta2 = kinematics.local_from_task(phi_sup, psi_sup)
    return -kinematics.foot_position_world(np.zeros(2), theta1, theta2, theta_T, robot)


half = 0.5 * gait.theta_stride
below, left, right = (0, -28, "center"), (4, -28, "right"), (-4, -28, "left")
poses = [
    ("double support", 0.0, [(gait.phi_min, +half, "rear = support", left),
                             (gait.phi_min, -half, "front = swing", right)]),
    ("single support", 0.0, [(gait.phi_min, 0.0, "support", below),
                             (gait.phi_max, 0.0, "swing (lifted)", (8, -4, "left"))]),
    ("torso at $\\theta_T = -5°$", gait.theta_T_ss, [(gait.phi_min, 0.0 - gait.theta_T_ss, "support", below)]),
]
fig, axes = plt.subplots(1, 3, figsize=(10.5, 4.2), sharey=True)
for ax, (title, theta_T, legs) in zip(axes, poses):
    phi_sup, psi_sup = legs[0][:2]
    hip = hip_over_support_foot(phi_sup, psi_sup, theta_T)
    draw_torso(ax, hip, theta_T)
    for phi_leg, psi_leg, label, place in legs:
        draw_leg(ax, hip, phi_leg, psi_leg, theta_T, label, place)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.annotate("", xy=(0.22, 0.62), xytext=(0.06, 0.62), arrowprops={"arrowstyle": "->"})
    ax.text(0.14, 0.64, "walking (+x)", ha="center", fontsize=8)
    ax.set_title(title, fontsize=10)
    ax.set_aspect("equal")
    ax.set_xlim(-0.32, 0.32)
    ax.set_ylim(-0.1, 0.7)
    ax.set_xlabel("x (m)")
axes[0].set_ylabel("z (m)")
fig.suptitle("Parallelogram leg from eed.kinematics.leg_points (thick: thigh + shin; red: lever, knee link; orange: rod)",
             fontsize=9)
fig.tight_layout()
save(fig, "tutorial_02_leg_poses")

# %% [markdown]
# Look at the first panel: the *rear* leg's foot is behind the hip and it is the one with
# $\psi^w = +14°$. The knee points backward (the thigh swings back from the hip, the shin forward
# again). The lifted leg of the middle panel is $L_\mathrm{lift} = 0.5\cos 37° = 0.399$ m long, 8.6 cm shorter
# than the support leg — enough foot clearance to swing through. In the last panel the torso leans
# back ($\theta_T < 0$: front up), so a leg vertical in the world has $\psi = \psi^w - \theta_T = +5°$ in the torso.
#
# ## 3. The sign traps
#
# **(a) $\psi > 0$ means the foot is behind the hip.** With the angle origin above, Eq. (35) makes $\psi$
# grow as both joints turn backward; the rear leg of the paper's double support has $\psi^w > 0$.

# %%
foot_rear = kinematics.foot_position_local(*kinematics.local_from_task(gait.phi_min, +half))
hip_from_foot = kinematics.hip_relative_to_foot(kinematics.leg_length(gait.phi_min), +half)
print(f"psi = +14 deg: foot at x = {foot_rear[0]:+.4f} m relative to the hip (behind); "
      f"hip at x = {hip_from_foot[0]:+.4f} m relative to the foot (ahead)")
assert foot_rear[0] < 0 < hip_from_foot[0]

# %% [markdown]
# **(b) Eq. (37) is a compression rate.** The paper writes
# $\dot L = (l_\mathrm{thigh} + l_\mathrm{shin})\,\dot\phi\sin\phi$, but the time derivative of
# $L = (l_\mathrm{thigh} + l_\mathrm{shin})\cos\phi$ is $-(l_\mathrm{thigh} + l_\mathrm{shin})\,\dot\phi\sin\phi$:
# Eq. (37) is the rate at which the leg *shortens* (deviation D1). The package keeps it as
# `leg_compression_rate` and uses the true `leg_extension_rate` for the CoM velocity. The kick of
# Eq. (26) extends the support leg, so it *decreases* $\phi$ (`phi_rate_from_extension_rate`).
# A finite difference along a bending leg decides:

# %%
t = np.linspace(0.0, 0.2, 2001)
phi_t = gait.phi_min + 0.5 * t                           # the knee bends at 0.5 rad/s
dL_dt = np.gradient(kinematics.leg_length(phi_t), t)
eq37 = kinematics.leg_compression_rate(phi_t, 0.5)
print(f"finite-difference dL/dt at t = 0.1 s: {dL_dt[1000]:+.5f} m/s; Eq. (37): {eq37[1000]:+.5f} m/s")
assert np.allclose(dL_dt[1:-1], -eq37[1:-1], atol=1e-6)
assert np.allclose(kinematics.leg_extension_rate(phi_t, 0.5)[1:-1], dL_dt[1:-1], atol=1e-6)
kick = kinematics.phi_rate_from_extension_rate(gait.phi_min, 0.3)
print(f"a 0.3 m/s kick (extension) at phi = 14 deg needs phi_dot = {kick:+.2f} rad/s")
assert kick < 0

# %% [markdown]
# **(c) $\theta_T > 0$ pitches the front of the torso down.** For Eq. (33) to hold with the sign of $\psi$,
# the torso pitch must have the same sense: a positive pitch turns the torso's forward axis downward
# and swings a torso-fixed leg backward (toward larger $\psi^w$).

# %%
forward_axis = kinematics.rotate_torso_to_world(np.array([1.0, 0.0]), 10 * DEG)
print(f"theta_T = +10 deg: the torso's forward axis points to {forward_axis} (down)")
assert forward_axis[1] < 0
assert abs(kinematics.world_orientation(0.0, 10 * DEG) - 10 * DEG) < 1e-15

# %% [markdown]
# ## 4. An independent twin: CasADi
#
# `eed.symbolic.kinematics()` derives the same quantities a second way: it does not assume the
# parallelogram but builds the foot from the linkage's points (the knee link's angle comes from the rod
# end and the knee), obtains the inverse of Eq. (34)-(35) by solving the affine map symbolically,
# the length as $|\text{foot}|$ and its rate by the chain rule. If both agree at random poses inside the
# hardware joint limits (Sec. III-D), the closed forms are right — or wrong in two independent ways.

# %%
twin = symbolic.kinematics(robot)
lo, hi = actuation.joint_limits(robot)
rng = np.random.default_rng(2)
n_poses = 200
th1 = rng.uniform(lo[0], hi[0], n_poses)
th2 = rng.uniform(lo[1], hi[1], n_poses)
# Keep the poses where the leg is not folded through itself (0 < phi < 90 deg).
phis, _ = kinematics.task_from_local(th1, th2)
keep = (phis > 1 * DEG) & (phis < 89 * DEG)
th1, th2 = th1[keep], th2[keep]
foot_num = kinematics.foot_position_local(th1, th2)
foot_sym = np.array([np.array(twin["foot"](a, b)).ravel() for a, b in zip(th1, th2)])
err_foot = np.abs(foot_num - foot_sym).max()

# Jacobian d foot / d(theta1, theta2): CasADi's exact derivative vs a central finite difference
# of the numeric closed form.
h = 1e-6
jac_fd = np.stack([(kinematics.foot_position_local(th1 + h, th2) - kinematics.foot_position_local(th1 - h, th2)) / (2 * h),
                   (kinematics.foot_position_local(th1, th2 + h) - kinematics.foot_position_local(th1, th2 - h)) / (2 * h)],
                  axis=-1)
jac_sym = np.array([np.array(twin["foot_jacobian"](a, b)) for a, b in zip(th1, th2)])
err_jac = np.abs(jac_fd - jac_sym).max()

# Leg-length rate: chain rule on |foot| vs the extension rate dL/dt = -Eq. (37).
th1_dot, th2_dot = rng.normal(0.0, 2.0, (2, th1.size))
phi_num, _ = kinematics.task_from_local(th1, th2)
phi_dot_num, _ = kinematics.task_rates_from_local(th1_dot, th2_dot)
rate_num = kinematics.leg_extension_rate(phi_num, phi_dot_num)
rate_sym = np.array([float(twin["leg_rate"](a, b, c, d)) for a, b, c, d in zip(th1, th2, th1_dot, th2_dot)])
err_rate = np.abs(rate_num - rate_sym).max()

# The inverse map, derived symbolically vs written by hand.
back_sym = np.array([[float(v) for v in twin["local_from_task"](p, q)]
                     for p, q in zip(*kinematics.task_from_local(th1, th2))])
err_inv = np.abs(back_sym - np.column_stack([th1, th2])).max()

print(f"{th1.size} poses inside the joint limits")
print(f"max |foot_numeric - foot_casadi|      = {err_foot:.1e} m")
print(f"max |Jacobian_fd - Jacobian_casadi|   = {err_jac:.1e} m/rad")
print(f"max |dL/dt_numeric - dL/dt_casadi|    = {err_rate:.1e} m/s")
print(f"max |inverse_casadi - theta|          = {err_inv:.1e} rad")
assert err_foot < 1e-12 and err_jac < 1e-8 and err_rate < 1e-12 and err_inv < 1e-12

# %% [markdown]
# ## 5. Eq. (5): actuator position and velocity are implicit in one another
#
# Tutorial 01 counted $2k-1$ dimensions saved by dropping $\dot\Theta$ from the state. The reason is
# Eq. (5): for one actuator with inertia $J$ and spring $K$,
#
# $$\mathbf 1^\top\mathbf E = \tfrac12 J\dot\theta^2 + \tfrac12 K\theta^2 + C,$$
#
# so once the energy $\mathbf 1^\top\mathbf E$ is measured, $\theta$ fixes $|\dot\theta|$ (and $\dot\theta$ fixes $|\theta|$).
# The CasADi twin solves this with a Newton root-finder; here it runs with the replica's rotor
# inertia ($J$ = `ReplicaParams.armature`, a replica value the paper does not give) and a thigh spring.

# %%
relation = symbolic.actuator_energy_relation()
J, K, C = ReplicaParams().armature, robot.k_thigh, 50.0
theta_true, theta_dot_true = 0.05, 2.0
E_total = float(relation["energy"](theta_true, theta_dot_true, J, K, C))
recovered = float(relation["velocity_from_energy"](E_total, theta_true, J, K, C, 1.0))
print(f"E = {E_total:.5f} J at theta = {theta_true} rad, theta_dot = {theta_dot_true} rad/s")
print(f"root-finder: theta_dot = {recovered:.10f} rad/s from (E, theta) alone")
assert abs(recovered - theta_dot_true) < 1e-9

theta_grid = np.linspace(-0.09, 0.09, 181)
closed_form = np.sqrt(np.maximum(2.0 * (E_total - C - 0.5 * K * theta_grid**2) / J, 0.0))
inside = 0.5 * K * theta_grid**2 < E_total - C - 1e-6
roots = np.array([float(relation["velocity_from_energy"](E_total, th, J, K, C, 3.0)) for th in theta_grid[inside]])
assert np.allclose(roots, closed_form[inside], atol=1e-7)

fig2, ax2 = plt.subplots(figsize=(5, 3.2))
ax2.plot(theta_grid, closed_form, "k-", label=r"$+\sqrt{2(E - C - K\theta^2/2)/J}$")
ax2.plot(theta_grid, -closed_form, "k-")
ax2.plot(theta_grid[inside][::10], roots[::10], "o", ms=4, label="CasADi root-finder")
ax2.plot(theta_true, theta_dot_true, "r*", ms=12, label="the measured state")
ax2.set_xlabel(r"actuator position $\theta$ (rad)")
ax2.set_ylabel(r"$\dot\theta$ (rad/s)")
ax2.set_title(r"Eq. (5): one energy level, $\dot\theta$ implied by $\theta$", fontsize=10)
ax2.legend(fontsize=7, loc="lower center")
fig2.tight_layout()

# %% [markdown]
# The sign of $\dot\theta$ is the one thing the energy cannot tell; on the robot the task angles and
# their recent history carry it, which is why the energy state keeps $\Theta$ (Eq. 16) and, for the
# tangential energy, the sign of $\dot P_T$ (Eq. 18).
#
# ## Exercise
#
# In single support the swing leg is lifted to $\phi_\mathrm{max} = 37°$ and must then swing forward
# (which sign of $\psi$ is that?). **Using only the inverse of Eq. (34)-(35) by hand**, find the interval of $\psi$
# the lifted leg can reach before $\theta_1$ or $\theta_2$ hits a hardware limit of Sec. III-D
# ($\theta_1 \in [36.5°, 143.5°]$, $\theta_2 \in [-40.5°, 83.5°]$), and say which end is "forward".
# The check compares with the package's inverse and its joint-limit test.

# %%
# --- your answer (solution filled in; cover it and try first) ---
# theta1 = 90 - 37 - psi >= 36.5  ->  psi <= 16.5;   theta1 <= 143.5  ->  psi >= -90.5
# theta2 = 37 - psi - 20 >= -40.5 ->  psi <= 57.5;   theta2 <= 83.5   ->  psi >= -66.5
my_psi_low, my_psi_high = -66.5 * DEG, 16.5 * DEG
my_forward_end = "low"          # psi < 0: foot in front of the hip
# --- self-check ---
for psi_test, inside_expected in [(my_psi_low + 1e-6, True), (my_psi_high - 1e-6, True),
                                  (my_psi_low - 1e-3, False), (my_psi_high + 1e-3, False)]:
    theta1_t, theta2_t = kinematics.local_from_task(gait.phi_max, psi_test)
    inside_now = actuation.within_joint_limits([theta1_t, theta2_t, theta1_t, theta2_t], robot)
    assert inside_now == inside_expected, f"psi = {psi_test / DEG:.3f} deg: inside limits is {inside_now}"
foot_low = kinematics.foot_position_local(*kinematics.local_from_task(gait.phi_max, my_psi_low))
assert (my_forward_end == "low") == (foot_low[0] > 0), "which end puts the foot in front of the hip?"
print(f"lifted leg: psi in [{my_psi_low / DEG:.1f}, {my_psi_high / DEG:.1f}] deg; "
      f"forward is the {my_forward_end} end: correct")
