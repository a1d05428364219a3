"""Fixtures shared across the test folders."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture
def one_torch_thread():
    """One torch thread and a fixed seed for the test.

    One thread: the tensors of the network and PPO tests are tiny, and with two threads
    on a 2-core machine that is busy elsewhere OpenMP's spinning makes the learning test
    10x slower.
    """
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    yield
    torch.set_num_threads(previous)


@pytest.fixture(scope="session")
def tiny_paloco():
    """``make(stage, budget=320, num_envs=4) -> PaLocoTrainConfig``: the PA-LOCO trainer
    with networks a few units wide, 8 steps per robot (``num_envs * 8`` samples per
    iteration), the default 50-step history and 10 force entries, one thread."""
    from hybrid_hac.config import replace
    from hybrid_hac.policy.paloco import PaLocoConfig
    from hybrid_hac.rl.paloco_train import PaLocoTrainConfig

    net = PaLocoConfig(
        critic_signature="",
        terrain_hidden=(16,),
        extrinsic_hidden=(8,),
        force_hidden=(8,),
        actor_hidden=(32,),
        critic_hidden=(32,),
        student_hidden=(64,),
        residual_hidden=(16,),
    )

    def make(stage: str, budget: int = 320, num_envs: int = 4) -> PaLocoTrainConfig:
        default = PaLocoTrainConfig()
        return replace(
            default,
            env=replace(default.env, num_envs=num_envs, num_threads=1),
            network=net,
            stage=stage,
            budget=budget,
            num_steps_per_env=8,
            torch_threads=1,
            checkpoint_interval_s=1e9,
        )

    return make
