"""Reinforcement learning for HAC-LOCO: networks, PPO with the supervised loss, training.

The low-level (stage one) learning core lives in :mod:`hybrid_hac.rl.networks`
(:class:`HacActorCritic`: encoder, force/velocity heads, decoder, actor, asymmetric
critic) and :mod:`hybrid_hac.rl.ppo` (:class:`PPO`, :class:`RolloutStorage`, and the
pure loss/GAE functions).
"""

# --- learning core: networks and PPO (hybrid_hac.rl.networks, hybrid_hac.rl.ppo) ---
from hybrid_hac.rl.networks import (
    ActorCriticConfig,
    EmpiricalNormalizer,
    EstimatorOutput,
    HacActorCritic,
    build_mlp,
)
from hybrid_hac.rl.ppo import (
    PPO,
    MiniBatch,
    PPOConfig,
    RolloutStorage,
    adapt_learning_rate,
    bootstrap_time_outs,
    compute_gae,
    gaussian_kl,
    squared_error,
    surrogate_loss,
    value_loss,
)

# --- end learning core imports ---
from hybrid_hac.rl.train import (
    ABLATIONS,
    LowLevelConfig,
    NetworkConfig,
    build_actor_critic,
    load_low_level_policy,
    train_low,
)

__all__ = [
    # --- learning core (networks, PPO) ---
    "ActorCriticConfig",
    "EmpiricalNormalizer",
    "EstimatorOutput",
    "HacActorCritic",
    "build_mlp",
    "PPO",
    "PPOConfig",
    "MiniBatch",
    "RolloutStorage",
    "adapt_learning_rate",
    "bootstrap_time_outs",
    "compute_gae",
    "gaussian_kl",
    "squared_error",
    "surrogate_loss",
    "value_loss",
    # --- end learning core ---
    # --- training loop ---
    "ABLATIONS",
    "LowLevelConfig",
    "NetworkConfig",
    "build_actor_critic",
    "load_low_level_policy",
    "train_low",
]
