"""PPO with HAC-LOCO's supervised estimator loss (paper Sec. III-A, ``L = L_PPO + L_sup``).

Pieces, each testable on its own:

* pure math: :func:`compute_gae`, :func:`bootstrap_time_outs`, :func:`surrogate_loss`,
  :func:`value_loss`, :func:`gaussian_kl`, :func:`adapt_learning_rate`,
  :func:`squared_error`;
* :class:`RolloutStorage`: preallocated ``[T, N, ...]`` tensors for one rollout,
  including the supervised targets (trunk velocity, external force, next observation);
* :class:`PPO`: the optimizer and :meth:`PPO.update`.

The loss of one mini-batch is::

    L = surrogate + value_loss_coef * value - entropy_coef * entropy
        + w1 * |v_body - v_hat|^2
        + w2 * |f_body / force_scale - f_hat / force_scale|^2
        + w3 * |norm(o_{t+1}) - o_hat_{t+1}|^2          (only where next_obs_valid)

where ``|.|^2`` is the squared Euclidean norm over the vector's components and each
term is a mean over the mini-batch. The estimator's latent ``l`` is recomputed from the
stored history during the update, so both the PPO terms (through the actor's input
``l``) and the supervised terms train the shared encoder. ``norm`` is the policy's own
observation normalizer (the decoder predicts normalized observations).

Why not rsl-rl-lib
------------------
rsl-rl-lib's ``PPO`` computes a fixed set of losses (surrogate, value, entropy, and
optionally its own symmetry/RND terms); it has no hook to add an auxiliary estimator
loss whose gradient flows into an encoder shared with the actor, and its
``RolloutStorage`` has no slots for supervised targets (velocity, force, next
observation with a validity mask). Published estimator-based locomotion policies
(e.g. DreamWaQ/HIMLoco-style codebases) fork it for this reason. The algorithm is
short; writing it here keeps the losses pure, hand-tested functions and avoids
carrying a fork.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass
from typing import Any, NamedTuple

import torch
from torch import nn
from torch.distributions import Normal

from hybrid_hac.errors import ConfigError, HybridHacError, InputError
from hybrid_hac.policy.networks import HacActorCritic
from hybrid_hac.rl import distributed

__all__ = [
    "PPOConfig",
    "PPO",
    "PPOSteps",
    "RolloutStorage",
    "MiniBatch",
    "compute_gae",
    "bootstrap_time_outs",
    "surrogate_loss",
    "value_loss",
    "gaussian_kl",
    "adapt_learning_rate",
    "squared_error",
    "standardize",
    "cpu_has_fast_bf16",
    "resolve_precision",
]

logger = logging.getLogger(__name__)

_SCHEDULES = ("adaptive", "fixed")
_PRECISIONS = ("auto", "bf16", "fp32")


def cpu_has_fast_bf16() -> bool:
    """True where this CPU multiplies bfloat16 matrices in hardware.

    That is AMX (the CPU flag and the kernel's permission to use its tiles, which
    ``_init_amx`` asks for) or AVX512-BF16 (``vdpbf16ps``: bfloat16 products summed
    in float32, as AMX does). On a 1-thread AVX512-BF16 EPYC one 6144x710 by 710x256
    product took 5.7 ms in bfloat16 against 25.6 ms in float32. Elsewhere (AVX2,
    plain AVX-512) bfloat16 matmuls are emulated and slower than float32.
    """
    cpu = getattr(torch, "cpu", None)
    try:
        if cpu._is_avx512_bf16_supported():
            return True
        return bool(cpu._is_amx_tile_supported() and cpu._init_amx())
    except (AttributeError, RuntimeError):  # pragma: no cover - probe absent on this build
        return False


def _check_precision(precision: object) -> None:
    if precision not in _PRECISIONS:
        raise ConfigError(
            f"PPOConfig.update_precision must be one of {_PRECISIONS}, got {precision!r}"
        )


def resolve_precision(precision: str, device: torch.device | str) -> str:
    """``"bf16"`` or ``"fp32"`` for :attr:`PPOConfig.update_precision` on ``device``.

    ``"auto"`` is bf16 on a CPU with AMX or AVX512-BF16 (:func:`cpu_has_fast_bf16`) and
    fp32 otherwise (CUDA included: not measured there yet).
    """
    _check_precision(precision)
    if precision != "auto":
        return precision
    return "bf16" if torch.device(device).type == "cpu" and cpu_has_fast_bf16() else "fp32"


# ----------------------------------------------------------------------------------
# Config
# ----------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class PPOConfig:
    """Hyper-parameters of :class:`PPO` (keyword-only)."""

    clip_param: float = 0.2
    """epsilon of the clipped surrogate, also the value clipping range."""
    gamma: float = 0.99
    """Discount factor per policy step."""
    lam: float = 0.95
    """GAE lambda."""
    num_learning_epochs: int = 5
    """Passes over the rollout per update."""
    num_mini_batches: int = 4
    """Mini-batches per pass (the T*N samples are split into this many)."""
    entropy_coef: float = 0.01
    """Weight of the entropy bonus (subtracted from the loss)."""
    learning_rate: float = 1e-3
    """Initial Adam learning rate."""
    schedule: str = "adaptive"
    """``"adaptive"``: KL-based LR (see ``desired_kl``); ``"fixed"``: constant LR."""
    desired_kl: float = 0.01
    """Target KL(old || new) per mini-batch: lr /= 1.5 above 2x, lr *= 1.5 below 1/2."""
    min_learning_rate: float = 1e-5
    """Lower clamp of the adaptive learning rate."""
    max_learning_rate: float = 1e-2
    """Upper clamp of the adaptive learning rate."""
    value_loss_coef: float = 1.0
    """Weight of the value loss."""
    use_clipped_value_loss: bool = True
    """Clip the value change to +-clip_param around the rollout's value (PPO2 style)."""
    max_grad_norm: float = 1.0
    """Global gradient-norm clip over all parameters (encoder, heads, decoder, actor, critic)."""
    normalize_advantages: bool = True
    """Standardize advantages over the whole rollout (mean 0, std 1) before the update."""
    w_velocity: float = 1.0
    """w1, weight of the velocity-estimation loss (ignored if the velocity head is ablated)."""
    w_force: float = 1.0
    """w2, weight of the force-estimation loss (ignored if the force head is ablated)."""
    w_reconstruction: float = 1.0
    """w3, weight of the next-observation reconstruction loss."""
    update_precision: str = "auto"
    """Matrix precision of the update's forward and backward passes: ``"fp32"``,
    ``"bf16"`` (``torch.autocast`` to bfloat16 for the linear layers; weights, Adam,
    losses, log-probabilities and the KL stay float32) or ``"auto"`` (bf16 on a CPU
    with AMX or AVX512-BF16, else fp32; :func:`resolve_precision`; the resolved value is saved with
    the optimizer state). Only stage one's :class:`PPO` reads it (stage two's
    residual policy is small and always float32). Rollouts always
    run in float32. On the project's 2-core Xeon (AMX) bf16 made one 6144-sample
    forward+backward 1.85x faster (114 -> 61 ms) and the whole update about 1.7x; the
    gradient it gives on a real rollout of the trained policy is in
    ``tests/rl/test_ppo.py`` (cosine to the float32 gradient)."""
    estimator_learning_rate: float | None = None
    """Fixed learning rate of the estimator (encoder, heads, decoder), or None (default)
    to share the policy's KL-adapted rate. A separate rate is an experiment, not a
    remedy: the estimator's updates move the latent the actor reads, so the measured KL
    then stays above target whatever the policy's rate, and the schedule drives that
    rate to ``min_learning_rate`` (the first training run; see :mod:`hybrid_hac.rl.train`)."""

    def __post_init__(self) -> None:
        def number(name: str) -> float:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ConfigError(f"PPOConfig.{name} must be a number, got {value!r}")
            return float(value)

        for name in ("clip_param", "learning_rate", "desired_kl", "max_grad_norm"):
            if not number(name) > 0:
                raise ConfigError(f"PPOConfig.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("gamma", "lam"):
            if not 0.0 <= number(name) <= 1.0:
                raise ConfigError(
                    f"PPOConfig.{name} must be in [0, 1], got {getattr(self, name)!r}"
                )
        for name in (
            "entropy_coef",
            "value_loss_coef",
            "w_velocity",
            "w_force",
            "w_reconstruction",
        ):
            if not number(name) >= 0:
                raise ConfigError(f"PPOConfig.{name} must be >= 0, got {getattr(self, name)!r}")
        if not 0 < number("min_learning_rate") <= number("max_learning_rate"):
            raise ConfigError(
                "PPOConfig.min_learning_rate must be > 0 and <= max_learning_rate, got "
                f"{self.min_learning_rate!r} and {self.max_learning_rate!r}"
            )
        for name in ("num_learning_epochs", "num_mini_batches"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"PPOConfig.{name} must be a positive int, got {value!r}")
        _check_precision(self.update_precision)
        if self.schedule not in _SCHEDULES:
            raise ConfigError(
                f"PPOConfig.schedule must be one of {_SCHEDULES}, got {self.schedule!r}"
            )
        for name in ("use_clipped_value_loss", "normalize_advantages"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(
                    f"PPOConfig.{name} must be True or False, got {getattr(self, name)!r}"
                )


# ----------------------------------------------------------------------------------
# Pure math
# ----------------------------------------------------------------------------------


def _check_same_shape(**tensors: torch.Tensor) -> None:
    shapes = {name: tuple(t.shape) for name, t in tensors.items()}
    if len(set(shapes.values())) != 1:
        raise InputError(f"these tensors must have the same shape, got {shapes}")


def bootstrap_time_outs(
    rewards: torch.Tensor, values: torch.Tensor, time_outs: torch.Tensor, gamma: float
) -> torch.Tensor:
    """Rewards with ``gamma * V`` added where an episode was cut by a time limit.

    A time-out is not a real terminal state, but the caller marks it ``done`` so that
    :func:`compute_gae` does not bootstrap from the reset observation; adding
    ``gamma * V`` to the last reward restores the missing tail of the return.

    Args:
        rewards: [T, N] rewards of step t.
        values: [T, N] value to bootstrap with. The value of the terminal (pre-reset)
            observation is exact; the common approximation, used by
            :meth:`RolloutStorage.compute_returns`, is V(s_t) of the same step.
        time_outs: [T, N] bool (or 0/1), True where the episode was truncated after t.
        gamma: discount factor.

    Returns:
        [T, N] ``rewards + gamma * values * time_outs`` (a new tensor).
    """
    _check_same_shape(rewards=rewards, values=values, time_outs=time_outs)
    return rewards + gamma * values * time_outs.to(rewards.dtype)


def compute_gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    dones: torch.Tensor,
    last_values: torch.Tensor,
    gamma: float,
    lam: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalized advantage estimation (Schulman et al. 2016).

    ``delta_t = r_t + gamma * (1 - d_t) * V_{t+1} - V_t`` and
    ``A_t = delta_t + gamma * lam * (1 - d_t) * A_{t+1}``, with ``V_T = last_values``
    and ``A_T = 0``.

    Args:
        rewards: [T, N] reward of step t.
        values: [T, N] V(s_t).
        dones: [T, N] bool (or 0/1): the episode ended AFTER step t (terminated or
            timed out), so nothing is bootstrapped across it.
        last_values: [N] V(s_T), the value of the observation after the last step.
        gamma: discount factor.
        lam: GAE lambda.

    Returns:
        ``(advantages [T, N], returns [T, N])`` with ``returns = advantages + values``.
    """
    _check_same_shape(rewards=rewards, values=values, dones=dones)
    if rewards.ndim != 2 or tuple(last_values.shape) != (rewards.shape[1],):
        raise InputError(
            f"compute_gae expects rewards [T, N] and last_values [N], got "
            f"{tuple(rewards.shape)} and {tuple(last_values.shape)}"
        )
    not_done = 1.0 - dones.to(rewards.dtype)
    advantages = torch.zeros_like(rewards)
    next_adv = torch.zeros_like(last_values, dtype=rewards.dtype)
    next_values = last_values.to(rewards.dtype)
    for t in reversed(range(rewards.shape[0])):
        delta = rewards[t] + gamma * not_done[t] * next_values - values[t]
        next_adv = delta + gamma * lam * not_done[t] * next_adv
        advantages[t] = next_adv
        next_values = values[t]
    return advantages, advantages + values


def surrogate_loss(
    log_probs: torch.Tensor,
    old_log_probs: torch.Tensor,
    advantages: torch.Tensor,
    clip_param: float,
) -> torch.Tensor:
    """Clipped PPO surrogate, as a loss to minimize (scalar).

    ``mean(max(-A * r, -A * clip(r, 1 - eps, 1 + eps)))`` with
    ``r = exp(log_probs - old_log_probs)``. All inputs [B].
    """
    _check_same_shape(log_probs=log_probs, old_log_probs=old_log_probs, advantages=advantages)
    ratio = torch.exp(log_probs - old_log_probs)
    unclipped = -advantages * ratio
    clipped = -advantages * torch.clamp(ratio, 1.0 - clip_param, 1.0 + clip_param)
    return torch.max(unclipped, clipped).mean()


def value_loss(
    values: torch.Tensor,
    old_values: torch.Tensor,
    returns: torch.Tensor,
    clip_param: float,
    use_clipped: bool = True,
) -> torch.Tensor:
    """Value loss (scalar); inputs [B].

    Clipped: ``mean(max((V - R)^2, (V_old + clip(V - V_old, -eps, eps) - R)^2))``;
    unclipped: ``mean((V - R)^2)``.
    """
    _check_same_shape(values=values, old_values=old_values, returns=returns)
    plain = (values - returns).square()
    if not use_clipped:
        return plain.mean()
    v_clipped = old_values + torch.clamp(values - old_values, -clip_param, clip_param)
    return torch.max(plain, (v_clipped - returns).square()).mean()


def gaussian_kl(
    old_mean: torch.Tensor, old_std: torch.Tensor, mean: torch.Tensor, std: torch.Tensor
) -> torch.Tensor:
    """KL(old || new) of diagonal Gaussians, summed over the last axis: [B, A] -> [B].

    ``sum(log(std / old_std) + (old_std^2 + (old_mean - mean)^2) / (2 std^2) - 1/2)``.
    """
    _check_same_shape(old_mean=old_mean, old_std=old_std, mean=mean, std=std)
    kl = (
        torch.log(std / old_std)
        + (old_std.square() + (old_mean - mean).square()) / (2.0 * std.square())
        - 0.5
    )
    return kl.sum(dim=-1)


def standardize(x: torch.Tensor) -> torch.Tensor:
    """``(x - mean) / (std + 1e-8)`` over all of ``x``'s elements (every rank's, in a
    data-parallel run: :func:`hybrid_hac.rl.distributed.global_mean_std`)."""
    mean, std = distributed.global_mean_std(x)
    return (x - mean) / (std + 1e-8)


def adapt_learning_rate(
    learning_rate: float, kl: float, desired_kl: float, min_lr: float, max_lr: float
) -> float:
    """KL-adaptive learning rate: /1.5 if ``kl > 2 desired``, *1.5 if ``kl < desired / 2``.

    The result is clamped to ``[min_lr, max_lr]``; otherwise unchanged.
    """
    if kl > 2.0 * desired_kl:
        learning_rate = learning_rate / 1.5
    elif kl < 0.5 * desired_kl:
        learning_rate = learning_rate * 1.5
    return min(max(learning_rate, min_lr), max_lr)


def squared_error(
    prediction: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None
) -> torch.Tensor:
    """Mean over the batch of the squared Euclidean error ``|pred - target|^2`` (scalar).

    Args:
        prediction: [B, D].
        target: [B, D].
        mask: optional [B] bool; only True rows count (the mean is over them; 0 if
            none). Masked-out rows may hold NaN without affecting the result or its
            gradient.
    """
    _check_same_shape(prediction=prediction, target=target)
    error = prediction - target
    if mask is None:
        return error.square().sum(dim=-1).mean()
    if tuple(mask.shape) != tuple(error.shape[:-1]):
        raise InputError(f"mask must have shape {tuple(error.shape[:-1])}, got {tuple(mask.shape)}")
    mask = mask.to(torch.bool)
    # where() on the error, not a product with the loss: rows left out may hold
    # anything, NaN included, and must give neither a NaN loss nor a NaN gradient.
    error = torch.where(mask.unsqueeze(-1), error, torch.zeros_like(error))
    kept = error.square().sum(dim=-1)
    return kept.sum() / mask.sum().clamp(min=1).to(kept.dtype)


# ----------------------------------------------------------------------------------
# Storage
# ----------------------------------------------------------------------------------


class MiniBatch(NamedTuple):
    """One mini-batch of flattened rollout samples (``B`` = T*N / num_mini_batches)."""

    history: torch.Tensor
    """[B, H, obs_dim] raw policy observation history (o_t = history[:, -1])."""
    critic_obs: torch.Tensor
    """[B, critic_obs_dim] raw privileged observation."""
    actions: torch.Tensor
    """[B, A] sampled actions."""
    old_log_probs: torch.Tensor
    """[B] log-probabilities at collection time."""
    old_values: torch.Tensor
    """[B] values at collection time."""
    advantages: torch.Tensor
    """[B] (standardized, if configured) advantages."""
    returns: torch.Tensor
    """[B] value targets."""
    old_mean: torch.Tensor
    """[B, A] action mean at collection time."""
    old_std: torch.Tensor
    """[B, A] action std at collection time."""
    base_lin_vel_body: torch.Tensor
    """[B, 3] true trunk linear velocity, trunk frame [m/s]."""
    force_body: torch.Tensor
    """[B, 3] true external force on the trunk, trunk frame [N]."""
    next_obs: torch.Tensor
    """[B, obs_dim] raw o_{t+1}."""
    next_obs_valid: torch.Tensor
    """[B] bool: o_{t+1} belongs to the same episode."""


class RolloutStorage:
    """Preallocated rollout buffers ``[T, N, ...]`` for PPO with supervised targets.

    Fill it with exactly ``num_steps`` calls of :meth:`add`, call
    :meth:`compute_returns`, iterate :meth:`mini_batch_generator`, then :meth:`clear`.

    Args:
        num_steps: T, policy steps per env per rollout.
        num_envs: N, parallel environments.
        history_shape: ``(H, obs_dim)`` of one env's history.
        critic_obs_dim: size of the privileged critic observation.
        num_actions: A.
        device: where the buffers live.
        seed: seed of the mini-batch permutation generator (a CPU ``torch.Generator``).
    """

    _TARGETS = ("base_lin_vel_body", "force_body")

    def __init__(
        self,
        num_steps: int,
        num_envs: int,
        history_shape: tuple[int, int],
        critic_obs_dim: int,
        num_actions: int,
        device: torch.device | str = "cpu",
        seed: int = 0,
    ) -> None:
        for name, value in (
            ("num_steps", num_steps),
            ("num_envs", num_envs),
            ("critic_obs_dim", critic_obs_dim),
            ("num_actions", num_actions),
        ):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"RolloutStorage.{name} must be a positive int, got {value!r}")
        if len(tuple(history_shape)) != 2 or min(history_shape) < 1:
            raise ConfigError(
                f"RolloutStorage.history_shape must be (H, obs_dim), got {history_shape!r}"
            )
        self.num_steps = num_steps
        self.num_envs = num_envs
        self.history_shape = tuple(int(s) for s in history_shape)
        self.obs_dim = self.history_shape[1]
        self.critic_obs_dim = critic_obs_dim
        self.num_actions = num_actions
        self.device = torch.device(device)
        self._generator = torch.Generator(device="cpu")
        self._generator.manual_seed(seed)

        T, N, A = num_steps, num_envs, num_actions

        def buf(*shape: int, dtype: torch.dtype = torch.float32) -> torch.Tensor:
            return torch.zeros(T, N, *shape, dtype=dtype, device=self.device)

        self.history = buf(*self.history_shape)
        self.critic_obs = buf(critic_obs_dim)
        self.actions = buf(A)
        self.log_probs = buf()
        self.values = buf()
        self.rewards = buf()
        self.dones = buf(dtype=torch.bool)
        self.time_outs = buf(dtype=torch.bool)
        self.action_mean = buf(A)
        self.action_std = buf(A)
        self.base_lin_vel_body = buf(3)
        self.force_body = buf(3)
        self.next_obs = buf(self.obs_dim)
        self.next_obs_valid = buf(dtype=torch.bool)
        self.advantages = buf()
        self.returns = buf()
        self.step = 0
        self._returns_ready = False

    def _shapes(self) -> dict[str, tuple[int, ...]]:
        N, A = self.num_envs, self.num_actions
        return {
            "history": (N, *self.history_shape),
            "critic_obs": (N, self.critic_obs_dim),
            "actions": (N, A),
            "log_probs": (N,),
            "values": (N,),
            "action_mean": (N, A),
            "action_std": (N, A),
            "rewards": (N,),
            "dones": (N,),
            "time_outs": (N,),
            "base_lin_vel_body": (N, 3),
            "force_body": (N, 3),
            "next_obs": (N, self.obs_dim),
            "next_obs_valid": (N,),
        }

    @property
    def is_full(self) -> bool:
        """True after ``num_steps`` calls of :meth:`add`."""
        return self.step >= self.num_steps

    def add(
        self,
        *,
        history: torch.Tensor,
        critic_obs: torch.Tensor,
        actions: torch.Tensor,
        log_probs: torch.Tensor,
        values: torch.Tensor,
        action_mean: torch.Tensor,
        action_std: torch.Tensor,
        rewards: torch.Tensor,
        dones: torch.Tensor,
        time_outs: torch.Tensor,
        base_lin_vel_body: torch.Tensor,
        force_body: torch.Tensor,
        next_obs: torch.Tensor,
        next_obs_valid: torch.Tensor | None = None,
    ) -> None:
        """Record one policy step t for all N envs (keyword-only; tensors are copied).

        Args:
            history: [N, H, obs_dim] raw history the action was computed from.
            critic_obs: [N, critic_obs_dim] raw privileged observation at t.
            actions: [N, A] sampled actions (before any env-side clipping/scaling).
            log_probs: [N] their log-probabilities; values: [N] V(critic_obs).
            action_mean, action_std: [N, A] the policy's mean and std at t.
            rewards: [N] reward of step t.
            dones: [N] bool, the episode ended after t (terminated OR timed out).
            time_outs: [N] bool, the episode was truncated by its time limit after t
                (a subset of ``dones``).
            base_lin_vel_body: [N, 3] true trunk linear velocity at t, trunk frame [m/s].
            force_body: [N, 3] true external force on the trunk at t, trunk frame [N].
            next_obs: [N, obs_dim] raw o_{t+1} (anything where it is not valid).
            next_obs_valid: [N] bool; defaults to ``~dones`` (after a done, the env's
                next observation is a reset observation, not o_{t+1}).
        """
        if self.is_full:
            raise HybridHacError(
                f"RolloutStorage is full ({self.num_steps} steps); call clear() first"
            )
        if next_obs_valid is None:
            next_obs_valid = ~dones.to(torch.bool)
        given = {
            "history": history,
            "critic_obs": critic_obs,
            "actions": actions,
            "log_probs": log_probs,
            "values": values,
            "action_mean": action_mean,
            "action_std": action_std,
            "rewards": rewards,
            "dones": dones,
            "time_outs": time_outs,
            "base_lin_vel_body": base_lin_vel_body,
            "force_body": force_body,
            "next_obs": next_obs,
            "next_obs_valid": next_obs_valid,
        }
        for name, expected in self._shapes().items():
            value = given[name]
            if tuple(value.shape) != expected:
                raise InputError(
                    f"RolloutStorage.add: {name} must have shape {expected}, "
                    f"got {tuple(value.shape)}"
                )
            getattr(self, name)[self.step].copy_(value.detach())
        self.step += 1
        self._returns_ready = False

    def compute_returns(
        self,
        last_values: torch.Tensor,
        gamma: float,
        lam: float,
        normalize_advantages: bool = True,
    ) -> None:
        """Fill ``advantages`` and ``returns`` [T, N] (time-outs bootstrapped with V(s_t)).

        Args:
            last_values: [N] V of the critic observation after the last step.
            gamma, lam: discount and GAE lambda.
            normalize_advantages: standardize advantages over all T*N samples.
        """
        if not self.is_full:
            raise HybridHacError(
                f"RolloutStorage.compute_returns: only {self.step} of {self.num_steps} steps added"
            )
        rewards = bootstrap_time_outs(self.rewards, self.values, self.time_outs, gamma)
        if not bool(torch.isfinite(rewards).all()):
            raise InputError("RolloutStorage: rewards hold NaN or inf")
        advantages, returns = compute_gae(
            rewards, self.values, self.dones, last_values.detach().to(self.device), gamma, lam
        )
        self.returns.copy_(returns)
        if normalize_advantages:
            advantages = standardize(advantages)
        self.advantages.copy_(advantages)
        self._returns_ready = True

    def mini_batch_generator(self, num_mini_batches: int, num_epochs: int) -> Iterator[MiniBatch]:
        """Yield ``num_epochs * num_mini_batches`` mini-batches over the T*N samples.

        Each epoch draws a fresh random permutation (from this storage's seeded
        generator) and splits it into ``num_mini_batches`` near-equal parts (every
        sample is used once per epoch).
        """
        if not self._returns_ready:
            raise HybridHacError("RolloutStorage: call compute_returns() before mini-batching")
        batch = self.num_steps * self.num_envs
        if not 1 <= num_mini_batches <= batch:
            raise ConfigError(
                f"num_mini_batches must be in [1, {batch}] (T*N), got {num_mini_batches}"
            )

        def flat(t: torch.Tensor) -> torch.Tensor:
            return t.reshape(batch, *t.shape[2:])

        fields = MiniBatch(
            history=flat(self.history),
            critic_obs=flat(self.critic_obs),
            actions=flat(self.actions),
            old_log_probs=flat(self.log_probs),
            old_values=flat(self.values),
            advantages=flat(self.advantages),
            returns=flat(self.returns),
            old_mean=flat(self.action_mean),
            old_std=flat(self.action_std),
            base_lin_vel_body=flat(self.base_lin_vel_body),
            force_body=flat(self.force_body),
            next_obs=flat(self.next_obs),
            next_obs_valid=flat(self.next_obs_valid),
        )
        for _ in range(num_epochs):
            perm = torch.randperm(batch, generator=self._generator).to(self.device)
            for idx in torch.tensor_split(perm, num_mini_batches):
                # index_select gathers the same rows as f[idx] in a third of the time
                # (the 6144 x 710 history of a mini-batch: 2.0 against 6.3 ms, one core)
                yield MiniBatch(*(f.index_select(0, idx) for f in fields))

    def clear(self) -> None:
        """Start a new rollout (buffers are overwritten, not reallocated)."""
        self.step = 0
        self._returns_ready = False

    def state_dict(self) -> dict[str, Any]:
        """The mini-batch generator's RNG state (the buffers are per-rollout scratch)."""
        return {"generator": self._generator.get_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore the state written by :meth:`state_dict`."""
        self._generator.set_state(state["generator"])


# ----------------------------------------------------------------------------------
# PPO
# ----------------------------------------------------------------------------------


class PPOSteps:
    """The mini-batch step of PPO, written once for both training stages.

    A stage defines its losses per mini-batch (a dict of scalar tensors with at least
    ``"total"``, the loss back-propagated, and ``"kl"``, the mini-batch's mean KL from
    the rollout policy, without gradient) and how its rollout splits into
    mini-batches; :meth:`optimize` runs them: the KL-adaptive learning rate is set
    from each mini-batch's KL before its step (:func:`adapt_learning_rate`), then the
    gradient of ``total`` is clipped to ``max_grad_norm`` and Adam steps. Parameter
    groups marked ``adaptive=False`` keep their own fixed rate. In a data-parallel run
    (:mod:`hybrid_hac.rl.distributed`) the KL is averaged over the ranks, rank 0's
    learning rate is broadcast and the gradient is averaged before the clip.

    Subclasses set :attr:`config` (a :class:`PPOConfig`), :attr:`optimizer`,
    :attr:`learning_rate` and :attr:`parameters` (the clipped tensors).
    """

    config: PPOConfig
    optimizer: torch.optim.Optimizer
    learning_rate: float
    parameters: list[torch.Tensor]

    def _set_learning_rate(self, learning_rate: float) -> None:
        self.learning_rate = float(learning_rate)
        for group in self.optimizer.param_groups:
            if group.get("adaptive", True):
                group["lr"] = self.learning_rate

    def optimize(
        self,
        mini_batches: Iterable[Any],
        losses: Callable[[Any], dict[str, torch.Tensor]],
        keys: tuple[str, ...],
    ) -> dict[str, float]:
        """Step on every mini-batch; returns the mean over them of ``keys`` and ``lr``.

        Args:
            mini_batches: the mini-batches of all epochs, in order.
            losses: ``mini_batch -> {name: scalar tensor}`` with ``"total"`` and ``"kl"``.
            keys: the loss names to average.
        """
        cfg = self.config
        sums = dict.fromkeys(keys, 0.0)
        count = 0
        for mb in mini_batches:
            out = losses(mb)
            if cfg.schedule == "adaptive":
                kl = float(distributed.all_reduce_mean(out["kl"].detach().clone()))
                lr = adapt_learning_rate(
                    self.learning_rate,
                    kl,
                    cfg.desired_kl,
                    cfg.min_learning_rate,
                    cfg.max_learning_rate,
                )
                self._set_learning_rate(distributed.broadcast_float(lr))
            self.optimizer.zero_grad(set_to_none=True)
            out["total"].backward()
            distributed.average_gradients(self.parameters)
            nn.utils.clip_grad_norm_(self.parameters, cfg.max_grad_norm)
            self.optimizer.step()
            for key in keys:
                sums[key] += float(out[key].detach())
            count += 1
        stats = {key: sums[key] / max(count, 1) for key in keys}
        stats["lr"] = self.learning_rate
        return stats


class PPO(PPOSteps):
    """PPO + supervised estimator loss over a :class:`HacActorCritic`; owns the Adam optimizer.

    Args:
        actor_critic: the policy (its parameters are all optimized jointly).
        config: :class:`PPOConfig`.
        device: device of the policy and of the storages passed to :meth:`update`.
    """

    def __init__(
        self,
        actor_critic: HacActorCritic,
        config: PPOConfig | None = None,
        device: torch.device | str = "cpu",
    ) -> None:
        self.config = config if config is not None else PPOConfig()
        if not isinstance(self.config, PPOConfig):
            raise ConfigError(f"PPO needs a PPOConfig, got {type(self.config)}")
        self.device = torch.device(device)
        self.actor_critic = actor_critic
        self.learning_rate = float(self.config.learning_rate)
        # fused: one kernel over all parameters instead of a Python loop per tensor
        # (CPU and CUDA; the same update rule). Kept through load_state_dict.
        self._fused = self.device.type in ("cpu", "cuda")
        self.optimizer = torch.optim.Adam(
            self._param_groups(), lr=self.learning_rate, fused=self._fused or None
        )
        self.precision = resolve_precision(self.config.update_precision, self.device)
        self.parameters = list(actor_critic.parameters())

    def _param_groups(self) -> list[dict]:
        ac = self.actor_critic
        est_lr = self.config.estimator_learning_rate
        if est_lr is None:
            return [{"params": list(ac.parameters()), "adaptive": True}]
        est_modules = [ac.encoder, ac.force_head, ac.velocity_head, ac.decoder]
        est_ids = {id(p) for m in est_modules for p in m.parameters()}
        est = [p for p in ac.parameters() if id(p) in est_ids]
        rest = [p for p in ac.parameters() if id(p) not in est_ids]
        return [
            {"params": rest, "adaptive": True},
            {"params": est, "lr": float(est_lr), "adaptive": False},
        ]

    @torch.no_grad()
    def compute_returns(self, storage: RolloutStorage, last_critic_obs: torch.Tensor) -> None:
        """Evaluate V(last_critic_obs) [N] and fill the storage's advantages and returns."""
        last_values = self.actor_critic.evaluate(last_critic_obs)
        storage.compute_returns(
            last_values,
            self.config.gamma,
            self.config.lam,
            normalize_advantages=self.config.normalize_advantages,
        )

    _LOSS_KEYS = (
        "surrogate",
        "value",
        "entropy",
        "kl",
        "velocity_loss",
        "force_loss",
        "reconstruction_loss",
        "total",
    )

    def minibatch_losses(self, mb: MiniBatch) -> dict[str, torch.Tensor]:
        """The loss terms of one mini-batch at the current parameters (no step taken).

        Returns scalar tensors ``surrogate, value, entropy, kl, velocity_loss,
        force_loss, reconstruction_loss`` (unweighted supervised losses; an ablated
        head's is 0; ``kl`` without gradient) and ``total``, the weighted sum that
        :meth:`update` back-propagates. The networks run in :attr:`precision`; every
        term is float32.
        """
        cfg = self.config
        ac = self.actor_critic
        use_velocity = ac.config.use_velocity_head
        use_force = ac.config.use_force_head
        with torch.autocast(
            self.device.type, dtype=torch.bfloat16, enabled=self.precision == "bf16"
        ):
            est = ac.estimator_forward(mb.history)
            mean = ac.action_mean(mb.history[:, -1], est.latent)
            values = ac.evaluate(mb.critic_obs)
            decoded = ac.decode(est.latent)
        # Everything after the networks is float32 (a no-op in fp32).
        mean, values, decoded = mean.float(), values.float(), decoded.float()
        dist = Normal(mean, ac.action_std.expand_as(mean))
        log_probs = dist.log_prob(mb.actions).sum(dim=-1)
        entropy = dist.entropy().sum(dim=-1).mean()
        with torch.no_grad():
            kl = gaussian_kl(mb.old_mean, mb.old_std, dist.mean, dist.stddev).mean()
        surrogate = surrogate_loss(log_probs, mb.old_log_probs, mb.advantages, cfg.clip_param)
        v_loss = value_loss(
            values, mb.old_values, mb.returns, cfg.clip_param, cfg.use_clipped_value_loss
        )
        zero = torch.zeros((), device=values.device)
        velocity_loss = (
            squared_error(est.velocity_body.float(), mb.base_lin_vel_body) if use_velocity else zero
        )
        force_loss = (
            squared_error(est.force_scaled.float(), mb.force_body / ac.config.force_scale)
            if use_force
            else zero
        )
        with torch.no_grad():
            next_obs_target = ac.obs_normalizer(mb.next_obs)
        reconstruction_loss = squared_error(decoded, next_obs_target, mask=mb.next_obs_valid)
        total = (
            surrogate
            + cfg.value_loss_coef * v_loss
            - cfg.entropy_coef * entropy
            + (cfg.w_velocity if use_velocity else 0.0) * velocity_loss
            + (cfg.w_force if use_force else 0.0) * force_loss
            + cfg.w_reconstruction * reconstruction_loss
        )
        return {
            "surrogate": surrogate,
            "value": v_loss,
            "entropy": entropy,
            "kl": kl,
            "velocity_loss": velocity_loss,
            "force_loss": force_loss,
            "reconstruction_loss": reconstruction_loss,
            "total": total,
        }

    def update(self, storage: RolloutStorage) -> dict[str, float]:
        """Run the epochs of mini-batch updates over a full storage with returns computed.

        Does not clear the storage. Returns the mean over mini-batches of
        ``surrogate, value, entropy, kl, velocity_loss, force_loss,
        reconstruction_loss, total`` (:meth:`minibatch_losses`) and the final ``lr``.
        The KL-adaptive rate is set from each mini-batch's KL before its step.
        """
        cfg = self.config
        self.actor_critic.train()
        stats = self.optimize(
            storage.mini_batch_generator(cfg.num_mini_batches, cfg.num_learning_epochs),
            self.minibatch_losses,
            self._LOSS_KEYS,
        )
        logger.debug("PPO update: %s", stats)
        return stats

    def state_dict(self) -> dict[str, Any]:
        """Optimizer state, current learning rate and config (``weights_only`` loadable)."""
        return {
            "optimizer": self.optimizer.state_dict(),
            "learning_rate": self.learning_rate,
            "config": asdict(self.config),
            "precision": self.precision,  # what "auto" resolved to on this machine
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore optimizer and learning rate (the config is not replaced)."""
        for key in ("optimizer", "learning_rate"):
            if key not in state:
                raise ConfigError(f"PPO.load_state_dict: missing key {key!r}")
        saved_groups = len(state["optimizer"]["param_groups"])
        if saved_groups == len(self.optimizer.param_groups):
            self.optimizer.load_state_dict(state["optimizer"])
            for group in self.optimizer.param_groups:
                # A saved group brings its own implementation flags (an older checkpoint:
                # the per-tensor loop); this device's choice wins.
                group["fused"] = self._fused or None
                group["foreach"] = None
                if not group.get("adaptive", True):  # the config decides the fixed rate
                    group["lr"] = float(self.config.estimator_learning_rate)
        else:
            logger.warning(
                "optimizer saved with %d parameter groups, configured with %d "
                "(estimator_learning_rate changed): Adam's moments restart",
                saved_groups,
                len(self.optimizer.param_groups),
            )
        self._set_learning_rate(float(state["learning_rate"]))
