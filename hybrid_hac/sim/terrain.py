"""Terrain tiles: height grids per (type, level), and height lookups.

A tile is a square height grid ``heights[row, col]`` [m] with row <-> y and
col <-> x, spanning [-size/2, size/2]^2 around the robot's spawn point at the
origin, with the MuJoCo height-field convention (row 0 is the smallest y). The spawn
area (a 1 m square at the centre) is flat at height 0 for every type.

The generators are pure functions of (config, type, level, rng). A
:class:`TerrainBank` holds ``variants`` tiles for every (type, level) cell; each
robot's height field is a copy of one bank tile, and :meth:`TerrainBank.heights_at`
reads heights of many robots' tiles at once (for the critic's height scan and the
trunk-height reward), from the same grids MuJoCo collides with.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from hybrid_hac.errors import ConfigError
from hybrid_hac.sim.config import TERRAIN_TYPES, TerrainConfig

__all__ = ["HFIELD_Z_RANGE", "TerrainBank", "generate_tile", "tile_shape"]

HFIELD_Z_RANGE: float = 2.0
"""Height fields span [-1, 1] m: MuJoCo data = (h + 1) / 2, elevation 2 m, geom at z = -1."""

_SPAWN_HALF = 0.5  # [m] flat spawn square half-width


def tile_shape(cfg: TerrainConfig) -> int:
    """Grid points per side of a tile."""
    return round(cfg.size / cfg.resolution) + 1


def _grid(cfg: TerrainConfig) -> tuple[np.ndarray, np.ndarray]:
    n = tile_shape(cfg)
    ax = np.linspace(-cfg.size / 2, cfg.size / 2, n)
    x, y = np.meshgrid(ax, ax)  # x varies along columns, y along rows
    return x, y


def _lerp(rng_pair: tuple[float, float], d: float) -> float:
    return rng_pair[0] + (rng_pair[1] - rng_pair[0]) * d


def _pyramid_distance(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Chebyshev distance from the spawn square's edge (0 inside it) [m]."""
    return np.clip(np.maximum(np.abs(x), np.abs(y)) - _SPAWN_HALF, 0.0, None)


def _flat(cfg, d, rng, x, y):
    return np.zeros_like(x)


def _smooth_slope(cfg, d, rng, x, y):
    sign = rng.choice([-1.0, 1.0])
    return sign * cfg.slope_max * d * _pyramid_distance(x, y)


def _rough_slope(cfg, d, rng, x, y):
    h = _smooth_slope(cfg, d, rng, x, y)
    amp = _lerp(cfg.rough_noise, d)
    # Noise on a coarser 0.2 m lattice, interpolated, so the bumps are foot-sized.
    n = x.shape[0]
    coarse = max(2, int(np.ceil(cfg.size / 0.2)) + 1)
    noise_c = rng.uniform(-amp, amp, size=(coarse, coarse))
    idx = np.linspace(0, coarse - 1, n)
    i0 = np.floor(idx).astype(int).clip(0, coarse - 2)
    t = idx - i0
    rows = noise_c[i0] * (1 - t)[:, None] + noise_c[i0 + 1] * t[:, None]
    noise = rows[:, i0] * (1 - t)[None, :] + rows[:, i0 + 1] * t[None, :]
    noise[_pyramid_distance(x, y) == 0] = 0.0
    return h + noise


def _stairs(cfg, d, rng, x, y, up: bool):
    step = _lerp(cfg.step_height, d)
    ring = np.floor(_pyramid_distance(x, y) / cfg.step_width)
    ring = np.where(_pyramid_distance(x, y) > 0, ring + 1, 0)
    return (1.0 if up else -1.0) * step * ring


def _stairs_up(cfg, d, rng, x, y):
    return _stairs(cfg, d, rng, x, y, up=True)


def _stairs_down(cfg, d, rng, x, y):
    return _stairs(cfg, d, rng, x, y, up=False)


def _discrete(cfg, d, rng, x, y):
    h = np.zeros_like(x)
    hmax = _lerp(cfg.obstacle_height, d)
    n_obst = 40
    for _ in range(n_obst):
        w, l = rng.uniform(0.2, 1.0, size=2)
        cx, cy = rng.uniform(-cfg.size / 2, cfg.size / 2, size=2)
        height = rng.uniform(-hmax, hmax)
        mask = (np.abs(x - cx) < w / 2) & (np.abs(y - cy) < l / 2)
        h[mask] = height
    h[_pyramid_distance(x, y) == 0] = 0.0
    return h


_GENERATORS: dict[str, Callable] = {
    "flat": _flat,
    "smooth_slope": _smooth_slope,
    "rough_slope": _rough_slope,
    "stairs_up": _stairs_up,
    "stairs_down": _stairs_down,
    "discrete": _discrete,
}
assert set(_GENERATORS) == set(TERRAIN_TYPES)


def generate_tile(
    cfg: TerrainConfig, terrain_type: str, level: int, rng: np.random.Generator
) -> np.ndarray:
    """One tile's heights ``[n, n]`` [m], clipped to the height field's +-1 m span."""
    if terrain_type not in _GENERATORS:
        raise ConfigError(
            f"terrain type: unknown {terrain_type!r}; expected one of {list(TERRAIN_TYPES)}"
        )
    d = level / max(cfg.num_levels - 1, 1)
    x, y = _grid(cfg)
    h = _GENERATORS[terrain_type](cfg, d, rng, x, y)
    return np.clip(h, -HFIELD_Z_RANGE / 2 + 0.01, HFIELD_Z_RANGE / 2 - 0.01)


class TerrainBank:
    """Pre-generated tiles for every (type, level) cell of the curriculum grid.

    Attributes:
        tiles: ``[num_types, num_levels, variants, n, n]`` heights [m] (float32).
        types: the terrain types, in ``cfg.types`` order.
    """

    def __init__(self, cfg: TerrainConfig, seed: int = 0):
        self.cfg = cfg
        self.types = tuple(cfg.types)
        n = tile_shape(cfg)
        self.n = n
        rng = np.random.default_rng(seed)
        self.tiles = np.zeros((len(self.types), cfg.num_levels, cfg.variants, n, n), np.float32)
        for ti, t in enumerate(self.types):
            for lvl in range(cfg.num_levels):
                for v in range(cfg.variants):
                    self.tiles[ti, lvl, v] = generate_tile(cfg, t, lvl, rng)
        self.half = cfg.size / 2

    def hfield_data(self, type_idx: int, level: int, variant: int) -> np.ndarray:
        """MuJoCo height-field data (flat, row-major, in [0, 1]) of one tile."""
        h = self.tiles[type_idx, level, variant]
        return ((h + HFIELD_Z_RANGE / 2) / HFIELD_Z_RANGE).ravel()

    def heights_at(self, tile_index: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bilinear heights [m] of each robot's tile at points (x, y).

        Args:
            tile_index: ``[N, 3]`` (type index, level, variant) per robot.
            x, y: ``[N, K]`` points in the tile frame [m] (the robot's world frame).

        Returns:
            ``[N, K]`` heights [m]; 0 outside the tile.
        """
        # float32 grid coordinates (cells of 0.1 m on an 8 m tile: exact enough) halve
        # the memory traffic of this per-step lookup.
        inv = np.float32(1.0 / self.cfg.resolution)
        fx = (np.asarray(x, np.float32) + np.float32(self.half)) * inv
        fy = (np.asarray(y, np.float32) + np.float32(self.half)) * inv
        top = np.float32(self.n - 1)
        inside = (fx >= 0) & (fx <= top) & (fy >= 0) & (fy <= top)
        np.clip(fx, 0, np.float32(self.n - 1.0001), out=fx)
        np.clip(fy, 0, np.float32(self.n - 1.0001), out=fy)
        c0 = fx.astype(np.int64)  # fx, fy >= 0: truncation is the floor
        r0 = fy.astype(np.int64)
        tx = fx - c0
        ty = fy - r0
        # One flat index per point into the bank (a single gather per corner instead
        # of five-axis fancy indexing).
        n = self.n
        shape = self.tiles.shape
        tile = (tile_index[:, 0] * shape[1] + tile_index[:, 1]) * shape[2] + tile_index[:, 2]
        i00 = r0 * n + c0  # broadcasts x against y as the arithmetic above does
        i00 += (tile * (n * n))[:, None]
        flat = self.tiles.reshape(-1)
        h00 = flat.take(i00)
        h01 = flat.take(i00 + 1)
        h10 = flat.take(i00 + n)
        h11 = flat.take(i00 + (n + 1))
        h0 = h00 + (h01 - h00) * tx
        h1 = h10 + (h11 - h10) * tx
        h = h0 + (h1 - h0) * ty
        h[~inside] = 0.0
        return h.astype(np.float64)
