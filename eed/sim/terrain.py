"""Ground for the replica: flat, or random ground heights of 0-10 mm and 0-15 mm (Sec. V-A3, Fig. 9).

Rough ground is a row of thin boxes ("tiles") of length ``tile_length`` whose top faces lie at heights
drawn i.i.d. uniform in ``[0, h_max]``, so the steps between tiles are *true edges* (no ramps, unlike
a heightfield). The course (``x_start`` to ``x_end``, 310 tiles) is shown through a window of
``window_tiles`` boxes on mocap bodies that follows the robot (:class:`TerrainWindow`: from
``window_behind`` behind the hip forward; feet and torso never leave it): MuJoCo then computes
kinematics and collisions for 20 boxes instead of 310, and heights and positions are written into
``mjData.mocap_pos`` at run time, so a reset re-draws the terrain without recompiling. Outside the
window (before ``x_start``, after ``x_end``) a plane 2 mm below zero continues the ground.
(Static world geoms would not do: MuJoCo's midphase keeps their compile-time bounding boxes, so a
moved tile can let a foot sink into it unseen -- a bug an earlier version of this replica had.)
The walker is never told the heights: they appear in no :class:`eed.observation.SensorFrame` field
(the env offers them only to tests and viewers through
:meth:`eed.sim.env.WalkerEnv.terrain_heights`).

# Deviation (R4): the paper gives the height range only; tile length (10 cm, about a third of a step) and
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
    window_tiles: int = param(
        20, "-", "-", "chosen here: 2 m of tiles simulated around the robot (feet stay within 0.4 m of "
        "the hip; 40 tiles cost 23% more per physics step, 12 tiles save 8% more)")
    window_behind: float = param(
        0.8, "-", "m", "chosen here: the window covers at least 0.8 m behind and 1.1 m ahead of the hip")
    seed: int | None = param(
        None, "-", "-", "chosen here: None draws the heights from each reset's seed; an int fixes one terrain")

    def __post_init__(self) -> None:
        if not (math.isfinite(self.h_max) and 0.0 <= self.h_max <= 0.05):
            raise ValueError(f"h_max must lie in [0, 0.05] m, got {self.h_max!r}")
        if not (math.isfinite(self.tile_length) and self.tile_length >= 0.01):
            raise ValueError(f"tile_length must be >= 0.01 m, got {self.tile_length!r}")
        if self.window_tiles < 2 or self.window_behind < 0.6:
            raise ValueError("the terrain window needs >= 2 tiles and >= 0.6 m behind the hip")
        if not self.x_end > self.x_start + self.tile_length:
            raise ValueError("x_end must lie beyond x_start by at least one tile")

    @property
    def flat(self) -> bool:
        return self.h_max == 0.0

    @property
    def n_window(self) -> int:
        """Number of tile bodies in the model."""
        return min(self.window_tiles, self.n_tiles)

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


FLOOR_BELOW = 0.002
"""Depth of the catch-all plane under rough terrain (m): below every tile top, so never touched
where tiles are, and 2 mm below the course outside the tiles."""


def terrain_mjcf(terrain: TerrainParams) -> str:
    """Worldbody elements of the ground (geom class ``ground`` of :func:`eed.sim.robot.replica_mjcf`):
    a plane at z = 0 if flat; else a plane at ``-FLOOR_BELOW`` and ``n_window`` mocap tile bodies
    (placed by :class:`TerrainWindow` at every reset and step)."""
    if terrain.flat:
        return '<geom name="floor" class="ground" type="plane" size="50 1 0.1" pos="20 0 0"/>'
    half_t = 0.5 * TILE_THICKNESS
    rows = [f'<geom name="floor" class="ground" type="plane" size="50 1 0.1" pos="20 0 {-FLOOR_BELOW}"/>']
    for j in range(terrain.n_window):
        shade = 0.62 + 0.08 * (j % 2)
        rows.append(f'<body name="tile_{j}" mocap="true" pos="{terrain.x_start + (j + 0.5) * terrain.tile_length:.6f} 0 {-half_t}">'
                    f'<geom name="tile_{j}" class="ground" type="box" '
                    f'size="{terrain.tile_length / 2:.6f} 0.5 {half_t}" rgba="{shade} {shade} {shade - 0.05} 1"/></body>')
    return "\n    ".join(rows)


class TerrainWindow:
    """Shows course tiles ``k0 .. k0 + n_window - 1`` on the model's tile bodies, with
    ``k0 = floor((hip_x - window_behind - x_start) / tile_length)`` clipped to the course."""

    def __init__(self, model, terrain: TerrainParams):
        self.terrain = terrain
        self.mocap = np.array([model.body_mocapid[model.body(f"tile_{j}").id]
                               for j in range(terrain.n_window)], dtype=int)
        self.k0 = -1

    def first_tile(self, hip_x: float) -> int:
        t = self.terrain
        k0 = int(math.floor((hip_x - t.window_behind - t.x_start) / t.tile_length))
        return min(max(k0, 0), t.n_tiles - t.n_window)

    def place(self, data, heights: np.ndarray, hip_x: float, force: bool = False) -> None:
        """Move the tile bodies so the window covers the hip (no-op if it already does)."""
        if self.mocap.size == 0:
            return
        k0 = self.first_tile(hip_x)
        if k0 == self.k0 and not force:
            return
        t = self.terrain
        k = k0 + np.arange(t.n_window)
        data.mocap_pos[self.mocap, 0] = t.x_start + (k + 0.5) * t.tile_length
        data.mocap_pos[self.mocap, 2] = tile_geom_z(heights[k])
        self.k0 = k0

    def covered(self) -> tuple[float, float]:
        """x range currently covered by tiles."""
        t = self.terrain
        return t.x_start + self.k0 * t.tile_length, t.x_start + (self.k0 + t.n_window) * t.tile_length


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


def ball_centre_height(terrain: TerrainParams, heights: np.ndarray, x, radius: float):
    """Height of the centre of a ball of ``radius`` resting on the ground at horizontal position x:
    ``max`` over tiles of ``h_i + radius`` (x over the tile) or ``h_i + sqrt(radius^2 - dx^2)`` (the
    ball touches the tile's top edge at horizontal distance dx < radius); ground 0 outside the tiles."""
    x = np.atleast_1d(np.asarray(x, dtype=float))
    if terrain.flat:
        return np.full_like(x, radius)
    edges = terrain.tile_edges()
    out = np.full_like(x, radius)
    for k in range(x.size):
        lo = max(int(np.searchsorted(edges, x[k] - radius, side="right")) - 1, 0)
        hi = min(int(np.searchsorted(edges, x[k] + radius, side="left")) - 1, heights.size - 1)
        for i in range(lo, hi + 1):
            a, b = edges[i], edges[i + 1]
            dx = 0.0 if a <= x[k] <= b else min(abs(x[k] - a), abs(x[k] - b))
            if dx < radius:
                out[k] = max(out[k], heights[i] + math.sqrt(radius * radius - dx * dx))
    return out
