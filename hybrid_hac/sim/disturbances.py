"""External disturbances on the trunk: the random training protocol and scripted profiles.

Training (paper Section III-C): a persistent force, re-drawn every ``force_period``
(4 s) with magnitude uniform in [0, level * force_max] (50 N), and a velocity /
angular-velocity impulse every ``impulse_period`` (10 s) of magnitude up to
level * 1.5 m/s and 1.5 rad/s. Each robot's schedule starts at a random phase so the
batch is not synchronised. Scripted: piecewise-constant force segments and impulses
as functions of episode time, in the world or trunk frame, and a leash
(:class:`Leash`): a spring-damper from the trunk to an anchor that moves along a path,
the force of a person guiding the robot, which depends on where the robot is.

Forces act at the trunk's centre of mass (MuJoCo ``xfrc_applied``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from hybrid_hac.errors import ConfigError
from hybrid_hac.sim.config import DisturbanceConfig

__all__ = [
    "DisturbanceScript",
    "ForceSegment",
    "Impulse",
    "Leash",
    "LeashLeg",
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
        last_redraw: [N] bool, the persistent force was re-drawn at the last
            :meth:`step`.
    """

    def __init__(self, cfg: DisturbanceConfig, num_envs: int, rng: np.random.Generator):
        self.cfg = cfg
        self.rng = rng
        self.force_world = np.zeros((num_envs, 3))
        self.next_force_time = np.zeros(num_envs)
        self.next_impulse_time = np.zeros(num_envs)
        self.last_redraw = np.zeros(num_envs, bool)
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
        self.last_redraw = redraw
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


def _leg_offset(heading: float, v: float, w: float, s: np.ndarray) -> np.ndarray:
    """``[..., 2]`` displacement after ``s`` [s] at speed ``v`` [m/s] and turn rate ``w``
    [rad/s] from heading ``heading`` [rad] (a line when ``w`` is 0, else an arc)."""
    if abs(w) < 1e-12:
        return v * s[..., None] * np.array([math.cos(heading), math.sin(heading)])
    th = heading + w * s
    return (v / w) * np.stack([np.sin(th) - math.sin(heading), math.cos(heading) - np.cos(th)], -1)


@dataclass(frozen=True)
class LeashLeg:
    """One leg of a leash anchor's path: constant speed and turn rate for a while.

    Attributes:
        duration: [s], > 0.
        speed: the anchor's speed along its heading [m/s], >= 0 (0: it stands).
        turn_rate: rate of change of its heading [rad/s] (positive: to the left);
            with a speed, an arc of radius ``speed / |turn_rate|``.
    """

    duration: float
    speed: float = 0.0
    turn_rate: float = 0.0

    def __post_init__(self) -> None:
        if not (self.duration > 0 and math.isfinite(self.duration)):
            raise ConfigError(f"leash path duration: expected > 0 [s], got {self.duration}")
        if not (self.speed >= 0 and math.isfinite(self.speed)):
            raise ConfigError(f"leash path speed: expected >= 0 [m/s], got {self.speed}")
        if not math.isfinite(self.turn_rate):
            raise ConfigError(
                f"leash path turn_rate: expected a finite number [rad/s], got {self.turn_rate}"
            )


@dataclass(frozen=True)
class Leash:
    """A leash from the trunk to an anchor that moves along a path (a guided walk).

    The anchor starts ``length`` ahead of each robot's start position, along its
    start heading (so the leash is just taut), stands until ``start``, then follows
    ``path`` (legs in the robot's start frame: the first heads forward) and stands at
    the path's end. The leash is horizontal (a hand at trunk height) and can only
    pull: with ``u`` the horizontal unit vector from the trunk to the anchor, ``d`` the
    distance and ``d_dot`` its rate [m/s],

        ``tension = max(stiffness (d - length) + damping d_dot, 0)`` when ``d > length``,
        else 0 (slack); ``force = tension u`` [N], no vertical part.

    Attributes:
        stiffness: [N/m], > 0 (a person's arm and a leash: 100-400).
        damping: [N s/m], >= 0.
        length: the leash's slack length [m], >= 0.
        start: episode time the anchor starts moving [s].
        path: the anchor's legs.
    """

    stiffness: float = 200.0
    damping: float = 20.0
    length: float = 0.5
    start: float = 1.0
    path: tuple[LeashLeg, ...] = ()

    def __post_init__(self) -> None:
        for name, low in (("stiffness", 0.0), ("damping", None), ("length", None)):
            v = getattr(self, name)
            ok = math.isfinite(v) and (v > low if low is not None else v >= 0)
            if not ok:
                want = "> 0" if low is not None else ">= 0"
                raise ConfigError(f"leash {name}: expected a finite value {want}, got {v}")
        if not (self.start >= 0 and math.isfinite(self.start)):
            raise ConfigError(f"leash start: expected >= 0 [s], got {self.start}")

    def anchor_local(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The anchor in each robot's start frame at episode times ``t`` [N].

        Returns:
            ``(position [N, 2] [m], velocity [N, 2] [m/s])`` (x forward at the start).
        """
        t = np.asarray(t, float)
        tau = t - self.start  # time on the path [s]
        pos = np.zeros(t.shape + (2,))
        vel = np.zeros(t.shape + (2,))
        pos[..., 0] = self.length
        p0, heading, t0 = np.array([self.length, 0.0]), 0.0, 0.0
        for leg in self.path:
            v, w = leg.speed, leg.turn_rate
            on = (tau >= t0) & (tau < t0 + leg.duration)
            s = np.clip(tau - t0, 0.0, leg.duration)  # time into the leg [s]
            th = heading + w * s
            pos = np.where(on[..., None], p0 + _leg_offset(heading, v, w, s), pos)
            vel = np.where(on[..., None], v * np.stack([np.cos(th), np.sin(th)], -1), vel)
            # the next leg starts where this one ends
            p0 = p0 + _leg_offset(heading, v, w, np.asarray(leg.duration, float))
            heading, t0 = heading + w * leg.duration, t0 + leg.duration
        after = tau >= t0  # past the path's end: the anchor stands there
        if self.path:
            pos = np.where(after[..., None], p0, pos)
        return pos, vel

    def force(
        self,
        t: np.ndarray,
        trunk_pos_world: np.ndarray,
        trunk_vel_world: np.ndarray,
        start_xy: np.ndarray,
        start_yaw: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The leash's pull on each robot.

        Args:
            t: ``[N]`` episode times [s].
            trunk_pos_world: ``[N, 3]`` [m].
            trunk_vel_world: ``[N, 3]`` [m/s].
            start_xy: ``[N, 2]`` each robot's start position, world [m].
            start_yaw: ``[N]`` its start heading [rad].

        Returns:
            ``(force_world [N, 3] [N], anchor_world [N, 2] [m], distance [N] [m])``
            (distance: trunk to anchor, horizontal).
        """
        p_loc, v_loc = self.anchor_local(t)
        c, s = np.cos(start_yaw), np.sin(start_yaw)
        rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # [N, 2, 2]
        anchor = start_xy + np.einsum("nij,nj->ni", rot, p_loc)
        anchor_vel = np.einsum("nij,nj->ni", rot, v_loc)
        d_vec = anchor - trunk_pos_world[:, :2]
        d = np.linalg.norm(d_vec, axis=1)
        u = d_vec / np.maximum(d, 1e-9)[:, None]
        d_dot = np.einsum("ni,ni->n", anchor_vel - trunk_vel_world[:, :2], u)
        tension = np.where(
            d > self.length,
            np.maximum(self.stiffness * (d - self.length) + self.damping * d_dot, 0.0),
            0.0,
        )
        force = np.zeros((len(d), 3))
        force[:, :2] = tension[:, None] * u
        return force, anchor, d


@dataclass(frozen=True)
class DisturbanceScript:
    """A deterministic disturbance profile for evaluation (same for every robot).

    Attributes:
        segments: sustained forces; overlapping segments add up.
        impulses: velocity impulses.
        leash: a guiding leash (its force depends on the robot's position), or ``None``.
    """

    segments: tuple[ForceSegment, ...] = ()
    impulses: tuple[Impulse, ...] = field(default_factory=tuple)
    leash: Leash | None = None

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
