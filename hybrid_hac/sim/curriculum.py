"""Curricula: grid-adaptive velocity commands and per-robot terrain levels.

Velocity (after Margolis et al., "Rapid locomotion via reinforcement learning"): the
(vx, wz) command space is a grid of bins; commands are drawn uniformly from enabled
bins, and when an episode tracked its bin's command well (normalized tracking
rewards above the thresholds) the bin's neighbours are enabled. vy is drawn
uniformly in a range that grows with the largest enabled |vx|.

Terrain (grid-based adaptive): each robot has a cell (terrain type, level). At the
end of an episode a robot that walked farther than ``promote_distance`` moves one
level up; one that covered less than ``demote_fraction`` of its commanded distance
moves one level down; a robot promoted past the top level is sent to a random level
(so the hardest cells stay populated without saturating), as in legged_gym.
"""

from __future__ import annotations

import numpy as np

from hybrid_hac.sim.config import CommandConfig, TerrainConfig

__all__ = ["TerrainCurriculum", "VelocityCurriculum"]


class VelocityCurriculum:
    """Grid over (vx, wz); ``enabled`` bins are sampled uniformly."""

    def __init__(self, cfg: CommandConfig, rng: np.random.Generator):
        self.cfg = cfg
        self.rng = rng
        self.vx_edges = np.linspace(cfg.vx_range[0], cfg.vx_range[1], cfg.num_bins_vx + 1)
        self.wz_edges = np.linspace(cfg.wz_range[0], cfg.wz_range[1], cfg.num_bins_wz + 1)
        vx_c = 0.5 * (self.vx_edges[1:] + self.vx_edges[:-1])
        wz_c = 0.5 * (self.wz_edges[1:] + self.wz_edges[:-1])
        if cfg.curriculum:
            self.enabled = (np.abs(vx_c)[:, None] <= cfg.initial_vx + 1e-9) & (
                np.abs(wz_c)[None, :] <= cfg.initial_wz + 1e-9
            )
        else:
            self.enabled = np.ones((cfg.num_bins_vx, cfg.num_bins_wz), bool)
        self._vx_c = vx_c

    def sample(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Draw ``n`` commands: ``(commands [n, 3], bin index [n, 2])``."""
        cfg = self.cfg
        if cfg.fixed is not None:
            return np.tile(np.asarray(cfg.fixed, float), (n, 1)), np.full((n, 2), -1)
        cells = np.argwhere(self.enabled)
        pick = cells[self.rng.integers(0, len(cells), n)]
        vx = self.rng.uniform(self.vx_edges[pick[:, 0]], self.vx_edges[pick[:, 0] + 1])
        wz = self.rng.uniform(self.wz_edges[pick[:, 1]], self.wz_edges[pick[:, 1] + 1])
        vx_max = np.max(np.abs(self._vx_c[self.enabled.any(axis=1)])) + 0.5 * (
            self.vx_edges[1] - self.vx_edges[0]
        )
        frac = min(1.0, vx_max / max(abs(cfg.vx_range[0]), abs(cfg.vx_range[1])))
        vy = self.rng.uniform(cfg.vy_range[0] * frac, cfg.vy_range[1] * frac, n)
        cmd = np.stack([vx, vy, wz], axis=-1)
        zero = self.rng.random(n) < cfg.zero_command_prob
        cmd[zero] = 0.0
        pick[zero] = -1
        return cmd, pick

    def update(self, bins: np.ndarray, lin_score: np.ndarray, ang_score: np.ndarray) -> None:
        """Enable neighbours of bins whose episodes tracked well.

        Args:
            bins: [n, 2] bin indices of finished episodes (-1 = not from the grid).
            lin_score, ang_score: [n] mean tracking rewards normalized to [0, 1].
        """
        if not self.cfg.curriculum:
            return
        good = (
            (bins[:, 0] >= 0)
            & (lin_score > self.cfg.promote_lin)
            & (ang_score > self.cfg.promote_ang)
        )
        nx, nz = self.enabled.shape
        for i, j in bins[good]:
            self.enabled[max(i - 1, 0) : min(i + 2, nx), max(j - 1, 0) : min(j + 2, nz)] = True

    @property
    def coverage(self) -> float:
        """Fraction of bins enabled."""
        return float(self.enabled.mean())

    @property
    def max_vx(self) -> float:
        """Largest |vx| bin edge enabled [m/s]."""
        lo, hi = self.vx_reach
        return max(abs(lo), abs(hi))

    @property
    def vx_reach(self) -> tuple[float, float]:
        """(most negative, most positive) vx bin edge enabled [m/s]: the backward and
        forward speeds the curriculum has opened so far."""
        rows = np.where(self.enabled.any(axis=1))[0]
        return float(self.vx_edges[rows[0]]), float(self.vx_edges[rows[-1] + 1])

    def state_dict(self) -> dict:
        return {"enabled": self.enabled.copy()}

    def load_state_dict(self, s: dict) -> None:
        self.enabled[:] = s["enabled"]


class TerrainCurriculum:
    """Per-robot (type, level) cells with promotion and demotion."""

    def __init__(self, cfg: TerrainConfig, num_envs: int, rng: np.random.Generator):
        self.cfg = cfg
        self.rng = rng
        p = np.asarray(cfg.proportions, float)
        self.type_prob = p / p.sum()
        # Robots are assigned to types in proportion, deterministically by index.
        cum = np.cumsum(self.type_prob)
        frac = (np.arange(num_envs) + 0.5) / num_envs
        self.types = np.searchsorted(cum, frac).clip(0, len(cfg.types) - 1)
        if cfg.level is not None:
            self.levels = np.full(num_envs, cfg.level)
        else:
            self.levels = rng.integers(0, cfg.initial_max_level + 1, num_envs)

    def update(self, ids: np.ndarray, distance: np.ndarray, commanded_distance: np.ndarray) -> None:
        """Move robots ``ids`` after their episodes (distances in [m])."""
        if not self.cfg.curriculum or self.cfg.level is not None:
            return
        up = distance > self.cfg.promote_distance
        down = (distance < self.cfg.demote_fraction * commanded_distance) & ~up
        lv = self.levels[ids] + up.astype(int) - down.astype(int)
        top = lv >= self.cfg.num_levels
        lv[top] = self.rng.integers(0, self.cfg.num_levels, int(top.sum()))
        self.levels[ids] = np.clip(lv, 0, self.cfg.num_levels - 1)

    @property
    def mean_level(self) -> float:
        """Mean level over robots."""
        return float(self.levels.mean())

    def state_dict(self) -> dict:
        return {"types": self.types.copy(), "levels": self.levels.copy()}

    def load_state_dict(self, s: dict) -> None:
        self.types[:] = s["types"]
        self.levels[:] = s["levels"]
