"""The MuJoCo replica (eed.sim) as a viewer producer, drawn by the scene."""

import numpy as np
import pytest
import viser

from eed.sim import ROUGH_10MM, WalkerEnv
from viz.replica import ReplicaWalker
from viz.scene import MujocoScene, robot_root_body
from viz.sources import ReplaySource, ReplayWriter


@pytest.fixture(scope="module")
def server():
    s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield s
    s.stop()


def test_standing_replica_frames():
    walker = ReplicaWalker("stand")
    for _ in range(40):                       # 1 s
        walker.step()
    f = walker.frame()
    assert f.trial == 0 and f.phase == "DS" and f.t == pytest.approx(1.0)
    assert f.qpos.shape == (walker.model.nq,)
    # at rest: no CoM kinetic energy; gravitational energy of a ~0.46 m high hip (11.25 kg)
    assert abs(f.energies["E_R"]) < 0.01 and abs(f.energies["E_T_signed"]) < 0.01
    assert 0.44 < f.energies["E_g"] / (11.25 * 9.81) < 0.49
    assert f.E_star == pytest.approx(54.442, abs=1e-3)
    assert abs(f.distance) < 0.01 and np.sum(f.F_foot) == pytest.approx(11.25 * 9.81, rel=0.05)
    walker.set_speed(0.0)
    walker.step()
    assert walker.frame().E_star == pytest.approx(11.25 * 9.81 * 0.5 * np.cos(np.radians(14)))
    with pytest.raises(ValueError):
        ReplicaWalker("dance")


def test_scripted_replica_switches_phases_and_starts_new_trials():
    walker = ReplicaWalker("scripted", max_trial_s=1.0)
    trials, phases = set(), set()
    for _ in range(100):                      # 2.5 s: at least two trials of at most 1 s
        walker.step()
        f = walker.frame()
        trials.add(f.trial)
        phases.add(f.phase)
        assert np.all(np.isfinite(f.E)) and f.t <= 1.0 + 1e-9
    assert phases == {"DS", "SS"}             # the No-pMPC controls lift a leg (DS -> SS)
    assert len(trials) >= 2 and walker.last_termination in ("time", "fall", "back", "target")


def test_scene_draws_the_replica_on_rough_terrain(server, tmp_path):
    env = WalkerEnv(terrain=ROUGH_10MM)
    m = env.model
    scene = MujocoScene(server, m, root="/replica")
    assert m.body(robot_root_body(m)).name == "torso"   # not a mocap terrain tile
    sensor = env.reset(seed=3)
    com = scene.show_qpos(sensor.extras["qpos"], env.data.mocap_pos.copy())
    np.testing.assert_allclose(com[[0, 2]], sensor.extras["hip_pos"], atol=0.03)  # CoM ~ hip
    tiles = np.flatnonzero(m.body_mocapid >= 0)
    for b in tiles[:5]:
        np.testing.assert_allclose(scene.body_frames[b].position, env.data.xpos[b], atol=1e-9)
    with pytest.raises(ValueError):
        scene.show_qpos(sensor.extras["qpos"], np.zeros((2, 3)))


def test_replay_keeps_mocap_positions(tmp_path):
    walker = ReplicaWalker("stand")
    writer = ReplayWriter(tmp_path, model_xml=walker.env.xml)
    for _ in range(3):
        walker.step()
        writer.add(walker.frame())
    writer.end_trial()
    src = ReplaySource(tmp_path)
    f = src.frame_at(2)
    np.testing.assert_allclose(f.qpos, walker.env.data.qpos)
    if walker.model.nmocap:
        np.testing.assert_allclose(f.mocap_pos, walker.env.data.mocap_pos)
    assert src.model_xml_path.read_text() == walker.env.xml
