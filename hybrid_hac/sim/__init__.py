"""Batched MuJoCo simulation: the locomotion environment and its parts."""

from hybrid_hac._lazy import lazy_exports

__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "CommandConfig": "config",
        "DisturbanceConfig": "config",
        "DomainRandConfig": "config",
        "EnvConfig": "config",
        "NoiseConfig": "config",
        "RewardConfig": "config",
        "TerrainConfig": "config",
        "DisturbanceScript": "disturbances",
        "ForceSegment": "disturbances",
        "Impulse": "disturbances",
        "LocomotionEnv": "env",
        "StepTruth": "env",
    },
)

__all__ = [
    "CommandConfig",
    "DisturbanceConfig",
    "DisturbanceScript",
    "DomainRandConfig",
    "EnvConfig",
    "ForceSegment",
    "Impulse",
    "LocomotionEnv",
    "NoiseConfig",
    "RewardConfig",
    "StepTruth",
    "TerrainConfig",
]
