"""Batched MuJoCo simulation: the locomotion environment and its parts."""

from hybrid_hac.sim.config import (
    CommandConfig,
    DisturbanceConfig,
    DomainRandConfig,
    EnvConfig,
    NoiseConfig,
    RewardConfig,
    TerrainConfig,
)
from hybrid_hac.sim.disturbances import DisturbanceScript, ForceSegment, Impulse
from hybrid_hac.sim.env import LocomotionEnv, StepTruth
from hybrid_hac.sim.observations import ObsLayout, critic_layout, policy_layout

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
    "ObsLayout",
    "RewardConfig",
    "StepTruth",
    "TerrainConfig",
    "critic_layout",
    "policy_layout",
]
