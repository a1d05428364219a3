"""External disturbances on the trunk: the random training protocol and scripted profiles.

Training (paper Section III-C): a persistent force, re-drawn every ``force_period``
(4 s) with magnitude uniform in [0, level * force_max] (50 N), and a velocity /
angular-velocity impulse every ``impulse_period`` (10 s) of magnitude up to
level * 1.5 m/s and 1.5 rad/s. Each robot's schedule starts at a random phase so the
batch is not synchronised. Scripted: piecewise-constant force segments and impulses
as functions of episode time, in the world or trunk frame.

Forces act at the trunk's centre of mass (MuJoCo ``xfrc_applied``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from hybrid_hac.errors import ConfigError
from hybrid_hac.sim.config import DisturbanceConfig

__all__ = [
    "DisturbanceScript",
    "ForceSegment",
    "Impulse",
    "RandomDisturbances",
    "random_direction",
]


def random_direction(rng: np.random.Generator, n: int, vertical_ratio: float = 1.0) -> np.ndarray:
    """``[n, 3]`` unit vectors: uniform heading, vertical part at most ``vertical_ratio``."""
    yaw = rng.uniform(-np.pi, np.pi, n)
    z = rng.uniform(-vertical_ratio, vertical_ratio, n)
    xy = np.sqrt(np.clip(1 - z**2, 0, None))
    return np.stack([xy * np.cos(yaw), xy * np.sin(yaw), z], axis=-1)


class RandomDisturbances:
    """The random protocol's state for N robots (explicit, resettable, seedable).

    Attributes:
        force_world: [N, 3] current persistent force [N].
        next_force_time: [N] episode time of the next re-draw [s].
        next_impulse_time: [N] episode time of the next impulse [s].
    """

    def __init__(self, cfg: DisturbanceConfig, num_envs: int, rng: np.random.Generator):
        self.cfg = cfg
        self.rng = rng
        self.force_world = np.zeros((num_envs, 3))
        self.next_force_time = np.zeros(num_envs)
        self.next_impulse_time = np.zeros(num_envs)
        self.level = 1.0 if not cfg.curriculum else cfg.initial_level

    def reset(self, ids: np.ndarray) -> None:
        """New episodes for robots ``ids``: no force yet, random phases."""
        n = len(ids)
        self.force_world[ids] = 0.0
        self.next_force_time[ids] = self.rng.uniform(0, self.cfg.force_period, n)
        self.next_impulse_time[ids] = self.rng.uniform(0, self.cfg.impulse_period, n)

    def step(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance to episode times ``t`` [N].

        Returns:
            ``(impulse_mask [N] bool, dv_world [N, 3] [m/s], dw_world [N, 3] [rad/s])``;
            the persistent force is in :attr:`force_world`.
        """
        cfg = self.cfg
        n = len(t)
        redraw = t >= self.next_force_time
        k = int(redraw.sum())
        if k:
            mag = self.rng.uniform(0, self.level * cfg.force_max, k)
            self.force_world[redraw] = (
                random_direction(self.rng, k, cfg.force_vertical_ratio) * mag[:, None]
            )
            self.next_force_time[redraw] += cfg.force_period
        hit = t >= self.next_impulse_time
        dv = np.zeros((n, 3))
        dw = np.zeros((n, 3))
        k = int(hit.sum())
        if k:
            dv[hit] = (
                random_direction(self.rng, k, 0.3)
                * self.rng.uniform(0, self.level * cfg.impulse_lin_max, k)[:, None]
            )
            dw[hit] = (
                random_direction(self.rng, k, 1.0)
                * self.rng.uniform(0, self.level * cfg.impulse_ang_max, k)[:, None]
            )
            self.next_impulse_time[hit] += cfg.impulse_period
        return hit, dv, dw

    def state_dict(self) -> dict:
        return {
            "force_world": self.force_world.copy(),
            "next_force_time": self.next_force_time.copy(),
            "next_impulse_time": self.next_impulse_time.copy(),
            "level": self.level,
        }

    def load_state_dict(self, s: dict) -> None:
        self.force_world[:] = s["force_world"]
        self.next_force_time[:] = s["next_force_time"]
        self.next_impulse_time[:] = s["next_impulse_time"]
        self.level = float(s["level"])


@dataclass(frozen=True)
class ForceSegment:
    """A constant force on the trunk from ``start`` to ``end`` (episode time, s).

    Attributes:
        start, end: [s]; ``end`` may be ``inf``.
        force: (3,) [N].
        frame: ``"world"`` or ``"trunk"``.
    """

    start: float
    end: float
    force: tuple[float, float, float]
    frame: Literal["world", "trunk"] = "world"

    def __post_init__(self) -> None:
        if not self.end > self.start:
            raise ConfigError(f"force segment: end ({self.end}) must be after start ({self.start})")
        if self.frame not in ("world", "trunk"):
            raise ConfigError(
                f"force segment frame: expected 'world' or 'trunk', got {self.frame!r}"
            )


@dataclass(frozen=True)
class Impulse:
    """An instantaneous trunk velocity change at ``time`` (episode time, s).

    Attributes:
        time: [s].
        lin_vel: (3,) velocity change [m/s].
        ang_vel: (3,) angular-velocity change [rad/s].
        frame: ``"world"`` or ``"trunk"``.
    """

    time: float
    lin_vel: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ang_vel: tuple[float, float, float] = (0.0, 0.0, 0.0)
    frame: Literal["world", "trunk"] = "world"


@dataclass(frozen=True)
class DisturbanceScript:
    """A deterministic disturbance profile for evaluation (same for every robot)."""

    segments: tuple[ForceSegment, ...] = ()
    impulses: tuple[Impulse, ...] = field(default_factory=tuple)

    def force_at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Forces at episode times ``t`` [N]: ``(force_world_part [N,3], force_trunk_part [N,3])``.

        Overlapping segments add up.
        """
        fw = np.zeros((len(t), 3))
        ft = np.zeros((len(t), 3))
        for s in self.segments:
            active = (t >= s.start) & (t < s.end)
            (fw if s.frame == "world" else ft)[active] += np.asarray(s.force)
        return fw, ft

    def impulses_between(self, t0: np.ndarray, t1: np.ndarray) -> list[tuple[np.ndarray, Impulse]]:
        """Impulses with ``t0 <= time < t1``, as ``(mask [N], impulse)`` pairs."""
        out = []
        for imp in self.impulses:
            mask = (t0 <= imp.time) & (imp.time < t1)
            if mask.any():
                out.append((mask, imp))
        return out
