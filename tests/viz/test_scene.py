"""The MuJoCo -> viser scene: meshes of every geom type, body poses, CoM trail, foot contacts."""

import mujoco
import numpy as np
import pytest
import viser

from viz.scene import MujocoScene, hfield_mesh, primitive_mesh, robot_root_body
from viz.toy import ToyWalker, toy_model

# Every drawable geom type, a heightfield and a free body, in one model.
ALL_GEOMS_XML = """
<mujoco>
  <asset>
    <hfield name="terrain" nrow="3" ncol="4" size="1.0 0.5 0.2 0.05"/>
    <mesh name="tet" vertex="0 0 0  0.1 0 0  0 0.1 0  0 0 0.1"/>
  </asset>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.1"/>
    <geom name="ground" type="hfield" hfield="terrain" pos="3 0 0"/>
    <geom name="hidden" type="sphere" size="0.1" group="4"/>
    <body name="thing" pos="0 0 1">
      <freejoint/>
      <geom type="sphere" size="0.05" pos="0.2 0 0"/>
      <geom type="capsule" size="0.02 0.1"/>
      <geom type="ellipsoid" size="0.1 0.05 0.02"/>
      <geom type="cylinder" size="0.03 0.07"/>
      <geom type="box" size="0.1 0.2 0.3"/>
      <geom type="mesh" mesh="tet"/>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def server():
    s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield s
    s.stop()


def extent(vertices):
    return vertices.max(axis=0) - vertices.min(axis=0)


def test_primitive_meshes_have_mujoco_sizes():
    G = mujoco.mjtGeom
    np.testing.assert_allclose(extent(primitive_mesh(G.mjGEOM_BOX, np.array([0.1, 0.2, 0.3]))[0]),
                               [0.2, 0.4, 0.6], atol=1e-6)
    v, _ = primitive_mesh(G.mjGEOM_SPHERE, np.array([0.05, 0, 0]))
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 0.05, atol=1e-6)
    # capsule: radius 0.02, half-length 0.1 -> z from -0.12 to 0.12
    np.testing.assert_allclose(extent(primitive_mesh(G.mjGEOM_CAPSULE, np.array([0.02, 0.1, 0]))[0]),
                               [0.04, 0.04, 0.24], atol=2e-3)
    np.testing.assert_allclose(extent(primitive_mesh(G.mjGEOM_CYLINDER, np.array([0.03, 0.07, 0]))[0]),
                               [0.06, 0.06, 0.14], atol=2e-3)
    np.testing.assert_allclose(extent(primitive_mesh(G.mjGEOM_ELLIPSOID, np.array([0.1, 0.05, 0.02]))[0]),
                               [0.2, 0.1, 0.04], atol=1e-6)
    with pytest.raises(ValueError):
        primitive_mesh(G.mjGEOM_PLANE, np.zeros(3))


def test_hfield_mesh_follows_mujoco_layout():
    model = mujoco.MjModel.from_xml_string(ALL_GEOMS_XML)
    elevation = np.arange(12, dtype=float).reshape(3, 4) / 11.0  # rows along y, columns along x
    model.hfield_data[:] = elevation.ravel()
    v, f = hfield_mesh(model, 0)
    assert v.shape == (12, 3) and f.shape == (2 * 2 * 3, 3) and f.max() == 11
    np.testing.assert_allclose(v[0], [-1.0, -0.5, 0.0], atol=1e-6)      # row 0, column 0
    np.testing.assert_allclose(v[3], [1.0, -0.5, 0.2 * 3 / 11], atol=1e-6)  # row 0, last column
    np.testing.assert_allclose(v[11], [1.0, 0.5, 0.2], atol=1e-6)        # last row, last column


def test_scene_builds_every_visible_geom(server):
    model = mujoco.MjModel.from_xml_string(ALL_GEOMS_XML)
    scene = MujocoScene(server, model, root="/all")
    hidden = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "hidden")
    assert set(scene.geom_handles) == set(range(model.ngeom)) - {hidden}
    assert list(scene.body_frames) == [1]
    assert robot_root_body(model) == 1


def test_show_qpos_puts_bodies_where_mujoco_does(server):
    walker = ToyWalker()
    scene = MujocoScene(server, walker.model, root="/toy")
    for _ in range(30):
        walker.step()
    qpos = walker.data.qpos.copy()
    ref = mujoco.MjData(walker.model)           # independent forward kinematics
    ref.qpos[:] = qpos
    mujoco.mj_kinematics(walker.model, ref)
    mujoco.mj_comPos(walker.model, ref)
    com = scene.show_qpos(qpos)
    for b, handle in scene.body_frames.items():
        np.testing.assert_allclose(handle.position, ref.xpos[b], atol=1e-6)
        np.testing.assert_allclose(handle.wxyz, ref.xquat[b], atol=1e-6)
    np.testing.assert_allclose(com, ref.subtree_com[1], atol=1e-9)
    with pytest.raises(ValueError):
        scene.show_qpos(qpos[:-1])


def test_trail_and_footprints(server):
    model = toy_model()
    scene = MujocoScene(server, model, root="/trail")
    walker = ToyWalker(model, shuffle=False)
    for _ in range(8):                           # settle onto the floor
        walker.step()
    scene.show_qpos(walker.data.qpos)           # standing: both feet on the floor
    contacts, geoms = scene.ground_contacts()
    feet = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in ("foot_L", "foot_R")}
    assert set(geoms) == feet and len(scene.footprints) == 2
    np.testing.assert_allclose(contacts[:, 2], 0.0, atol=2e-3)
    assert len(scene.trail) == 1
    scene.show_qpos(walker.data.qpos)           # same pose: no new trail point, no new footprint
    assert len(scene.trail) == 1 and len(scene.footprints) == 2
    q = walker.data.qpos.copy()
    q[0] += 0.1                                  # slide forward 10 cm
    scene.show_qpos(q)
    assert len(scene.trail) == 2
    dots = scene.trail_handle.points             # a point cloud: cheap to update in the browser
    assert isinstance(scene.trail_handle, viser.PointCloudHandle) and dots.shape == (2, 3)
    np.testing.assert_allclose(dots[1, 0] - dots[0, 0], 0.1, atol=1e-6)
    q[1] += 0.2                                  # lift off: no contact
    scene.show_qpos(q)
    assert scene.ground_contacts()[0].shape == (0, 3) and not scene.contact_handle.visible
    scene.show_qpos(walker.data.qpos)            # land again: two more footprints
    assert len(scene.footprints) == 4
    scene.clear_trails()
    assert len(scene.trail) == 0 and len(scene.footprints) == 0


def test_show_poses_checks_shapes(server):
    model = toy_model()
    scene = MujocoScene(server, model, root="/poses")
    xpos = np.zeros((model.nbody, 3))
    xpos[1] = [0.5, 0.0, 0.4]
    xquat = np.tile([1.0, 0, 0, 0], (model.nbody, 1))
    com = scene.show_poses(xpos, xquat)
    np.testing.assert_allclose(com, [0.5, 0.0, 0.4])
    np.testing.assert_allclose(scene.body_frames[1].position, [0.5, 0.0, 0.4])
    with pytest.raises(ValueError):
        scene.show_poses(xpos[:2], xquat)
