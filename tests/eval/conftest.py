"""Fixtures of the evaluation tests."""

from __future__ import annotations

import pytest
import torch

from hybrid_hac.config import to_dict
from hybrid_hac.policy.checkpoint import save_checkpoint
from hybrid_hac.policy.layouts import critic_layout, policy_layout
from hybrid_hac.rl.train import LowLevelConfig, build_actor_critic


@pytest.fixture(scope="session")
def random_low_checkpoint(tmp_path_factory):
    """A low-level checkpoint of the default layout with random, quiet weights (its
    actions are small: the robot stands a little longer than with plain random ones)."""
    path = tmp_path_factory.mktemp("random_low") / "low.pt"
    torch.manual_seed(0)
    cfg = LowLevelConfig()
    pol = policy_layout()
    n_scan = len(cfg.env.height_scan_x) * len(cfg.env.height_scan_y)
    crit = critic_layout(12, cfg.env.history_length, n_scan)
    ac = build_actor_critic(cfg, (pol.size, crit.size, cfg.env.history_length, 12))
    with torch.no_grad():
        ac.actor[-1].weight.mul_(0.01)
    save_checkpoint(
        {
            "stage": "low",
            "config": to_dict(cfg),
            "layouts": {"policy": pol.signature(), "critic": crit.signature()},
            "model": ac.state_dict(),
        },
        path,
    )
    return path
