"""Recovery stages: the episodic reward structure of DCC (Hartmann et al., 2024).

A disturbance opens a recovery stage of ``recovery_time`` seconds (a whole number of
policy steps) for the robot it hits. During the stage the robot's two tracking terms
pay a frozen value, the mean of their unweighted kernels over the walking stage
before it, instead of how well it tracks; the stage after it pays the full reward
again. The policy is thereby neither paid for fighting the push nor punished for
yielding to it, while the energy, posture and smoothness terms keep shaping how it
recovers.

:class:`RecoveryStages` is the per-robot state machine (numpy, resettable,
checkpointable); :func:`freeze_tracking` applies it to one step's reward terms.
"""

from __future__ import annotations

import numpy as np

from hybrid_hac.sim.config import RecoveryConfig, RewardConfig

__all__ = ["TRACKING_TERMS", "RecoveryStages", "freeze_tracking"]

TRACKING_TERMS: tuple[str, str] = ("tracking_lin_vel", "tracking_ang_vel")
"""The reward terms a recovery stage freezes, in the order of the kernels' columns."""


class RecoveryStages:
    """Per-robot recovery stages, counted in policy steps.

    Args:
        cfg: the stages' settings.
        num_envs: N.
        dt: [s] policy period: a stage lasts ``round(recovery_time / dt)`` steps.

    Attributes:
        length: policy steps of a stage.
        until: [N] int, the episode step at which the current stage ends (a robot at
            step ``k >= until`` is walking).
        frozen: [N, 2] the tracking kernels' frozen values (linear, yaw), set when a
            stage opens; ``has_frozen`` [N] bool, one was set in this episode.
        sums: [N, 2] the kernels summed over the walking steps since the last stage
            opened (or the episode began); ``counts`` [N] their number.
    """

    _STATE = ("until", "frozen", "has_frozen", "sums", "counts")

    def __init__(self, cfg: RecoveryConfig, num_envs: int, dt: float) -> None:
        self.cfg = cfg
        self.length = max(1, round(cfg.recovery_time / dt))
        self.until = np.zeros(num_envs, np.int64)
        self.frozen = np.zeros((num_envs, 2))
        self.has_frozen = np.zeros(num_envs, bool)
        self.sums = np.zeros((num_envs, 2))
        self.counts = np.zeros(num_envs)

    def reset(self, ids: np.ndarray) -> None:
        """New episodes for robots ``ids``: walking, no statistics."""
        self.until[ids] = 0
        self.frozen[ids] = 0.0
        self.has_frozen[ids] = False
        self.sums[ids] = 0.0
        self.counts[ids] = 0.0

    def update(self, step: np.ndarray, events: np.ndarray, kernels: np.ndarray) -> np.ndarray:
        """Advance one policy step.

        Args:
            step: [N] int, the episode step (policy steps since the reset) at the start
                of this step.
            events: [N] bool, a disturbance began at this step.
            kernels: [N, 2] the step's unweighted tracking kernels in [0, 1] (linear,
                yaw), i.e. what the tracking terms would pay per unit weight.

        Returns:
            [N] bool: the robot is recovering at this step (its tracking terms are to
            be frozen at :attr:`frozen`).
        """
        walking = step >= self.until
        opening = events & walking
        if opening.any():
            # the walking stage's mean; with no walking step since the last stage, that
            # stage's value; at an episode's first step, the step's own kernels
            counts = self.counts[opening, None]
            mean = self.sums[opening] / np.maximum(counts, 1.0)
            fallback = np.where(
                self.has_frozen[opening, None], self.frozen[opening], kernels[opening]
            )
            self.frozen[opening] = np.where(counts > 0, mean, fallback)
            self.has_frozen[opening] = True
            self.sums[opening] = 0.0
            self.counts[opening] = 0.0
        self.until[events] = step[events] + self.length
        recovering = step < self.until
        out = ~recovering
        self.sums[out] += kernels[out]
        self.counts[out] += 1.0
        return recovering

    def state_dict(self) -> dict:
        """The per-robot arrays (copies)."""
        return {k: getattr(self, k).copy() for k in self._STATE}

    def load_state_dict(self, s: dict) -> None:
        """Restore :meth:`state_dict`."""
        for k in self._STATE:
            getattr(self, k)[:] = s[k]


def freeze_tracking(
    parts: dict[str, np.ndarray],
    recovering: np.ndarray,
    frozen: np.ndarray,
    cfg: RewardConfig,
    dt: float,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """One step's reward with the tracking terms of recovering robots frozen.

    Args:
        parts: ``{name: weight * term * dt [N]}`` as
            :func:`hybrid_hac.sim.rewards.compute_rewards` returns them.
        recovering: [N] bool.
        frozen: [N, 2] frozen kernels (linear, yaw) in [0, 1].
        cfg: the weights (and ``step_reward_floor``).
        dt: [s] policy period.

    Returns:
        ``(reward [N], parts)``: for a recovering robot each tracking part is
        ``weight * frozen * dt``; every other part, and every part of a walking robot,
        is unchanged; the reward is their sum, floored as ``compute_rewards`` floors it.
    """
    out = dict(parts)
    for col, name in enumerate(TRACKING_TERMS):
        if name not in out:
            continue
        out[name] = np.where(recovering, getattr(cfg, name) * frozen[:, col] * dt, out[name])
    n = recovering.shape[0]
    total = np.zeros(n)
    for val in out.values():
        total = total + val
    if cfg.step_reward_floor is not None:
        total = np.where(
            np.isfinite(total), np.maximum(total, cfg.step_reward_floor), cfg.step_reward_floor
        )
    return total, out
