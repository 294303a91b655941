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
# # 07 · The walking trajectory and the state-aware control space
#
# Tutorial 06 showed the planner; this one shows *what it is asked to do*. The paper turns walking into
# two control problems (Sec. III-C, IV-C): in double support (DS) reach the target energy $E^*$ with a kick
# of the rear leg; in single support (SS) swing the free leg along a reference that depends on where the
# support leg is. And it confines the planner to a small box around a theoretical control (Sec. IV-C4).
# `eed.gait` implements both.
#
# **You will learn**
#
# 1. the DS reference, Eq. (8)-(11): $E^*$ and its parts, constant in time;
# 2. the SS reference, Eq. (12)-(14): swing-leg length $S_L(\psi^w_\mathrm{sup})$ and orientation $S_\psi(\psi^w_\mathrm{sup})$ as functions of
#    the support leg — here sums of normalised sigmoids (the paper's human-gait fit is not available;
#    interpretation G1) — drawn as a walking step;
# 3. the theoretical controls: the kick of Eq. (25)-(26) and the swing rates of Eq. (27)-(28);
# 4. the state-aware boxes of Eq. (24), (29), (30), $u^* \pm \delta$, against the "full" and "none" modes of
#    the ablation in Sec. V-A2, and how they are kept inside the actuator limits;
# 5. the immediate losses of Eq. (21) and (23) that the planner minimises inside those boxes.

# %%
import matplotlib.pyplot as plt
import numpy as np

from eed import energy, kinematics
from eed.gait import control_space, losses, reference
from eed.params import DEG, GaitParams, PlannerParams, RobotParams

from _figures import save

robot, gait, planner_params = RobotParams(), GaitParams(), PlannerParams()
L_stan, L_lift = energy.stance_length(robot, gait), energy.lifted_length(robot, gait)

# %% [markdown]
# ## 1. Double support: a constant energy target, Eq. (8)-(11)
#
# $$E^* = m|g|L_\mathrm{stan} + \tfrac12 m\,\mathbf 1^\top\mathbf v_p^{\circ2},\qquad
# \mathbf T^{DS}_t = \{E^*_{g,t} = m|g|L_\mathrm{stan},\ \mathbf E^*_{k,t} = \tfrac12 m\mathbf v_p^{\circ2}\}.$$
#
# Energy conservation says a robot holding $E^*$ vaults over its support leg and passes the top at $v_p$
# (tutorial 01 integrated exactly that). So the whole DS job is: bring $\mathbf 1^\top\mathbf E$ to $E^*$.

# %%
ds_ref = reference.ds_reference(robot, gait)
print(f"E_g* = {ds_ref.E_g:.3f} J, E_k* = {ds_ref.E_k:.3f} J, E* = {ds_ref.E_star:.3f} J (Eq. 19 prints 54.426)")
for v_p in (0.3, 0.4, 0.7):
    print(f"  v_p = {v_p} m/s: E* = {reference.ds_reference(robot, gait.with_speed(v_p)).E_star:.3f} J")
assert abs(ds_ref.E_star - energy.target_energy(robot, gait)) < 1e-12

# %% [markdown]
# ## 2. Single support: the swing leg follows the support leg, Eq. (12)-(14)
#
# "To synchronize the inverted pendulum's swing motion, the swing leg's references must be a function of
# the support leg orientation" (Sec. III-C):
#
# $$L^*_{\mathrm{swg},t} = S_L(\psi^w_{\mathrm{sup},t}),\qquad \psi^*_{\mathrm{swg},t} = S_\psi(\psi^w_{\mathrm{sup},t}).$$
#
# The package writes them over the stride phase $p = (\psi^w_\mathrm{sup} + \tfrac12\theta_\mathrm{stride})/\theta_\mathrm{stride} \in [0, 1]$ (lift-off at
# $\psi^w_\mathrm{sup} = -14°$, support foot in front; touch-down at $+14°$): the leg shortens from $L_\mathrm{stan}$ to $L_\mathrm{lift}$ early
# and re-extends before touch-down, while its orientation swings from $+14°$ (behind) to $-14°$ (in front).
# Each sigmoid is normalised to be exactly 0 and 1 at the ends, so the references start and end in the
# DS stance configuration $\mathbf R^{DS}$. The planner compares in $\phi$: $\phi^* = \arccos(L^*/(l_\mathrm{thigh} + l_\mathrm{shin}))$ (inverse Eq. 36).

# %%
psi_sup = np.linspace(-0.5, 0.5, 201) * gait.theta_stride
swing = reference.swing_reference(psi_sup, robot, gait)
print(f"start: L* = {swing.L[0]:.4f} m, psi* = {swing.psi_w[0] / DEG:+.2f} deg;  "
      f"end: L* = {swing.L[-1]:.4f} m, psi* = {swing.psi_w[-1] / DEG:+.2f} deg;  "
      f"shortest {swing.L.min():.4f} m (L_lift = {L_lift:.4f})")
assert abs(swing.L[0] - L_stan) < 1e-9 and abs(swing.L[-1] - L_stan) < 1e-9
assert abs(swing.psi_w[0] - 0.5 * gait.theta_stride) < 1e-9 and abs(swing.psi_w[-1] + 0.5 * gait.theta_stride) < 1e-9
assert abs(swing.L.min() - L_lift) < 1e-4          # on a 201-point grid

# %% [markdown]
# Drawn as a step: the support foot stays at the origin, the hip moves on the support leg's arc,
# $(L_\mathrm{stan}\sin\psi^w_\mathrm{sup}, L_\mathrm{stan}\cos\psi^w_\mathrm{sup})$ (`hip_relative_to_foot`), and the swing foot hangs from the hip at
# $(L^*, \psi^*)$. Its height above the ground is the foot clearance.

# %%
hip = kinematics.hip_relative_to_foot(L_stan, psi_sup)
swing_foot = hip - kinematics.hip_relative_to_foot(swing.L, swing.psi_w)
clearance = swing_foot[:, 1]
print(f"swing foot: from x = {swing_foot[0, 0]:+.3f} m to {swing_foot[-1, 0]:+.3f} m (step {swing_foot[-1, 0] - swing_foot[0, 0]:.3f} m), "
      f"peak clearance {clearance.max() * 100:.1f} cm")
assert abs(clearance[0]) < 1e-9 and abs(clearance[-1]) < 1e-9 and clearance[1:-1].min() > 0

# %% [markdown]
# How long is a swing? The support leg is an inverted pendulum of length $L_\mathrm{stan}$ passing the top at
# $v_p$: `pendulum_support_trajectory` integrates $(L\dot\psi)^2 = v_p^2 + 2|g|L(1-\cos\psi)$. A perfect tracker of the
# reference along it needs the actuator rates of `implied_actuator_rates` — they must stay below the
# 6 rad/s limit (Sec. IV-A1) for the reference to be feasible at all.

# %%
psi_t, psi_dot_t = reference.pendulum_support_trajectory(gait.v_p, robot, gait)
t_ss = np.arange(psi_t.size) * 1e-3
rates = np.abs(reference.implied_actuator_rates(psi_t, psi_dot_t, 0.0, robot, gait)).max(axis=-1)
print(f"SS lasts {t_ss[-1]:.3f} s at v_p = {gait.v_p} m/s ({t_ss[-1] / robot.dt:.0f} control steps); "
      f"a perfect tracker peaks at {rates.max():.2f} rad/s (limit {robot.u_max})")
assert rates.max() < robot.u_max

# %% [markdown]
# ## 3. Theoretical controls and the state-aware boxes, Eq. (24)-(30)
#
# **DS**, Eq. (25)-(26): the energy still missing must come from the kick's radial kinetic energy,
#
# $$E_R^* = \max(E^* - E_g - E_T, 0),\qquad \dot L^*_\mathrm{sup} = \sqrt{2E_R^*/m},$$
#
# converted to the support leg's inner-angle rate with Eq. (37) — which is a compression rate (deviation D1),
# so the extending kick is $\dot\phi^*_\mathrm{sup} = -\dot L^*/(l\sin\phi_\mathrm{sup}) \le 0$. Eq. (29) lets the planner explore
# $[\dot\phi^* - \delta, \dot\phi^* + \delta]$, $\delta = 1.2$ rad/s in simulation (about 20 % of the actuator range), clipped to what the
# actuators can do next to the $\psi_\mathrm{sup}$ hold and above a knee-stop guard (deviation G7). Below: the box in
# the rear-leg DS pose as a function of the forward speed (which sets $E_T$).

# %%
E_g_ds = energy.gravitational_energy(L_stan * np.cos(0.5 * gait.theta_stride), robot.m, robot.g)
speeds = np.linspace(-0.3, 0.9, 121)
E_T_signed = energy.signed_tangential_energy(energy.kinetic_energy(speeds, robot.m), speeds)
boxes = {mode: [control_space.ds_control_space(E_g_ds, e_t, gait.phi_min, 0.0, ds_ref.E_star, H=1, mode=mode)
                for e_t in E_T_signed] for mode in control_space.MODES}
u_star_ds = np.array([b.u_star[0, 0] for b in boxes["state-aware"]])
v_no_kick = np.sqrt(2 * (ds_ref.E_star - E_g_ds) / robot.m)
print(f"at rest the kick is phi_sup_dot* = {u_star_ds[np.argmin(np.abs(speeds))]:.2f} rad/s; "
      f"no kick is needed above {v_no_kick:.3f} m/s (E_T >= E* - E_g = {ds_ref.E_star - E_g_ds:.3f} J)")
assert np.all(u_star_ds <= 0) and np.all(u_star_ds[speeds > v_no_kick + 1e-6] == 0)

# %% [markdown]
# **SS**, Eq. (27)-(28): the swing rates that would close the distance to the reference in one control step,
#
# $$\dot\phi^*_{\mathrm{swg},t} = \alpha(\phi^*_{\mathrm{swg},t} - \phi_{\mathrm{swg},t}),\qquad \dot\psi^*_{\mathrm{swg},t} = \alpha(\psi^*_{\mathrm{swg},t} - \psi^w_{\mathrm{swg},t}),\qquad \alpha = 40\ \mathrm{s}^{-1},$$
#
# the distance taken in world space because $S_\psi$ is a world orientation (deviation G6). Eq. (30) boxes both
# by $\pm\delta$; the two share the swing leg's two actuators
# ($\dot\theta_1 = -\dot\phi - \dot\psi$, $\dot\theta_2 = \dot\phi - \dot\psi$), so the package splits the 6 rad/s budget between
# them when they need more. Here a "No pMPC" swing (apply $u^*$, made feasible) along the pendulum at
# 40 Hz, kinematics only — the springs that made "No pMPC" fail in Fig. 7 are not simulated here:

# %%
steps = np.arange(0, psi_t.size, int(round(robot.dt / 1e-3)))
phi_swg, psi_swg_w = gait.phi_min, 0.5 * gait.theta_stride          # lift-off: rear leg at stance
H = planner_params.H
log = {"t": [], "u": [], "lo": [], "hi": [], "applied": [], "phi": [], "psi": [], "loss": []}
for k, i in enumerate(steps):
    future = np.minimum(i + (np.arange(H) + 1) * 25, psi_t.size - 1)  # next H control steps
    targets = losses.ss_targets(psi_t[future], robot, gait)
    box = control_space.ss_control_space(phi_swg, psi_swg_w, targets[:, 0], targets[:, 1], H=H)
    applied = control_space.ss_control_space(phi_swg, psi_swg_w, targets[:, 0], targets[:, 1], H=H,
                                             mode="none").lo[0]
    log["t"].append(t_ss[i]), log["u"].append(box.u_star[0]), log["lo"].append(box.lo[0]), log["hi"].append(box.hi[0])
    log["applied"].append(applied)
    ref_now = reference.swing_reference(psi_t[i], robot, gait)
    log["loss"].append(float(losses.ss_loss(ref_now.phi, ref_now.psi_w, phi_swg, psi_swg_w, 0.0)))
    log["phi"].append(phi_swg), log["psi"].append(psi_swg_w)              # the state at time t
    phi_swg, psi_swg_w = phi_swg + robot.dt * applied[0], psi_swg_w + robot.dt * applied[1]
u_ss, lo_ss, hi_ss, applied_ss = (np.array(log[key]) for key in ("u", "lo", "hi", "applied"))
corners = [(a[:, 0], b[:, 1]) for a in (lo_ss, hi_ss) for b in (lo_ss, hi_ss)]
mapped = np.array([np.stack(kinematics.local_rates_from_task(*c), axis=-1) for c in corners])
print(f"{len(steps)} SS steps; |u*| peaks at {np.abs(u_ss).max(axis=0)} rad/s (phi, psi); "
      f"Eq. (23) loss from {log['loss'][0]:.3f} to {log['loss'][-1]:.3f} (best -1)")
print(f"box half-widths {np.round(0.5 * (hi_ss - lo_ss).max(axis=0), 3)} rad/s (delta = {planner_params.delta_sim})")
assert np.all((lo_ss <= applied_ss + 1e-12) & (applied_ss <= hi_ss + 1e-12))  # feasible u* in the box
assert np.all(np.abs(mapped) <= robot.u_max + 1e-9)                  # box corners stay within +-6 rad/s
assert log["loss"][-1] < -0.99

# %% [markdown]
# The kinematic swing follows the reference (the loss of Eq. 23 stays near its best value −1), and every
# control inside the boxes maps to actuator rates inside ±6 rad/s. On the replica the springs deflect
# under these commands, so the real leg lags — that is what the planner, searching inside these boxes
# with a learned model that knows the springs, corrects for.

# %%
fig, axes = plt.subplots(2, 2, figsize=(11.5, 7.5))
ax = axes[0, 0]
for j in np.linspace(0, psi_sup.size - 1, 7).astype(int):
    fade = 0.25 + 0.75 * j / (psi_sup.size - 1)                       # later in the step: darker
    ax.plot([0, hip[j, 0]], [0, hip[j, 1]], color="C0", alpha=fade, lw=2)
    ax.plot([hip[j, 0], swing_foot[j, 0]], [hip[j, 1], swing_foot[j, 1]], color="C1", alpha=fade, lw=2)
ax.plot(hip[:, 0], hip[:, 1], "k:", lw=1, label="hip (CoM)")
ax.plot(swing_foot[:, 0], swing_foot[:, 1], "C1--", lw=1, label="swing foot")
ax.axhline(0, color="k", lw=0.8)
ax.set_aspect("equal")
ax.set_xlabel("x (m)")
ax.set_ylabel("z (m)")
ax.set_title("one SS step: support leg (blue), swing leg (orange)", fontsize=10)
ax.legend(fontsize=7, loc="center left")
ax = axes[0, 1]
p = (psi_sup + 0.5 * gait.theta_stride) / gait.theta_stride
ax.plot(p, swing.phi / DEG, "C0", label=r"$\phi^*_\mathrm{swg}$ = arccos($S_L$ / l)  (Eq. 12)")
ax.plot(p, swing.psi_w / DEG, "C3", label=r"$\psi^*_\mathrm{swg} = S_\psi$  (Eq. 13)")
ax.plot(np.interp(log["t"], t_ss, (psi_t + 0.5 * gait.theta_stride) / gait.theta_stride),
        np.array(log["phi"]) / DEG, "C0.", ms=3, label="kinematic No-pMPC swing")
ax.plot(np.interp(log["t"], t_ss, (psi_t + 0.5 * gait.theta_stride) / gait.theta_stride),
        np.array(log["psi"]) / DEG, "C3.", ms=3)
ax.set_xlabel(r"stride phase p ($\psi^w_\mathrm{sup}$ from -14° to +14°)")
ax.set_ylabel("deg")
ax.set_title("SS references (interpretation G1)", fontsize=10)
ax.legend(fontsize=7)
ax = axes[1, 0]
for mode, style in (("full", "0.7"), ("state-aware", "C2")):
    lo = np.array([b.lo[0, 0] for b in boxes[mode]])
    hi = np.array([b.hi[0, 0] for b in boxes[mode]])
    ax.fill_between(speeds, lo, hi, color=style, alpha=0.35 if mode == "full" else 0.5, label=f"'{mode}' box")
ax.plot(speeds, u_star_ds, "k", lw=1.5, label=r"$\dot\phi^*_\mathrm{sup}$, Eq. (25)-(26)")
ax.axvline(v_no_kick, color="k", ls=":", lw=0.8)
ax.set_xlabel("forward speed in the DS pose (m/s)")
ax.set_ylabel(r"$\dot\phi_\mathrm{sup}$ (rad/s)")
ax.set_title("DS control space, Eq. (29)", fontsize=10)
ax.legend(fontsize=7, loc="lower right")
ax = axes[1, 1]
t_log = np.array(log["t"])
for i, (name, color) in enumerate(((r"$\dot\phi_\mathrm{swg}$", "C0"), (r"$\dot\psi_\mathrm{swg}$", "C3"))):
    ax.fill_between(t_log, lo_ss[:, i], hi_ss[:, i], color=color, alpha=0.3, step="post")
    ax.step(t_log, u_ss[:, i], color=color, where="post", lw=1.2, label=f"{name}: $u^*$ and box")
ax.axhline(robot.u_max, color="r", lw=0.8, ls="--", label=r"$\pm u_\mathrm{max}$")
ax.axhline(-robot.u_max, color="r", lw=0.8, ls="--")
ax.set_xlabel("time in SS (s)")
ax.set_ylabel("rad/s")
ax.set_title("SS control space along the swing, Eq. (30)", fontsize=10)
ax.legend(fontsize=7, loc="lower left")
fig.tight_layout()
save(fig, "tutorial_07_walking_trajectory")

# %% [markdown]
# ## Exercise
#
# The robot is in the DS pose ($\phi_\mathrm{sup} = 14°$, $\psi^w_\mathrm{sup} = +14°$) moving forward at 0.3 m/s. **Compute the theoretical
# kick $\dot\phi^*_\mathrm{sup}$ of Eq. (25)-(26) by hand** — $E_g = m|g|L_\mathrm{stan}\cos 14°$, $E_T = \tfrac12 m v^2$, then $E_R^*$, $\dot L^*$ and the
# conversion with the *true* derivative of Eq. (36) — and check it against `control_space.theoretical_kick`.

# %%
# --- your answer (solution filled in; cover it and try first) ---
l_leg = robot.l_thigh + robot.l_shin
my_E_g = robot.m * robot.g * l_leg * np.cos(14 * DEG) * np.cos(14 * DEG)
my_E_T = 0.5 * robot.m * 0.3**2
my_E_R = max(energy.target_energy(robot, gait) - my_E_g - my_E_T, 0.0)
my_kick = -np.sqrt(2 * my_E_R / robot.m) / (l_leg * np.sin(14 * DEG))
# --- self-check ---
reference_kick = control_space.theoretical_kick(my_E_g, my_E_T, 14 * DEG, energy.target_energy(robot, gait), robot)
assert abs(my_kick - float(reference_kick)) < 1e-9, f"the kick should be {float(reference_kick):.4f} rad/s"
print(f"E_R* = {my_E_R:.3f} J -> kick phi_sup_dot* = {my_kick:.3f} rad/s (extends the leg: phi decreases): correct")
