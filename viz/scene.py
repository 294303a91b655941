"""Draw any MuJoCo model in viser: one frame per body, its geoms as meshes, planes as grids,
heightfields as meshes, a trail of the CoM and markers where the feet touch the ground.

No equation of the paper is implemented here; the CoM drawn is MuJoCo's ``subtree_com`` of the
robot's root body (the paper approximates the CoM by the hip, Table I).

Poses come either from ``qpos`` (this module runs ``mj_fwdPosition`` on its *own* ``MjData``, so
the simulator's data is never shared between threads) or from ready world poses
(``body_xpos``/``body_xquat``, e.g. from the hardware's kinematics). All handle updates of one frame
are sent together inside ``server.atomic()``, under ``self.lock``.

Cost per frame (measured with ``eed bench view --browser``, viz/README.md): one position and one
orientation message per *drawn* body that moved (bodies without a drawn geom get no frame), the
contact points when they change, and the CoM trail at most every ``trail_period`` seconds (the
trail is a point cloud of a few hundred dots: as line segments, its updates took a quarter of the
browser's CPU per rendered frame in software WebGL). A ground plane is drawn
as a band at most ``2 * plane_half_width`` wide across the walking direction (MuJoCo's floor of the
replica is 2 m wide; the planar walker's feet are 6 cm off its centre line): in software WebGL every
floor pixel costs, and the narrow band cut the browser's CPU per rendered frame by ~20 %
(viz/README.md).
"""

from __future__ import annotations

import threading
import time

import mujoco
import numpy as np
import trimesh

from viz.plots import RingBuffer

GROUND_COLOR = (235, 235, 228)
TRAIL_DOT = 0.008
"""Diameter of the CoM trail's dots (m); a dot is added when the CoM moved 2 mm since the last."""


def geom_rgb(model: mujoco.MjModel, g: int) -> tuple[tuple[int, int, int], float]:
    """(RGB 0-255, opacity) of geom ``g``: its material's colour if it has one, else ``geom_rgba``."""
    matid = int(model.geom_matid[g])
    rgba = model.mat_rgba[matid] if matid >= 0 else model.geom_rgba[g]
    rgb = tuple(int(round(255 * float(c))) for c in rgba[:3])
    return rgb, float(rgba[3])


def primitive_mesh(geom_type: int, size: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) and faces (F, 3) of a MuJoCo primitive in its geom frame.

    MuJoCo sizes: sphere (r), capsule (r, half-length of the cylinder part, along z), ellipsoid
    (three radii), cylinder (r, half-length along z), box (three half-sizes)."""
    G = mujoco.mjtGeom
    if geom_type == G.mjGEOM_SPHERE:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    elif geom_type == G.mjGEOM_CAPSULE:
        mesh = trimesh.creation.capsule(height=2 * size[1], radius=size[0], count=[12, 12])
    elif geom_type == G.mjGEOM_ELLIPSOID:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        mesh.apply_scale(size[:3])
    elif geom_type == G.mjGEOM_CYLINDER:
        mesh = trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=20)
    elif geom_type == G.mjGEOM_BOX:
        mesh = trimesh.creation.box(extents=2 * np.asarray(size[:3]))
    else:
        raise ValueError(f"not a primitive geom type: {geom_type}")
    return np.asarray(mesh.vertices, dtype=np.float32), np.asarray(mesh.faces, dtype=np.uint32)


def hfield_mesh(model: mujoco.MjModel, hfield_id: int) -> tuple[np.ndarray, np.ndarray]:
    """Triangle mesh of heightfield ``hfield_id`` in its geom frame.

    MuJoCo's layout: ``nrow x ncol`` elevations in [0, 1], row-major, row r at
    ``y = -size_y + 2 size_y r/(nrow-1)``, column c at ``x = -size_x + 2 size_x c/(ncol-1)``,
    height ``z = elevation * size_z`` (``hfield_size = (size_x, size_y, size_z, base)``)."""
    nrow, ncol = int(model.hfield_nrow[hfield_id]), int(model.hfield_ncol[hfield_id])
    sx, sy, sz, _ = model.hfield_size[hfield_id]
    adr = int(model.hfield_adr[hfield_id])
    z = np.asarray(model.hfield_data[adr: adr + nrow * ncol]).reshape(nrow, ncol) * sz
    y, x = np.meshgrid(np.linspace(-sy, sy, nrow), np.linspace(-sx, sx, ncol), indexing="ij")
    vertices = np.stack((x, y, z), axis=-1).reshape(-1, 3).astype(np.float32)
    r, c = np.meshgrid(np.arange(nrow - 1), np.arange(ncol - 1), indexing="ij")
    a = (r * ncol + c).ravel()
    b, d, e = a + 1, a + ncol, a + ncol + 1
    faces = np.concatenate((np.stack((a, b, e), 1), np.stack((a, e, d), 1))).astype(np.uint32)
    return vertices, faces


def mesh_geom(model: mujoco.MjModel, mesh_id: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of a MuJoCo mesh asset, in its geom frame."""
    va, vn = int(model.mesh_vertadr[mesh_id]), int(model.mesh_vertnum[mesh_id])
    fa, fn = int(model.mesh_faceadr[mesh_id]), int(model.mesh_facenum[mesh_id])
    return (np.asarray(model.mesh_vert[va: va + vn], dtype=np.float32),
            np.asarray(model.mesh_face[fa: fa + fn], dtype=np.uint32))


def robot_root_body(model: mujoco.MjModel) -> int:
    """The first child of the world body that has joints (the robot), else body 1 (or 0)."""
    for b in range(1, model.nbody):
        if model.body_parentid[b] == 0 and model.body_jntnum[b] > 0:
            return b
    return 1 if model.nbody > 1 else 0


class MujocoScene:
    """The viser scene of one ``MjModel``. Build once; call :meth:`show_qpos` or
    :meth:`show_poses` per frame (from one viewer thread; GUI callbacks may call :meth:`clear_trails`).
    """

    def __init__(self, server, model: mujoco.MjModel, *, root: str = "/mj", trail_len: int = 400,
                 footprints: int = 64, visible_groups: tuple[int, ...] = (0, 1, 2),
                 trail_period: float = 0.2, plane_half_width: float = 0.3,
                 clock=time.monotonic) -> None:
        self.server = server
        self.model = model
        self.data = mujoco.MjData(model)
        self.root = root
        self.lock = threading.Lock()
        self.com_body = robot_root_body(model)
        self._visible_groups = visible_groups
        self.body_frames: dict[int, object] = {}
        self.geom_handles: dict[int, object] = {}
        self.trail = RingBuffer(trail_len, 3)
        self.footprints = RingBuffer(footprints, 3)
        self._in_contact: set[int] = set()
        self.trail_period = float(trail_period)
        self.plane_half_width = float(plane_half_width)
        self._clock = clock
        self._trail_sent = -float("inf")   # clock time of the last trail update sent
        self._trail_dirty = False
        self._build()
        self._sent_xpos = self.data.xpos.copy()
        self._sent_xquat = self.data.xquat.copy()
        self._drawn = np.zeros(model.nbody, dtype=bool)
        self._drawn[list(self.body_frames)] = True

    # -- construction --------------------------------------------------------------------------
    def _geom_visible(self, g: int) -> bool:
        return int(self.model.geom_group[g]) in self._visible_groups and geom_rgb(self.model, g)[1] > 0

    def _add_geom(self, g: int, parent: str) -> None:
        m, G = self.model, mujoco.mjtGeom
        gtype = int(m.geom_type[g])
        name = f"{parent}/geom_{g}"
        pos, quat = m.geom_pos[g].copy(), m.geom_quat[g].copy()
        rgb, alpha = geom_rgb(m, g)
        opacity = None if alpha >= 1 else alpha
        if gtype == G.mjGEOM_PLANE:
            size = m.geom_size[g]
            w = 2 * size[0] if size[0] > 0 else 20.0
            h = 2 * min(size[1] if size[1] > 0 else 10.0, self.plane_half_width)
            self.geom_handles[g] = self.server.scene.add_grid(
                name, width=w, height=h, plane="xy", cell_size=0.1, section_size=0.5,
                plane_color=GROUND_COLOR, plane_opacity=0.85, position=pos, wxyz=quat)
            return
        if gtype == G.mjGEOM_HFIELD:
            vertices, faces = hfield_mesh(m, int(m.geom_dataid[g]))
        elif gtype == G.mjGEOM_MESH:
            vertices, faces = mesh_geom(m, int(m.geom_dataid[g]))
        elif gtype in (G.mjGEOM_SPHERE, G.mjGEOM_CAPSULE, G.mjGEOM_ELLIPSOID, G.mjGEOM_CYLINDER,
                       G.mjGEOM_BOX):
            vertices, faces = primitive_mesh(gtype, m.geom_size[g])
        else:
            return  # lines, arrows, SDFs: not drawn
        self.geom_handles[g] = self.server.scene.add_mesh_simple(
            name, vertices, faces, color=rgb, opacity=opacity, position=pos, wxyz=quat,
            flat_shading=gtype in (G.mjGEOM_BOX, G.mjGEOM_HFIELD), cast_shadow=False,
            receive_shadow=False)

    def _build(self) -> None:
        m = self.model
        mujoco.mj_forward(m, self.data)
        scene = self.server.scene
        for b in range(m.nbody):
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}"
            path = f"{self.root}/world" if b == 0 else f"{self.root}/b{b}_{name}"
            geoms = [g for g in range(int(m.body_geomadr[b]), int(m.body_geomadr[b] + m.body_geomnum[b]))
                     if m.body_geomadr[b] >= 0 and self._geom_visible(g)]
            if b > 0 and geoms:  # a body with nothing drawn needs no frame (nor its pose messages)
                self.body_frames[b] = scene.add_frame(
                    path, show_axes=False, position=self.data.xpos[b].copy(),
                    wxyz=self.data.xquat[b].copy())
            for g in geoms:
                self._add_geom(g, path)
        # dots, not line segments: in headless chromium (software WebGL) each update of a
        # line-segments node cost ~10 ms per rendered frame at 5 updates/s, a point cloud's
        # update next to nothing (viz/README.md)
        self.trail_handle = scene.add_point_cloud(
            f"{self.root}/com_trail", points=np.zeros((1, 3), np.float32), colors=(40, 40, 40),
            point_size=TRAIL_DOT, point_shape="circle", precision="float32", visible=False)
        self.contact_handle = scene.add_point_cloud(
            f"{self.root}/contacts", points=np.zeros((1, 3), np.float32), colors=(230, 30, 30),
            point_size=0.035, point_shape="circle", precision="float32", visible=False)
        self.footprint_handle = scene.add_point_cloud(
            f"{self.root}/footprints", points=np.zeros((1, 3), np.float32), colors=(90, 90, 200),
            point_size=0.02, point_shape="circle", precision="float32", visible=False)

    def refresh_terrain(self) -> None:
        """Redraw heightfields after their elevations were changed at run time."""
        with self.lock:
            for g in range(self.model.ngeom):
                if self.model.geom_type[g] == mujoco.mjtGeom.mjGEOM_HFIELD and g in self.geom_handles:
                    self.geom_handles[g].remove()
                    b = int(self.model.geom_bodyid[g])
                    path = self.body_frames[b].name if b > 0 else f"{self.root}/world"
                    self._add_geom(g, path)

    # -- per frame -----------------------------------------------------------------------------
    def ground_contacts(self) -> tuple[np.ndarray, list[int]]:
        """World positions (k, 3) of contacts between a robot geom and a world-body geom, and the
        robot geoms involved (from the last :meth:`show_qpos`)."""
        d, m = self.data, self.model
        points, geoms = [], []
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            b1, b2 = int(m.geom_bodyid[g1]), int(m.geom_bodyid[g2])
            if (b1 == 0) == (b2 == 0) or c.dist > 1e-3:
                continue
            points.append(np.array(c.pos))
            geoms.append(g2 if b1 == 0 else g1)
        return (np.array(points).reshape(-1, 3), geoms)

    def show_qpos(self, qpos: np.ndarray, mocap_pos: np.ndarray | None = None) -> np.ndarray:
        """Pose the model at ``qpos`` (and ``mocap_pos``, if given) by forward kinematics on the
        scene's own MjData and draw it. Returns the CoM drawn."""
        qpos = np.asarray(qpos, dtype=float)
        if qpos.shape != (self.model.nq,):
            raise ValueError(f"qpos must have shape ({self.model.nq},), got {qpos.shape}")
        if mocap_pos is not None and np.shape(mocap_pos) != (self.model.nmocap, 3):
            raise ValueError(f"mocap_pos must have shape ({self.model.nmocap}, 3), "
                             f"got {np.shape(mocap_pos)}")
        with self.lock:
            self.data.qpos[:] = qpos
            if mocap_pos is not None:
                self.data.mocap_pos[:] = mocap_pos
            mujoco.mj_fwdPosition(self.model, self.data)
            contacts, geoms = self.ground_contacts()
            return self._draw(self.data.xpos, self.data.xquat,
                              self.data.subtree_com[self.com_body].copy(), contacts, geoms)

    def show_poses(self, body_xpos: np.ndarray, body_xquat: np.ndarray,
                   com: np.ndarray | None = None) -> np.ndarray:
        """Draw ready world poses (nbody, 3) / (nbody, 4 wxyz); CoM defaults to the root body."""
        if body_xpos.shape != (self.model.nbody, 3) or body_xquat.shape != (self.model.nbody, 4):
            raise ValueError(f"poses must be ({self.model.nbody}, 3) and ({self.model.nbody}, 4), "
                             f"got {body_xpos.shape} and {body_xquat.shape}")
        with self.lock:
            com = body_xpos[self.com_body] if com is None else np.asarray(com, dtype=float)
            return self._draw(body_xpos, body_xquat, com, np.empty((0, 3)), [])

    def _draw(self, xpos, xquat, com, contacts, contact_geoms) -> np.ndarray:
        new_trail = len(self.trail) == 0 or np.linalg.norm(self.trail.last() - com) > 2e-3
        if new_trail:
            self.trail.push(com)
            self._trail_dirty = True
        onsets = set(contact_geoms) - self._in_contact
        for g, p in zip(contact_geoms, contacts):
            if g in onsets:
                self.footprints.push(p)
        self._in_contact = set(contact_geoms)
        # send only the bodies that moved (terrain tiles and a resting robot cost nothing)
        moved = self._drawn & ((np.abs(xpos - self._sent_xpos).max(axis=1) > 1e-6) | (
            np.abs(xquat - self._sent_xquat).max(axis=1) > 1e-7))
        now = self._clock()
        with self.server.atomic():
            for b in np.flatnonzero(moved):
                handle = self.body_frames[b]
                handle.position = xpos[b]
                handle.wxyz = xquat[b]
            self._sent_xpos[moved] = xpos[moved]
            self._sent_xquat[moved] = xquat[moved]
            if self._trail_dirty and now - self._trail_sent >= self.trail_period:
                self._send_trail(now)
            if len(contacts):
                self.contact_handle.points = contacts.astype(np.float32)
            self.contact_handle.visible = bool(len(contacts))
            if onsets and len(self.footprints):
                self.footprint_handle.points = self.footprints.view().astype(np.float32)
                self.footprint_handle.visible = True
        return com

    def _send_trail(self, now: float) -> None:
        self._trail_dirty = False
        if len(self.trail) >= 2:
            self.trail_handle.points = self.trail.view().astype(np.float32)
            self.trail_handle.visible = True
            self._trail_sent = now

    def flush_trail(self) -> None:
        """Send trail points still held back by ``trail_period`` now."""
        with self.lock:
            if self._trail_dirty:
                self._send_trail(self._clock())

    def clear_trails(self) -> None:
        with self.lock:
            self.trail.clear()
            self.footprints.clear()
            self._in_contact = set()
            self._trail_dirty = False
            self.trail_handle.visible = False
            self.footprint_handle.visible = False
