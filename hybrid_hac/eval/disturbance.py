"""Disturbance schedules of a scenario, per robot, in the env's script interface.

:class:`~hybrid_hac.sim.disturbances.DisturbanceScript` is one profile shared by
every robot. The Table II protocols need one random profile per robot, so
:class:`PerRobotScript` offers the same two methods the environment calls
(``force_at(t)`` and ``impulses_between(t0, t1)``, see
``LocomotionEnv._apply_disturbances``) and returns per-robot values: forces
``[N, 3]`` drawn per robot, and one ``(mask, Impulse)`` pair per robot and event
(the mask selects that robot alone). No change to the environment is needed.
"""

from __future__ import annotations

import numpy as np

from hybrid_hac import seeding
from hybrid_hac.eval.scenario import RandomProtocol, Scenario
from hybrid_hac.sim.disturbances import (
    DisturbanceScript,
    ForceSegment,
    Impulse,
    Leash,
    random_direction,
)

__all__ = ["PerRobotScript", "build_script", "scripted_part"]


def scripted_part(s: Scenario) -> DisturbanceScript:
    """The scenario's scripted segments and impulses as a shared script."""
    d = s.disturbances
    return DisturbanceScript(
        segments=tuple(ForceSegment(g.start, g.end, tuple(g.force), g.frame) for g in d.segments),
        impulses=tuple(
            Impulse(i.time, tuple(i.lin_vel), tuple(i.ang_vel), i.frame) for i in d.impulses
        ),
        leash=d.leash,
    )


class PerRobotScript:
    """A shared scripted profile plus per-robot random events at fixed times.

    Args:
        shared: the scripted part (same for every robot).
        protocol: the random protocol.
        num_envs: N.
        episode_length: events are drawn up to this time [s].
        rng: source of the draws.

    Attributes:
        event_times: ``[K]`` episode times of the random events [s].
        forces_world: ``[N, K, 3]`` force held from event k to event k+1 [N]
            (zeros for ``kind="impulse"``).
        impulse_lin_world: ``[N, K, 3]`` velocity impulses [m/s] (zeros for ``"force"``).
        impulse_ang_world: ``[N, K, 3]`` angular-velocity impulses, world frame [rad/s].
    """

    def __init__(
        self,
        shared: DisturbanceScript,
        protocol: RandomProtocol,
        num_envs: int,
        episode_length: float,
        rng: np.random.Generator,
    ):
        self.shared = shared
        self.protocol = p = protocol
        n = num_envs
        times = np.arange(p.start, episode_length, p.period) if p.start < episode_length else []
        self.event_times = np.asarray(times, dtype=float)
        k = len(self.event_times)
        self.forces_world = np.zeros((n, k, 3))
        self.impulse_lin_world = np.zeros((n, k, 3))
        self.impulse_ang_world = np.zeros((n, k, 3))
        if k == 0:
            return
        if p.kind == "force":
            mag = rng.uniform(0.0, p.force_max, (n, k))
            dirs = random_direction(rng, n * k, p.force_vertical_ratio).reshape(n, k, 3)
            self.forces_world = dirs * mag[..., None]
        else:
            lin = rng.uniform(0.0, p.impulse_lin_max, (n, k))
            ang = rng.uniform(0.0, p.impulse_ang_max, (n, k))
            self.impulse_lin_world = (
                random_direction(rng, n * k, 0.3).reshape(n, k, 3) * lin[..., None]
            )
            self.impulse_ang_world = (
                random_direction(rng, n * k, 1.0).reshape(n, k, 3) * ang[..., None]
            )

    @property
    def leash(self) -> Leash | None:
        """The shared part's leash (a robot's own position decides its pull)."""
        return self.shared.leash

    @property
    def num_envs(self) -> int:
        """N."""
        return self.forces_world.shape[0]

    def force_at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Forces at per-robot episode times ``t`` [N]: ``(world part [N, 3], trunk part
        [N, 3])`` [N]."""
        fw, ft = self.shared.force_at(t)
        if len(self.event_times) and self.protocol.kind == "force":
            idx = np.searchsorted(self.event_times, t, side="right") - 1  # [N]
            on = idx >= 0
            rows = np.flatnonzero(on)
            fw = fw.copy()
            fw[rows] += self.forces_world[rows, idx[rows]]
        return fw, ft

    def impulses_between(self, t0: np.ndarray, t1: np.ndarray) -> list[tuple[np.ndarray, Impulse]]:
        """Impulses with ``t0 <= time < t1`` (per robot): ``(mask [N], impulse)`` pairs."""
        out = self.shared.impulses_between(t0, t1)
        if not len(self.event_times) or self.protocol.kind != "impulse":
            return out
        n = len(t0)
        for k, tk in enumerate(self.event_times):
            hit = np.flatnonzero((t0 <= tk) & (tk < t1))
            for i in hit:
                mask = np.zeros(n, bool)
                mask[i] = True
                out.append(
                    (
                        mask,
                        Impulse(
                            float(tk),
                            tuple(float(v) for v in self.impulse_lin_world[i, k]),
                            tuple(float(v) for v in self.impulse_ang_world[i, k]),
                            "world",
                        ),
                    )
                )
        return out


def build_script(s: Scenario, num_envs: int) -> DisturbanceScript | PerRobotScript | None:
    """The object to pass to ``env.set_disturbance_script`` (``None``: no disturbance).

    Random draws come from their own stream (:data:`hybrid_hac.seeding.EVAL_DISTURBANCES`),
    independent of the environment's streams (its sensor noise included), so every
    controller meets the same disturbances. (Before 2026-12-17 they shared the sensor
    noise's stream: figures made before then drew other disturbances.)
    """
    if s.disturbances.empty:
        return None
    shared = scripted_part(s)
    if s.disturbances.random is None:
        return shared
    rng = seeding.stream(s.seed, seeding.EVAL_DISTURBANCES)
    return PerRobotScript(shared, s.disturbances.random, num_envs, s.episode_length, rng)
