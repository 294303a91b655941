"""The gait in 3D, on the walker: the support leg coloured by the gait phase (DS / SS, Sec. IV-C1),
the swing foot's reference point in SS (Eq. 12-13), and the H-step path the pMPC planned (Eq. 1-2:
the moment-matched rollout's predicted state means), as hip and swing-foot points that fade with
their predicted standard deviation.

Geometry (Appendix A, Table I): a leg of inner angle phi has length ``L = l_leg cos phi`` (Eq. 36)
and world orientation ``psi^w = psi + theta_T`` (Eq. 33); the hip is at ``foot + L (sin psi^w,
cos psi^w)`` in the sagittal (x, z) plane (:func:`eed.kinematics.hip_relative_to_foot`). A planned
state ``[phi_swg, psi_swg, phi_sup, psi_sup, theta_T, ...]`` (the first five entries of every state
formulation, Eq. 16 / 31 / 32) thus gives, from the support foot where it stands now,

* the hip:        ``P = foot_sup + L(phi_sup) u(psi_sup + theta_T)``,
* the swing foot: ``P - L(phi_swg) u(psi_swg + theta_T)``,  with ``u(a) = (sin a, cos a)``,

and the SS reference ``(phi*, psi*^w)`` puts the swing foot at ``P - L(phi*) u(psi*^w)``.

Standard deviations are first-order (linearised) from the plan's variances, which are the
covariances' diagonals only (the record keeps no cross terms): for ``L(phi) u(a)``,
``sd^2 = (l_leg sin phi)^2 var_phi + L^2 var_a`` with ``var_a = var_psi + var_theta_T``.
"""

from __future__ import annotations

import numpy as np

from eed import kinematics
from eed.observation import LEG_NAMES
from eed.params import RobotParams

_R = RobotParams()
PLAN_ENTRIES = ("phi_swg", "psi_swg", "phi_sup", "psi_sup", "theta_T")
"""The planned state's entries the path needs: the first five of every formulation (Eq. 17)."""
PHASE_COLORS = {"DS": (31, 119, 180), "SS": (230, 120, 20)}
"""The support leg's colour in each phase."""
PLAN_COLOR = np.array([31, 119, 180], dtype=float)
"""The plan's points (the control panel's "plan" colour)."""
REFERENCE_COLOR = (214, 39, 40)
SD_FADED = 0.05
"""m: a planned point whose predicted sd reaches this is drawn fully faded (near white)."""


def leg_offset(phi, a, var_phi=0.0, var_a=0.0, l_leg: float = _R.l_leg):
    """``L(phi) u(a)`` (hip minus foot, (..., 2) in x, z; Eq. 33, 36) and its linearised sd."""
    L = kinematics.leg_length(phi, l_leg)
    offset = kinematics.hip_relative_to_foot(L, a)
    sd = np.sqrt((l_leg * np.sin(phi)) ** 2 * var_phi + L ** 2 * var_a)
    return offset, sd


def plan_path(means: np.ndarray, variances: np.ndarray, foot_sup_xz, l_leg: float = _R.l_leg):
    """Hip and swing-foot points ``(K, 2)`` (x, z) of the planned states ``means`` (K, D) from the
    support foot at ``foot_sup_xz``, and their sds ``(K,)`` (module doc). Rows with a NaN are left
    out."""
    means, variances = np.asarray(means, float), np.asarray(variances, float)
    ok = np.isfinite(means[:, :5]).all(axis=1) & np.isfinite(variances[:, :5]).all(axis=1)
    m, v = means[ok, :5].T, np.maximum(variances[ok, :5], 0.0).T
    phi_swg, psi_swg, phi_sup, psi_sup, theta_T = m
    hip_off, hip_sd = leg_offset(phi_sup, psi_sup + theta_T, v[2], v[3] + v[4], l_leg)
    swg_off, swg_sd = leg_offset(phi_swg, psi_swg + theta_T, v[0], v[1] + v[4], l_leg)
    hip = np.asarray(foot_sup_xz, float) + hip_off
    return hip, hip - swg_off, hip_sd, np.sqrt(hip_sd ** 2 + swg_sd ** 2)


def swing_target(hip_xz, swing_ref, l_leg: float = _R.l_leg) -> np.ndarray:
    """The swing foot (x, z) at the reference ``(phi*, psi*^w)`` (Eq. 12-13) below the hip."""
    return np.asarray(hip_xz, float) - leg_offset(swing_ref[0], swing_ref[1], l_leg=l_leg)[0]


def faded(sd: np.ndarray, color=PLAN_COLOR, full: float = SD_FADED) -> np.ndarray:
    """``(K, 3)`` uint8 colours: ``color`` blended towards white as ``sd`` grows to ``full``."""
    w = np.clip(np.asarray(sd, float) / full, 0.0, 0.85)[:, None]
    return np.round(color * (1 - w) + 255.0 * w).astype(np.uint8)


def leg_geoms(model, leg: int) -> list[int]:
    """Geoms of the bodies of leg ``leg`` (0 left, 1 right): bodies named ``*_<leg name>``."""
    import mujoco

    suffix = f"_{LEG_NAMES[leg]}"
    bodies = {b for b in range(model.nbody)
              if (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or "").endswith(suffix)}
    return [g for g in range(model.ngeom) if int(model.geom_bodyid[g]) in bodies]


class GaitOverlay:
    """The gait drawn on a :class:`viz.scene.MujocoScene` of a model with sites ``hip`` and
    ``foot_left`` / ``foot_right`` (the replica); :attr:`available` is False for other models."""

    def __init__(self, scene, robot: RobotParams = _R) -> None:
        import mujoco

        self.scene, self.l_leg = scene, robot.l_leg
        model = scene.model
        site = {n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, n)
                for n in ("hip", *(f"foot_{leg}" for leg in LEG_NAMES))}
        self.available = min(site.values()) >= 0
        self.sites = site
        self.legs = [[g for g in leg_geoms(model, leg) if g in scene.geom_handles] for leg in (0, 1)]
        self._base = {g: scene.geom_handles[g].color for leg in self.legs for g in leg}
        self._coloured: tuple | None = None
        self.plans_drawn = 0
        root, sc = scene.root, scene.server.scene
        self.plan_handle = sc.add_point_cloud(
            f"{root}/plan", points=np.zeros((1, 3), np.float32), colors=(31, 119, 180),
            point_size=0.03, point_shape="circle", precision="float32", visible=False)
        self.reference_handle = sc.add_icosphere(
            f"{root}/swing_reference", radius=0.022, color=REFERENCE_COLOR, subdivisions=1,
            cast_shadow=False, receive_shadow=False, visible=False)

    def xz(self, name: str) -> np.ndarray:
        return self.scene.data.site_xpos[self.sites[name]][[0, 2]].copy()

    def y(self, name: str) -> float:
        return float(self.scene.data.site_xpos[self.sites[name]][1])

    def show(self, frame) -> None:
        """Colour, reference and plan of ``frame`` (after the scene drew its qpos; call inside
        ``server.atomic()``)."""
        if not self.available or frame.support is None:
            return
        self._colour(frame.support, frame.phase)
        sup, swg = (f"foot_{LEG_NAMES[k]}" for k in (frame.support, 1 - frame.support))
        hip = self.xz("hip")
        ref = frame.swing_ref if frame.phase == "SS" else None
        if ref is not None and np.isfinite(ref).all():
            x, z = swing_target(hip, ref, self.l_leg)
            self.reference_handle.position = (x, self.y(swg), z)
            self.reference_handle.visible = True
        elif self.reference_handle.visible:
            self.reference_handle.visible = False
        if frame.plan_means is not None and frame.plan_vars is not None:
            p_hip, p_foot, sd_hip, sd_foot = plan_path(frame.plan_means, frame.plan_vars,
                                                       self.xz(sup), self.l_leg)
            if len(p_hip):
                pts = np.concatenate([np.insert(p_hip, 1, self.y("hip"), axis=1),
                                      np.insert(p_foot, 1, self.y(swg), axis=1)])
                self.plan_handle.points = pts.astype(np.float32)
                self.plan_handle.colors = faded(np.concatenate([sd_hip, sd_foot]))
                self.plan_handle.visible = True
                self.plans_drawn += 1
        elif self.plan_handle.visible:  # this step's control did not come from a plan
            self.plan_handle.visible = False

    def _colour(self, support: int, phase: str) -> None:
        if self._coloured == (support, phase):
            return
        self._coloured = (support, phase)
        for leg, geoms in enumerate(self.legs):
            for g in geoms:
                self.scene.geom_handles[g].color = (PHASE_COLORS[phase] if leg == support
                                                    else self._base[g])

    def clear(self) -> None:
        self.plan_handle.visible = False
        self.reference_handle.visible = False
