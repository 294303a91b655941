"""Ground for the replica: flat, or random ground heights of 0-10 mm and 0-15 mm (Sec. V-A3, Fig. 9).

Rough ground is a row of thin boxes ("tiles") of length ``tile_length`` whose top faces lie at heights
drawn i.i.d. uniform in ``[0, h_max]``, so the steps between tiles are *true edges* (no ramps, unlike
a heightfield). Before the first and after the last tile, long boxes at height 0 continue the ground.
Heights are re-drawn at every reset from a seed and written into ``model.geom_pos`` at run time (the
boxes keep their size, only their z position moves), so no recompilation is needed. The walker is
never told the heights: they appear in no :class:`eed.observation.SensorFrame` field (the env offers
them only to tests and viewers through :meth:`eed.sim.env.WalkerEnv.terrain_heights`).

# Deviation: the paper gives the height range only; tile length (10 cm, about a third of a step) and
# the i.i.d. uniform distribution are choices of this replica.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from eed.params import param

TILE_THICKNESS = 0.1
"""Vertical size of a tile box in metres (only its top face is ever touched)."""


@dataclass(frozen=True)
class TerrainParams:
    """Ground of one environment (Sec. V-A3)."""

    h_max: float = param(0.0, "-", "m", "Sec. V-A3: random heights 0-10 mm and 0-15 mm; 0 = flat plane")
    tile_length: float = param(
        0.10, "-", "m", "chosen here: paper gives none; ~1/3 of a 0.28 m step, so most steps meet an edge")
    x_start: float = param(-1.0, "-", "m", "chosen here: tiles start behind the initial stance")
    x_end: float = param(30.0, "-", "m", "chosen here: beyond the 20 m target distance (Sec. III-D)")
    seed: int | None = param(
        None, "-", "-", "chosen here: None draws the heights from each reset's seed; an int fixes one terrain")

    def __post_init__(self) -> None:
        if not (math.isfinite(self.h_max) and 0.0 <= self.h_max <= 0.05):
            raise ValueError(f"h_max must lie in [0, 0.05] m, got {self.h_max!r}")
        if not (math.isfinite(self.tile_length) and self.tile_length >= 0.01):
            raise ValueError(f"tile_length must be >= 0.01 m, got {self.tile_length!r}")
        if not self.x_end > self.x_start + self.tile_length:
            raise ValueError("x_end must lie beyond x_start by at least one tile")

    @property
    def flat(self) -> bool:
        return self.h_max == 0.0

    @property
    def n_tiles(self) -> int:
        return 0 if self.flat else int(math.ceil((self.x_end - self.x_start) / self.tile_length))

    def tile_edges(self) -> np.ndarray:
        """x of the n_tiles + 1 tile boundaries."""
        return self.x_start + self.tile_length * np.arange(self.n_tiles + 1)


FLAT = TerrainParams()
ROUGH_10MM = TerrainParams(h_max=0.010)
ROUGH_15MM = TerrainParams(h_max=0.015)


def sample_heights(terrain: TerrainParams, seed: int | None) -> np.ndarray:
    """Tile top heights, i.i.d. uniform in ``[0, h_max]``, deterministic for ``terrain.seed`` (if set)
    or else for ``seed``."""
    if terrain.flat:
        return np.zeros(0)
    s = terrain.seed if terrain.seed is not None else seed
    rng = np.random.default_rng(np.random.SeedSequence([0x7e77a1, 0 if s is None else int(s) + 1]))
    return rng.uniform(0.0, terrain.h_max, terrain.n_tiles)


def terrain_mjcf(terrain: TerrainParams) -> str:
    """``<geom>`` elements of the ground (class ``ground`` of :func:`eed.sim.robot.replica_mjcf`)."""
    if terrain.flat:
        return '<geom name="floor" class="ground" type="plane" size="50 1 0.1" pos="20 0 0"/>'
    half_t = 0.5 * TILE_THICKNESS
    edges = terrain.tile_edges()
    rows = []
    pad = 50.0
    rows.append(f'<geom name="ground_before" class="ground" type="box" size="{pad / 2} 0.5 {half_t}" '
                f'pos="{edges[0] - pad / 2:.6f} 0 {-half_t}"/>')
    rows.append(f'<geom name="ground_after" class="ground" type="box" size="{pad / 2} 0.5 {half_t}" '
                f'pos="{edges[-1] + pad / 2:.6f} 0 {-half_t}"/>')
    for i in range(terrain.n_tiles):
        xc = 0.5 * (edges[i] + edges[i + 1])
        shade = 0.62 + 0.08 * (i % 2)
        rows.append(f'<geom name="tile_{i}" class="ground" type="box" '
                    f'size="{terrain.tile_length / 2:.6f} 0.5 {half_t}" pos="{xc:.6f} 0 {-half_t}" '
                    f'rgba="{shade} {shade} {shade - 0.05} 1"/>')
    return "\n    ".join(rows)


def tile_geom_z(heights: np.ndarray) -> np.ndarray:
    """z of each tile box centre so that its top face lies at ``heights``."""
    return np.asarray(heights, dtype=float) - 0.5 * TILE_THICKNESS


def ground_height(terrain: TerrainParams, heights: np.ndarray, x, half_width: float = 0.0):
    """Highest ground top within ``[x - half_width, x + half_width]`` (a foot of radius half_width
    rests on the highest tile it overlaps). Outside the tiles the ground is at 0."""
    x = np.atleast_1d(np.asarray(x, dtype=float))
    if terrain.flat:
        return np.zeros_like(x)
    edges = terrain.tile_edges()
    lo = np.searchsorted(edges, x - half_width, side="right") - 1
    hi = np.searchsorted(edges, x + half_width, side="left") - 1
    out = np.zeros_like(x)
    for k in range(x.size):
        a, b = max(lo[k], 0), min(hi[k], heights.size - 1)
        if a <= b:
            out[k] = max(0.0, float(np.max(heights[a:b + 1])))
    return out
