"""The energy-state walking trajectory: Eq. (8)-(14), Sec. III-C and IV-C1/IV-C2.

* Eq. (8)/(19): target energy ``E* = m |g| L_stan + 0.5 m v_p**2`` (computed by :mod:`eed.energy`).
* Eq. (9)-(11): the DS reference ``T^DS = {E_g* = m |g| L_stan, E_k* = 0.5 m v_p**2}``, constant in time.
* Eq. (12)-(14): the SS reference ``T^SS = {L_swg* = S_L(psi_sup^w), psi_swg* = S_psi(psi_sup^w)}``,
  functions of the support leg's world orientation, here sums of (normalised) sigmoids.
* Inverse of Eq. (36): ``phi_swg* = arccos(L_swg* / (l_thigh + l_shin))``, the form Eq. (23) compares.

Interpretation (deviation row G1): the paper fits its sigmoids to a human gait analysis (its ref. [24],
not available here) and shows them only as dashed lines in Fig. 8. The profile below is designed
from the textbook shape of normal human sagittal swing kinematics (Winter, *Biomechanics and Motor
Control of Human Gait*, 1991; Perry & Burnfield, *Gait Analysis*, 2010), used qualitatively, not
fitted to data:

* knee flexion (here: leg shortening) rises quickly in initial swing, peaks at about a third of swing
  and re-extends through mid/terminal swing, the leg being straight (here: back at stance length)
  well before heel strike;
* the leg axis (hip-ankle line, here psi_swg^w) progresses forward as one smooth S-shape centred a
  little before mid-swing; it is at rest at both ends.

The stride phase ``p = (psi_sup^w - psi_start) / theta_stride`` runs from 0 at lift-off (support leg
in front at ``psi_sup^w = -0.5 theta_stride``) to 1 when the support leg is behind at
``+0.5 theta_stride``; outside [0, 1] it is clipped, so the references hold the stance configuration
there. Each sigmoid is normalised to be exactly 0 at p = 0 and 1 at p = 1, so both references start
*and* end exactly at the DS stance configuration (``R^DS``): ``L_swg* = L_stan``,
``psi_swg* = +0.5 theta_stride`` at p = 0 and ``-0.5 theta_stride`` at p = 1. The slopes are
moderate: a perfect tracker at a constant 0.5 m/s needs at most ~4 rad/s at any actuator (see
:func:`implied_actuator_rates`, ``python -m eed.gait.reference --report``), unlike the steep lift of
the walking notes' prototype (23 deg in two control steps) that saturated 6 rad/s on 38% of steps.

Run ``python -m eed.gait.reference --plot docs/img/swing_reference.png`` to redraw the figure.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize

from eed import energy, kinematics
from eed.params import DEG, GaitParams, RobotParams, param

_R = RobotParams()
_G = GaitParams()


@dataclass(frozen=True)
class SwingReferenceParams:
    """Shape of the swing-leg references S_L, S_psi (Eq. 12-13), in units of the stride phase p."""

    c_lift: float = param(
        0.18, "c_lift", "1 (stride phase)",
        "chosen here: centre of the lift sigmoid; human knee flexion rises in initial swing "
        "(interpretation G1)")
    w_lift: float = param(
        0.07, "w_lift", "1 (stride phase)",
        "chosen here: width of the lift sigmoid; wide enough that a perfect tracker stays below "
        "~4 rad/s per actuator at 0.5 m/s")
    c_extend: float = param(
        0.62, "c_extend", "1 (stride phase)",
        "chosen here: centre of the re-extension sigmoid; the human knee is straight again at ~85-90% "
        "of swing, so the leg is at L_stan before touchdown")
    w_extend: float = param(
        0.08, "w_extend", "1 (stride phase)",
        "chosen here: width of the re-extension sigmoid (a little gentler than the lift, as in humans)")
    c_swing: float = param(
        0.45, "c_swing", "1 (stride phase)",
        "chosen here: centre of the forward swing of the leg axis, a little before mid-swing")
    w_swing: float = param(
        0.11, "w_swing", "1 (stride phase)",
        "chosen here: width of the forward swing sigmoid; the leg axis is nearly at rest at both ends")


@dataclass(frozen=True)
class DSReference:
    """Eq. (9)-(11): ``T^DS = {E_g*, E_k*}`` (constant over time); ``E_star`` is Eq. (8)."""

    E_g: float
    """Eq. (9): ``E_g* = m |g| L_stan``, J."""
    E_k: float
    """Eq. (10): ``E_k* = 0.5 m v_p**2`` (v_p along x only), J."""

    @property
    def E_star(self) -> float:
        """Eq. (8): ``E* = E_g* + 1^T E_k*``, J."""
        return self.E_g + self.E_k


def ds_reference(robot: RobotParams = _R, gait: GaitParams = _G) -> DSReference:
    """Eq. (9)-(11) from :mod:`eed.energy`; ``.E_star`` equals ``eed.energy.target_energy``."""
    return DSReference(E_g=energy.target_gravitational_energy(robot, gait),
                       E_k=energy.target_kinetic_energy(robot, gait))


@dataclass(frozen=True)
class SwingReference:
    """The SS reference of Eq. (12)-(14) at some support orientations, with its derivatives."""

    L: np.ndarray
    """Eq. (12): ``L_swg* = S_L(psi_sup^w)``, m."""
    phi: np.ndarray
    """``phi_swg* = arccos(L_swg* / l_leg)`` (inverse Eq. 36), rad."""
    psi_w: np.ndarray
    """Eq. (13): ``psi_swg*`` (world orientation of the swing leg), rad."""
    dL: np.ndarray
    """``dS_L / dpsi_sup^w``, m/rad."""
    dphi: np.ndarray
    """``dphi_swg* / dpsi_sup^w``, rad/rad."""
    dpsi_w: np.ndarray
    """``dS_psi / dpsi_sup^w``, rad/rad."""


def stride_phase(psi_sup_w, gait: GaitParams = _G):
    """``p = clip((psi_sup^w + 0.5 theta_stride) / theta_stride, 0, 1)`` and ``dp/dpsi_sup^w``
    (``1/theta_stride`` inside the stride, 0 where clipped). Returns ``(p, dp)``."""
    psi_sup_w = np.asarray(psi_sup_w, dtype=float)
    if not np.all(np.isfinite(psi_sup_w)):
        raise ValueError(f"support-leg orientation must be finite, got {psi_sup_w!r}")
    raw = (psi_sup_w + 0.5 * gait.theta_stride) / gait.theta_stride
    inside = (raw > 0.0) & (raw < 1.0)
    return np.clip(raw, 0.0, 1.0), np.where(inside, 1.0 / gait.theta_stride, 0.0)


def normalised_sigmoid(p, c: float, w: float):
    """``s(p) = (sigma((p - c)/w) - sigma(-c/w)) / (sigma((1 - c)/w) - sigma(-c/w))`` with the
    logistic sigma: exactly 0 at p = 0 and 1 at p = 1, increasing. Returns ``(s, ds/dp)``."""
    s0, span = _sigmoid_ends(float(c), float(w))
    sp = 1.0 / (1.0 + np.exp(-(np.asarray(p, dtype=float) - c) / w))
    return (sp - s0) / span, sp * (1.0 - sp) / (w * span)


@functools.lru_cache(maxsize=64)
def _sigmoid_ends(c: float, w: float) -> tuple[float, float]:
    """``sigma(0)`` and ``sigma(1) - sigma(0)`` of the logistic ``sigma((p - c)/w)``."""
    if not w > 0.0:
        raise ValueError(f"sigmoid width must be positive, got {w!r}")
    s0 = 1.0 / (1.0 + math.exp(c / w))
    return s0, 1.0 / (1.0 + math.exp(-(1.0 - c) / w)) - s0


def _lift_bump(p, shape: SwingReferenceParams):
    """The lift profile ``b(p) = s_lift(p) - s_extend(p)`` and ``db/dp`` (0 at both ends)."""
    a, da = normalised_sigmoid(p, shape.c_lift, shape.w_lift)
    e, de = normalised_sigmoid(p, shape.c_extend, shape.w_extend)
    return a - e, da - de


@functools.lru_cache(maxsize=32)
def _bump_peak(shape: SwingReferenceParams) -> float:
    """``max_p b(p)`` (grid search refined by a bounded scalar search), so that the lift reaches
    exactly ``L_lift``."""
    grid = np.linspace(0.0, 1.0, 2001)
    b, _ = _lift_bump(grid, shape)
    k = int(np.argmax(b))
    if b[k] <= 0.0:
        raise ValueError(f"swing reference shape lifts nothing (c_lift must precede c_extend): {shape}")
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    res = optimize.minimize_scalar(lambda p: -float(_lift_bump(p, shape)[0]), bounds=(lo, hi),
                                   method="bounded", options={"xatol": 1e-12})
    return max(float(-res.fun), float(b[k]))


def swing_reference(psi_sup_w, robot: RobotParams = _R, gait: GaitParams = _G,
                    shape: SwingReferenceParams = SwingReferenceParams()) -> SwingReference:
    """Eq. (12)-(13) and their derivatives w.r.t. ``psi_sup^w``:

    ``S_L = L_stan - (L_stan - L_lift) b(p) / max b``, ``b = s_lift(p) - s_extend(p)``;
    ``S_psi = 0.5 theta_stride - theta_stride s_swing(p)``;
    ``phi* = arccos(S_L / l_leg)``, ``dphi*/dpsi = -(dS_L/dpsi) / (l_leg sin phi*)``."""
    # Deviation: G1 -- the paper's sigmoids are fitted to human data (ref. [24]) we do not have; these
    # are designed from the textbook shape of human swing kinematics and normalised to start and end
    # exactly at the DS stance configuration.
    p, dp = stride_phase(psi_sup_w, gait)
    L_stan = energy.stance_length(robot, gait)
    L_lift = energy.lifted_length(robot, gait)
    b, db = _lift_bump(p, shape)
    A = (L_stan - L_lift) / _bump_peak(shape)
    L = L_stan - A * b
    dL = -A * db * dp
    s, ds = normalised_sigmoid(p, shape.c_swing, shape.w_swing)
    psi_w = 0.5 * gait.theta_stride - gait.theta_stride * s
    dpsi_w = -gait.theta_stride * ds * dp
    # Round-off can put L a hair above l_leg cos(phi_min); clip inside arccos's domain.
    phi = kinematics.phi_from_length(np.clip(L, 0.0, robot.l_leg), robot.l_leg)
    dphi = -dL / (robot.l_leg * np.sin(phi))
    return SwingReference(L=L, phi=phi, psi_w=psi_w, dL=dL, dphi=dphi, dpsi_w=dpsi_w)


# --- How fast a perfect tracker would have to move --------------------------------------------------


def implied_actuator_rates(psi_sup_w, psi_sup_w_dot, theta_T_dot=0.0, robot: RobotParams = _R,
                           gait: GaitParams = _G,
                           shape: SwingReferenceParams = SwingReferenceParams()) -> np.ndarray:
    """Swing-leg actuator rates a perfect tracker of Eq. (12)-(13) needs, ``(..., 2)`` =
    (theta1_dot, theta2_dot): ``phi_dot = dphi*/dpsi * psi_sup^w_dot``,
    ``psi_swg_dot = dS_psi/dpsi * psi_sup^w_dot - theta_T_dot`` (Eq. 33), mapped with
    :func:`eed.kinematics.local_rates_from_task` (spring deflection rates ignored)."""
    ref = swing_reference(psi_sup_w, robot, gait, shape)
    rate = np.asarray(psi_sup_w_dot, dtype=float)
    t1, t2 = kinematics.local_rates_from_task(ref.dphi * rate, ref.dpsi_w * rate - theta_T_dot)
    return np.stack([t1, t2], axis=-1)


def pendulum_support_trajectory(v_peak: float, robot: RobotParams = _R, gait: GaitParams = _G,
                                dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Support orientation ``psi_sup^w(t)`` and rate over one SS phase of a rigid inverted pendulum
    of length L_stan through ``-0.5 theta_stride -> +0.5 theta_stride`` whose speed at the top is
    ``v_peak`` (the meaning of v_p in Eq. 8): ``(L psi_dot)^2 = v_peak^2 + 2 g L (1 - cos psi)``.
    Returns ``(psi, psi_dot)`` sampled every ``dt`` seconds."""
    if not v_peak > 0.0:
        raise ValueError(f"v_peak must be positive, got {v_peak!r}")
    L = energy.stance_length(robot, gait)
    psi = [-0.5 * gait.theta_stride]
    while psi[-1] < 0.5 * gait.theta_stride:
        # midpoint rule on d psi / dt = omega(psi)
        w0 = np.sqrt(v_peak**2 + 2 * robot.g * L * (1 - np.cos(psi[-1]))) / L
        mid = psi[-1] + 0.5 * dt * w0
        psi.append(psi[-1] + dt * np.sqrt(v_peak**2 + 2 * robot.g * L * (1 - np.cos(mid))) / L)
    psi = np.array(psi[:-1])
    return psi, np.sqrt(v_peak**2 + 2 * robot.g * L * (1 - np.cos(psi))) / L


def saturation_report(robot: RobotParams = _R, gait: GaitParams = _G,
                      shape: SwingReferenceParams = SwingReferenceParams()) -> dict:
    """Peak swing actuator rate and the fraction of SS time above ``u_max`` for a perfect tracker,
    (a) at constant CoM speeds (``psi_sup^w_dot = v / L_stan``) and (b) along the inverted pendulum
    of :func:`pendulum_support_trajectory` for several peak speeds; torso pitch held constant."""
    out: dict = {"u_max": robot.u_max, "constant_speed": {}, "pendulum_peak_speed": {}}
    p = np.linspace(-0.5, 0.5, 4001) * gait.theta_stride
    L = energy.stance_length(robot, gait)
    for v in (0.3, 0.4, 0.5, 0.6, 0.7, 0.8):
        r = np.abs(implied_actuator_rates(p, v / L, 0.0, robot, gait, shape)).max(axis=-1)
        out["constant_speed"][f"{v:.1f}"] = {"peak_rad_s": round(float(r.max()), 3),
                                             "fraction_above": round(float((r > robot.u_max).mean()), 4),
                                             "ss_duration_s": round(gait.theta_stride * L / v, 3)}
    for v in (0.3, 0.4, 0.5, 0.7):
        psi, rate = pendulum_support_trajectory(v, robot, gait)
        r = np.abs(implied_actuator_rates(psi, rate, 0.0, robot, gait, shape)).max(axis=-1)
        out["pendulum_peak_speed"][f"{v:.1f}"] = {"peak_rad_s": round(float(r.max()), 3),
                                                  "fraction_above": round(float((r > robot.u_max).mean()), 4),
                                                  "ss_duration_s": round(len(psi) * 1e-3, 3)}
    return out


def plot_swing_reference(path: str, robot: RobotParams = _R, gait: GaitParams = _G,
                         shape: SwingReferenceParams = SwingReferenceParams()) -> None:
    """Draw S_L, phi*, S_psi and the implied actuator rates against psi_sup^w to ``path`` (PNG)."""
    import matplotlib  # optional: only needed to redraw the documentation figure

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    psi = np.linspace(-0.6, 0.6, 1201) * gait.theta_stride
    ref = swing_reference(psi, robot, gait, shape)
    L_stan, L_lift = energy.stance_length(robot, gait), energy.lifted_length(robot, gait)
    fig, ax = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    x = psi / DEG
    ax[0, 0].plot(x, ref.L, "k--", label="S_L (Eq. 12)")
    ax[0, 0].axhline(L_stan, color="C0", lw=0.8, label="L_stan")
    ax[0, 0].axhline(L_lift, color="C1", lw=0.8, label="L_lift")
    ax[0, 0].set_ylabel("swing leg length L_swg* [m]")
    ax[0, 1].plot(x, ref.phi / DEG, "k--", label="phi_swg* = arccos(S_L / l_leg)")
    ax[0, 1].set_ylabel("phi_swg* [deg]")
    ax[1, 0].plot(x, ref.psi_w / DEG, "k--", label="S_psi (Eq. 13)")
    ax[1, 0].set_ylabel("psi_swg*^w [deg] (+ = foot behind hip)")
    for v, style in ((0.4, "C2"), (0.5, "C3"), (0.7, "C4")):
        r = np.abs(implied_actuator_rates(psi, v / L_stan, 0.0, robot, gait, shape)).max(axis=-1)
        ax[1, 1].plot(x, r, style, label=f"v = {v} m/s")
    ax[1, 1].axhline(robot.u_max, color="r", lw=0.8, label="u_max")
    ax[1, 1].set_ylabel("max |swing actuator rate|, perfect tracker [rad/s]")
    for a in ax.flat:
        for edge in (-0.5, 0.5):
            a.axvline(edge * gait.theta_stride / DEG, color="0.7", lw=0.6)
        a.legend(fontsize=8)
        a.grid(alpha=0.3)
    for a in ax[1]:
        a.set_xlabel("support leg orientation psi_sup^w [deg]")
    fig.suptitle("SS swing-leg references of Eq. (12)-(13), human-inspired sigmoids (interpretation G1)\n"
                 "lift-off at psi_sup^w = -14 deg (support foot in front), touchdown at +14 deg")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    """``python -m eed.gait.reference [--plot PNG] [--report]``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plot", metavar="PNG", help="draw the swing references to this file")
    parser.add_argument("--report", action="store_true", help="print the saturation report as JSON")
    args = parser.parse_args(argv)
    if args.plot:
        plot_swing_reference(args.plot)
    if args.report or not args.plot:
        print(json.dumps(saturation_report(), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
