"""Terrain of Sec. V-A3: random ground heights 0-10 mm and 0-15 mm from a seed, true step edges,
heights written at reset without recompiling; no visible penetration (< 1 mm static)."""

import numpy as np
import pytest

from eed.params import RobotParams
from eed.sim.env import WalkerEnv
from eed.sim.terrain import (ROUGH_10MM, ROUGH_15MM, TerrainParams, ball_centre_height, ground_height,
                             sample_heights, terrain_mjcf)

R = RobotParams()


@pytest.fixture(scope="module")
def rough10():
    return WalkerEnv(terrain=ROUGH_10MM)


def _penetration(env) -> float:
    d = env.data
    return max([-d.contact[i].dist for i in range(d.ncon)] + [0.0])


def test_heights_are_uniform_in_range_and_deterministic_for_a_seed():
    h = sample_heights(ROUGH_15MM, 7)
    assert h.shape == (ROUGH_15MM.n_tiles,) == (310,)
    assert h.min() >= 0.0 and h.max() <= 0.015
    assert h.mean() == pytest.approx(0.0075, abs=0.001) and h.max() > 0.014
    assert np.array_equal(h, sample_heights(ROUGH_15MM, 7))
    assert not np.array_equal(h, sample_heights(ROUGH_15MM, 8))
    fixed = TerrainParams(h_max=0.01, seed=5)
    assert np.array_equal(sample_heights(fixed, 1), sample_heights(fixed, 2))
    assert sample_heights(TerrainParams(), 3).size == 0


def _tiles(env):
    """(x centre, top height, half length) of the tile bodies as MuJoCo has them now."""
    m, d = env.model, env.data
    ids = [m.geom(f"tile_{j}").id for j in range(env.terrain.n_window)]
    mocap = env.window.mocap
    return d.mocap_pos[mocap, 0], d.mocap_pos[mocap, 2] + m.geom_size[ids, 2], m.geom_size[ids, 0]


def test_tiles_have_true_edges_and_reset_rewrites_them_without_recompiling(rough10):
    model = rough10.model
    rough10.reset(1)
    h1 = rough10.terrain_heights()
    x, top, half = _tiles(rough10)
    assert np.allclose(np.diff(x), ROUGH_10MM.tile_length)                       # abutting boxes
    assert np.allclose(half, 0.5 * ROUGH_10MM.tile_length)
    k = np.round((x - ROUGH_10MM.x_start) / ROUGH_10MM.tile_length - 0.5).astype(int)
    assert np.allclose(top, h1[k])
    lo, hi = rough10.window.covered()
    assert lo <= -0.8 + 1e-9 and hi >= 1.1 - 1e-9        # covers both feet and the torso around x = 0
    rough10.reset(2)
    assert rough10.model is model
    h2 = rough10.terrain_heights()
    assert not np.allclose(h1, h2)
    x, top, _ = _tiles(rough10)
    assert np.allclose(top, h2[k])
    assert 'mocap="true"' in terrain_mjcf(ROUGH_10MM) and 'type="plane"' in terrain_mjcf(TerrainParams())


def test_the_window_follows_the_robot_and_shows_the_course_heights(rough10):
    """Move the standing robot 12 m forward: the window moves with it and the feet stand on the
    course's tiles there."""
    rough10.reset(0)
    h = rough10.terrain_heights()
    rough10.data.qpos[0] += 12.0
    rough10.data.qpos[1] += 0.011
    f = rough10.observe()
    lo, hi = rough10.window.covered()
    assert lo <= 12.0 - 0.8 + 1e-9 and hi >= 12.0 + 1.1 - 1e-9
    x, top, _ = _tiles(rough10)
    k = np.round((x - ROUGH_10MM.x_start) / ROUGH_10MM.tile_length - 0.5).astype(int)
    assert np.allclose(top, h[k])
    for _ in range(30):
        f = rough10.step(np.zeros(4))
    for leg in range(2):
        fx, fz = f.extras["foot_pos"][leg]
        assert fz == pytest.approx(ball_centre_height(ROUGH_10MM, h, fx, 0.02)[0], abs=1e-3)
    assert f.F_foot.sum() > 100.0


def test_ground_height_under_a_ball_foot_is_the_highest_overlapped_tile():
    t = TerrainParams(h_max=0.01, x_start=0.0, x_end=0.5, tile_length=0.1)
    h = np.array([0.001, 0.009, 0.002, 0.004, 0.003])
    assert ground_height(t, h, 0.05).tolist() == [0.001]
    assert ground_height(t, h, 0.09, 0.02).tolist() == [0.009]       # overlaps the edge at 0.1
    assert ground_height(t, h, -1.0, 0.02).tolist() == [0.0]         # before the tiles
    assert ground_height(t, h, [0.25, 0.45], 0.0).tolist() == [0.002, 0.003]
    # a ball of radius 0.02 over tile 0 at x = 0.085 rests on tile 1's top edge (dx = 0.015)
    assert ball_centre_height(t, h, 0.085, 0.02)[0] == pytest.approx(0.009 + np.sqrt(0.02**2 - 0.015**2))
    assert ball_centre_height(t, h, 0.05, 0.02)[0] == pytest.approx(0.021)          # on tile 0
    assert ball_centre_height(t, h, 0.215, 0.02)[0] == pytest.approx(0.009 + np.sqrt(0.02**2 - 0.015**2))
    assert ball_centre_height(t, h, 0.25, 0.02)[0] == pytest.approx(0.022)          # on tile 2


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_standing_on_10mm_terrain_no_static_penetration_and_weight_carried(rough10, seed):
    f = rough10.reset(seed)
    for _ in range(40):
        f = rough10.step(np.zeros(4))
    assert _penetration(rough10) < 1e-3
    Fz = -rough10.data.sensordata[rough10.ix.foot_sensor][:, 2]
    assert Fz.sum() == pytest.approx(R.m * R.g, rel=0.02)
    # each foot rests on the tile(s) under it
    h = rough10.terrain_heights()
    for leg in range(2):
        x, z = f.extras["foot_pos"][leg]
        assert z == pytest.approx(ball_centre_height(ROUGH_10MM, h, x, 0.02)[0], abs=1e-3)
    assert abs(f.theta_T) < np.radians(3.0)


def test_standing_on_15mm_terrain_no_static_penetration():
    env = WalkerEnv(terrain=ROUGH_15MM)
    env.reset(4)
    for _ in range(40):
        env.step(np.zeros(4))
    assert _penetration(env) < 1e-3
    assert env.frame.F_foot.min() > 20.0


def test_the_walker_is_not_told_the_heights(rough10):
    """The frame's sensor fields are the same set as on flat ground; heights are only in the env."""
    f = rough10.reset(0)
    names = set(vars(f)) - {"extras"}
    assert names == {"t", "theta_act", "theta_spr", "theta_act_dot", "theta_spr_dot", "theta_T",
                     "theta_T_dot", "F_foot"}
    assert not any("height" in k or "terrain" in k for k in f.extras)


def test_set_terrain_heights_validates_and_a_full_height_tile_carries_the_foot(rough10):
    with pytest.raises(ValueError):
        rough10.set_terrain_heights(np.zeros(3))
    with pytest.raises(ValueError):
        rough10.set_terrain_heights(np.full(ROUGH_10MM.n_tiles, 0.011))
    rough10.reset(0)
    h = np.zeros(ROUGH_10MM.n_tiles)
    h[8] = 0.010                                           # the tile under the left (rear) foot
    rough10.set_terrain_heights(h)
    assert np.allclose(rough10.terrain_heights(), h)
    rough10.data.qpos[1] += 0.012
    f = rough10.observe()
    for _ in range(20):
        f = rough10.step(np.zeros(4))
    x, z = f.extras["foot_pos"][0]
    assert -0.2 < x < -0.1
    assert z - rough10.replica.foot_radius == pytest.approx(0.010, abs=1e-3)
