"""Reward terms of the paper's Table I, one pure function per term, and their table.

Every term takes batched numpy arrays ``[N, ...]`` and returns ``[N]``; the weights
live in :class:`hybrid_hac.sim.config.RewardConfig`. :data:`LOW_LEVEL_TERMS` maps a
weight name to the function that computes its term from a :class:`RewardInputs`;
the high-level stage swaps the two tracking terms for
:func:`tracking_lin_vel_residual` / :func:`tracking_ang_vel_residual` and adds the
resistance-compliance reward of :mod:`hybrid_hac.compliance` (``HIGH_LEVEL_TERMS``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hybrid_hac.errors import ConfigError
from hybrid_hac.sim.config import RewardConfig

__all__ = [
    "HIGH_LEVEL_TERMS",
    "LOW_LEVEL_TERMS",
    "RewardInputs",
    "action_rate_1",
    "action_rate_2",
    "ang_vel_xy",
    "base_height",
    "clock_swing_target",
    "collision",
    "compute_rewards",
    "feet_air_time",
    "feet_swing_height",
    "joint_acc",
    "joint_torque",
    "lin_vel_z",
    "orientation",
    "power_distribution",
    "stable_stride",
    "tracking_ang_vel",
    "tracking_ang_vel_residual",
    "tracking_lin_vel",
    "tracking_lin_vel_residual",
]


# ----------------------------------------------------------------------------- terms


def tracking_lin_vel(cmd_xy: np.ndarray, v_body_xy: np.ndarray, sigma: float) -> np.ndarray:
    """exp(-|v*_xy - v_xy|^2 / sigma); ``cmd_xy``, ``v_body_xy``: [N, 2] [m/s]."""
    return np.exp(-np.sum((cmd_xy - v_body_xy) ** 2, axis=-1) / sigma)


def tracking_ang_vel(cmd_wz: np.ndarray, w_body_z: np.ndarray, sigma: float) -> np.ndarray:
    """exp(-(w*_z - w_z)^2 / sigma); [N] [rad/s]."""
    return np.exp(-((cmd_wz - w_body_z) ** 2) / sigma)


def tracking_lin_vel_residual(
    cmd_xy: np.ndarray, residual_xy: np.ndarray, v_body_xy: np.ndarray, k: float = 4.0
) -> np.ndarray:
    """High level: exp(-k |v^d_xy + a'_xy - v_xy|^2); [N, 2] each."""
    return np.exp(-k * np.sum((cmd_xy + residual_xy - v_body_xy) ** 2, axis=-1))


def tracking_ang_vel_residual(
    cmd_wz: np.ndarray, residual_wz: np.ndarray, w_body_z: np.ndarray, k: float = 4.0
) -> np.ndarray:
    """High level: exp(-k (w^d_z + a'_z - w_z)^2); [N] each."""
    return np.exp(-k * (cmd_wz + residual_wz - w_body_z) ** 2)


def lin_vel_z(v_body: np.ndarray) -> np.ndarray:
    """v_z^2 in the trunk frame; ``v_body`` [N, 3]."""
    return v_body[:, 2] ** 2


def ang_vel_xy(w_body: np.ndarray) -> np.ndarray:
    """|w_xy|^2; ``w_body`` [N, 3] [rad/s]."""
    return np.sum(w_body[:, :2] ** 2, axis=-1)


def orientation(gravity_body: np.ndarray) -> np.ndarray:
    """g_x^2 + g_y^2 of the unit gravity direction in the trunk frame [N, 3]."""
    return np.sum(gravity_body[:, :2] ** 2, axis=-1)


def base_height(height: np.ndarray, target: float, sigma: float = 0.01) -> np.ndarray:
    """exp(-(h* - h)^2 / sigma); ``height`` [N] above the terrain [m]."""
    return np.exp(-((target - height) ** 2) / sigma)


def joint_acc(dq_prev: np.ndarray, dq: np.ndarray, dt: float) -> np.ndarray:
    """|(dq_{t-1} - dq_t) / dt|^2; [N, 12] [rad/s], ``dt`` [s]."""
    return np.sum(((dq_prev - dq) / dt) ** 2, axis=-1)


def joint_torque(tau_sq_mean: np.ndarray) -> np.ndarray:
    """|tau|^2: ``tau_sq_mean`` [N, 12] is tau^2 averaged over the physics steps."""
    return np.sum(tau_sq_mean, axis=-1)


def power_distribution(power: np.ndarray) -> np.ndarray:
    """V(tau dq)_hip + V(tau dq)_thigh + V(tau dq)_calf; ``power`` [N, 12] [W].

    The variance is over the four legs, for each joint kind (canonical order:
    legs major, joint kinds minor).
    """
    per_kind = power.reshape(power.shape[0], 4, 3)
    return np.sum(np.var(per_kind, axis=1), axis=-1)


def action_rate_1(target_prev: np.ndarray, target: np.ndarray) -> np.ndarray:
    """|q*_{t-1} - q*_t|^2; joint targets [N, 12] [rad]."""
    return np.sum((target_prev - target) ** 2, axis=-1)


def action_rate_2(
    target_prev2: np.ndarray, target_prev: np.ndarray, target: np.ndarray
) -> np.ndarray:
    """|q*_{t-2} - 2 q*_{t-1} + q*_t|^2; [N, 12] [rad]."""
    return np.sum((target_prev2 - 2 * target_prev + target) ** 2, axis=-1)


def collision(undesired_contacts: np.ndarray) -> np.ndarray:
    """Number of thighs and calves in contact; ``undesired_contacts`` [N, 8] bool."""
    return np.sum(undesired_contacts, axis=-1).astype(np.float64)


def feet_air_time(
    air_time: np.ndarray,
    first_contact: np.ndarray,
    command_norm: np.ndarray,
    target: float,
    min_command: float,
) -> np.ndarray:
    """Sum over feet landing now of min(t_air - target, 0); zero for small commands.

    Args:
        air_time: [N, 4] time each foot spent in the air before this step [s].
        first_contact: [N, 4] bool, the foot touched down in this step.
        command_norm: [N] |c| [m/s, rad/s].
    """
    r = np.sum(np.minimum(air_time - target, 0.0) * first_contact, axis=-1)
    return r * (command_norm > min_command)


def clock_swing_target(
    phase_time: np.ndarray, frequency: float, offsets: np.ndarray, height: float
) -> np.ndarray:
    """Desired foot heights p_d [N, 4] [m] of the gait the policy's clock encodes.

    Foot f swings while ``sin(2 pi (f t + offset_f)) > 0`` and its target height is
    ``height * sin(.)`` then, 0 in stance: with offsets (0, 0.5, 0.5, 0) in the
    canonical order (FR, FL, RR, RL) a trot whose diagonal pairs swing in turn, each
    foot for half of the clock period.

    Args:
        phase_time: [N] the clock's time (the policy observes sin/cos 2 pi f t) [s].
        frequency: f [Hz].
        offsets: [4] phase offsets in cycles.
        height: peak swing height above the terrain [m].
    """
    phase = 2.0 * np.pi * (frequency * phase_time[:, None] + np.asarray(offsets)[None, :])
    return height * np.maximum(np.sin(phase), 0.0)


def feet_swing_height(
    foot_height: np.ndarray,
    swing_target: np.ndarray,
    in_contact: np.ndarray,
    sigma: float = 0.02,
) -> np.ndarray:
    """Sum over feet in the air during their clock swing phase of exp(-(z_f - p_d)^2 / sigma).

    ``foot_height``, ``swing_target`` (:func:`clock_swing_target`, > 0 exactly in the
    swing phase) [N, 4] [m]; ``in_contact`` [N, 4] bool. A foot standing earns nothing,
    a foot that lifts with the clock earns up to 1 per step, and a foot held up earns
    only during its own swing phase, never more than a stepping one (the first
    implementation paid every airborne foot against a constant target, and training
    found a three-legged gait that kept one foot up). Table I's sum over all four feet
    with a per-foot target p_d, gated by the clock.
    """
    swinging = (swing_target > 0.0) & ~in_contact
    return np.sum(np.exp(-((foot_height - swing_target) ** 2) / sigma) * swinging, axis=-1)


def stable_stride(duty_factor: np.ndarray, eps: float = 1e-3) -> np.ndarray:
    """V(beta) / E(beta) over the four legs' duty factors [N, 4] (0..1)."""
    return np.var(duty_factor, axis=-1) / (np.mean(duty_factor, axis=-1) + eps)


# ------------------------------------------------------------------------- the table


@dataclass
class RewardInputs:
    """Everything the reward terms read, for N robots at one policy step.

    Attributes:
        cmd: [N, 3] command [vx, vy, wz] (the low level's command c*).
        residual: [N, 3] high-level residual a' (zeros for the low level).
        v_body: [N, 3] trunk linear velocity, trunk frame [m/s].
        w_body: [N, 3] trunk angular velocity, trunk frame [rad/s].
        gravity_body: [N, 3] unit gravity direction in the trunk frame.
        height: [N] trunk height above the terrain [m].
        dq, dq_prev: [N, 12] joint velocities now and one policy step ago [rad/s].
        tau_sq_mean: [N, 12] tau^2 averaged over the physics steps [N^2 m^2].
        power: [N, 12] tau * dq [W] (averaged over the physics steps).
        target, target_prev, target_prev2: [N, 12] joint targets [rad].
        undesired_contacts: [N, 8] thighs and calves in contact.
        air_time: [N, 4] air time before the current step [s].
        first_contact: [N, 4] touch-downs in this step.
        in_contact: [N, 4] feet in contact.
        foot_height: [N, 4] foot sphere bottom above the terrain [m].
        swing_target: [N, 4] the clock gait's desired foot heights [m]
            (:func:`clock_swing_target`).
        duty_factor: [N, 4] stance fraction (moving average).
        dt: policy period [s].
        base_height_target: [m].
    """

    cmd: np.ndarray
    residual: np.ndarray
    v_body: np.ndarray
    w_body: np.ndarray
    gravity_body: np.ndarray
    height: np.ndarray
    dq: np.ndarray
    dq_prev: np.ndarray
    tau_sq_mean: np.ndarray
    power: np.ndarray
    target: np.ndarray
    target_prev: np.ndarray
    target_prev2: np.ndarray
    undesired_contacts: np.ndarray
    air_time: np.ndarray
    first_contact: np.ndarray
    in_contact: np.ndarray
    foot_height: np.ndarray
    swing_target: np.ndarray
    duty_factor: np.ndarray
    dt: float
    base_height_target: float


Term = Callable[[RewardInputs, RewardConfig], np.ndarray]

_COMMON_TERMS: dict[str, Term] = {
    "lin_vel_z": lambda x, c: lin_vel_z(x.v_body),
    "ang_vel_xy": lambda x, c: ang_vel_xy(x.w_body),
    "orientation": lambda x, c: orientation(x.gravity_body),
    "base_height": lambda x, c: base_height(x.height, x.base_height_target),
    "joint_acc": lambda x, c: joint_acc(x.dq_prev, x.dq, x.dt),
    "joint_torque": lambda x, c: joint_torque(x.tau_sq_mean),
    "power_distribution": lambda x, c: power_distribution(x.power),
    "action_rate_1": lambda x, c: action_rate_1(x.target_prev, x.target),
    "action_rate_2": lambda x, c: action_rate_2(x.target_prev2, x.target_prev, x.target),
    "collision": lambda x, c: collision(x.undesired_contacts),
    "feet_air_time": lambda x, c: feet_air_time(
        x.air_time,
        x.first_contact,
        np.linalg.norm(x.cmd, axis=-1),
        c.air_time_target,
        c.min_command,
    ),
    "feet_swing_height": lambda x, c: feet_swing_height(
        x.foot_height, x.swing_target, x.in_contact, c.swing_height_sigma
    ),
    "stable_stride": lambda x, c: stable_stride(x.duty_factor),
}

LOW_LEVEL_TERMS: dict[str, Term] = {
    "tracking_lin_vel": lambda x, c: tracking_lin_vel(
        x.cmd[:, :2], x.v_body[:, :2], c.tracking_sigma
    ),
    "tracking_ang_vel": lambda x, c: tracking_ang_vel(
        x.cmd[:, 2], x.w_body[:, 2], c.tracking_sigma
    ),
    **_COMMON_TERMS,
}
"""The fifteen terms of Table I, keyed by their weight's name in RewardConfig."""

HIGH_LEVEL_TERMS: dict[str, Term] = {
    "tracking_lin_vel": lambda x, c: tracking_lin_vel_residual(
        x.cmd[:, :2], x.residual[:, :2], x.v_body[:, :2], c.high_level_sigma_inv
    ),
    "tracking_ang_vel": lambda x, c: tracking_ang_vel_residual(
        x.cmd[:, 2], x.residual[:, 2], x.w_body[:, 2], c.high_level_sigma_inv
    ),
    **_COMMON_TERMS,
}
"""Table I with the high-level stage's modified tracking terms (``cmd`` is c, not c*)."""


def compute_rewards(
    inputs: RewardInputs, cfg: RewardConfig, terms: dict[str, Term] = LOW_LEVEL_TERMS
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Weighted sum of the terms times dt, and each weighted term ``[N]``.

    The reward is bounded below by ``cfg.step_reward_floor`` (where set), which is also
    the reward of a robot whose terms are not finite; the parts are the unbounded terms.

    Returns:
        ``(reward [N], {name: weight * term * dt [N]})``.
    """
    if cfg.air_time_target is None:
        raise ConfigError(
            "RewardConfig.air_time_target is None: resolve it to seconds first "
            "(LocomotionEnv takes half the clock period, 0.5 / clock_frequency)"
        )
    total = np.zeros(inputs.v_body.shape[0])
    parts: dict[str, np.ndarray] = {}
    for name, fn in terms.items():
        w = getattr(cfg, name)
        if w == 0.0:
            continue
        val = w * fn(inputs, cfg) * inputs.dt
        parts[name] = val
        total += val
    if cfg.step_reward_floor is not None:
        total = np.where(
            np.isfinite(total), np.maximum(total, cfg.step_reward_floor), cfg.step_reward_floor
        )
    return total, parts
