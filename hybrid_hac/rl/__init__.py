"""Reinforcement learning for HAC-LOCO: PPO with the supervised loss, the two training
stages.

The networks are inference code and live in :mod:`hybrid_hac.policy.networks`
(:class:`~hybrid_hac.policy.networks.HacActorCritic`: encoder, force/velocity heads,
decoder, actor, asymmetric critic); :mod:`hybrid_hac.rl.ppo` holds :class:`PPO`,
:class:`RolloutStorage` and the pure loss/GAE functions, :mod:`hybrid_hac.rl.train`
stage one and :mod:`hybrid_hac.rl.high_level_train` stage two.
"""

from hybrid_hac._lazy import lazy_exports

__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "PPO": "ppo",
        "MiniBatch": "ppo",
        "PPOConfig": "ppo",
        "RolloutStorage": "ppo",
        "adapt_learning_rate": "ppo",
        "bootstrap_time_outs": "ppo",
        "compute_gae": "ppo",
        "gaussian_kl": "ppo",
        "squared_error": "ppo",
        "surrogate_loss": "ppo",
        "value_loss": "ppo",
        "ABLATIONS": "train",
        "LowLevelConfig": "train",
        "NetworkConfig": "train",
        "build_actor_critic": "train",
        "load_low_level_policy": "train",
        "train_low": "train",
    },
)

__all__ = [
    # --- PPO ---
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
    # --- training loop ---
    "ABLATIONS",
    "LowLevelConfig",
    "NetworkConfig",
    "build_actor_critic",
    "load_low_level_policy",
    "train_low",
]
