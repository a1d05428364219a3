"""The DCC-style baseline: its preset, its loss, its network and its controller."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from hybrid_hac.config import from_dict, replace, to_dict
from hybrid_hac.errors import CheckpointError
from hybrid_hac.eval import load_scenario, make_controller, run_scenario
from hybrid_hac.policy.checkpoint import load_checkpoint, save_checkpoint
from hybrid_hac.rl.presets import preset_path
from hybrid_hac.rl.train import LowLevelConfig, NetworkConfig, build_actor_critic, train_low


def _preset(name: str) -> LowLevelConfig:
    with preset_path(name).open("rb") as f:
        return from_dict(LowLevelConfig, tomllib.load(f))


def test_the_preset_is_dcc_on_the_from_scratch_hac_budget_and_seed():
    dcc, hac = _preset("dcc"), _preset("hac_low_scratch")
    assert dcc.env.recovery.enabled and dcc.env.recovery.recovery_time == 1.0
    assert not hac.env.recovery.enabled
    assert dcc.env.history_length == 2 and hac.env.history_length == 10
    assert dcc.ablation == "no-force" and dcc.ppo.w_reconstruction == 0.0
    # same budget, seed, randomization, disturbances, rewards and PPO schedule
    assert dcc.total_samples == hac.total_samples and dcc.seed == hac.seed
    for part in ("domain_rand", "disturbances", "rewards", "terrain", "commands", "noise"):
        assert getattr(dcc.env, part) == getattr(hac.env, part), part
    # and the same critic input (the force history is not the policy's 2 steps)
    assert dcc.env.critic_layout() == hac.env.critic_layout()
    assert replace(dcc.ppo, w_reconstruction=0.02) == hac.ppo


def test_the_network_is_dccs_256_128_64_actor_over_two_steps():
    cfg = _preset("dcc")
    ac = build_actor_critic(cfg, (71, 200, cfg.env.history_length, 12))
    assert ac.history_shape == (2, 71)
    linears = [m for m in ac.actor if hasattr(m, "weight")]
    assert [tuple(m.weight.shape) for m in linears] == [
        (256, 71 + ac.latent_size),
        (128, 256),
        (64, 128),
        (12, 64),
    ]
    # the encoder reads both steps
    assert ac.encoder[0].weight.shape[1] == 2 * 71


def test_one_iteration_trains_velocity_not_force_nor_decoder(tmp_path):
    cfg = _preset("dcc")
    cfg = replace(
        cfg,
        env=replace(cfg.env, num_envs=8, num_threads=1),
        network=NetworkConfig(
            encoder_hidden=(32,), actor_hidden=(32,), critic_hidden=(32,), decoder_hidden=(16,)
        ),
        num_steps_per_env=8,
        total_samples=64,
        torch_threads=1,
        checkpoint_interval_s=1e9,
    )
    ckpt = load_checkpoint(train_low(cfg, tmp_path, progress=False))
    m = ckpt["metrics"]
    assert m["loss/force_loss"] == 0.0 and m["loss/velocity_loss"] > 0.0
    p = cfg.ppo
    # the total is PPO plus the velocity term only (means of a linear combination)
    expect = (
        m["loss/surrogate"]
        + p.value_loss_coef * m["loss/value"]
        - p.entropy_coef * m["loss/entropy"]
        + p.w_velocity * m["loss/velocity_loss"]
    )
    assert m["loss/total"] == pytest.approx(expect, rel=1e-5, abs=1e-6)
    assert "recovery" in ckpt["env"]


def test_the_dcc_controller_runs_a_scenario_and_reports_no_force(tmp_path):
    cfg = _preset("dcc")
    ac = build_actor_critic(cfg, (71, cfg.env.critic_layout().size, 2, 12))
    from hybrid_hac.policy.layouts import policy_layout

    path = tmp_path / "dcc.pt"
    save_checkpoint(
        {
            "stage": "low",
            "config": to_dict(cfg),
            "layouts": {
                "policy": policy_layout().signature(),
                "critic": cfg.env.critic_layout().signature(),
            },
            "model": ac.state_dict(),
        },
        path,
    )
    sc = replace(load_scenario("table2-constant"), episode_length=0.2, num_threads=1)
    report = run_scenario(
        sc, ["dcc"], tmp_path / "out", num_envs=2, plots=False, baselines={"dcc": path}
    )
    assert set(report["controllers"]) == {"dcc"}
    series = np.load(report["files"]["series_dcc"])
    assert np.isnan(series["est_force_learned_body"]).all()
    assert np.isfinite(series["est_velocity_learned_body"]).all()


def test_a_missing_dcc_checkpoint_names_the_preset(tmp_path):
    with pytest.raises(CheckpointError, match="--config dcc"):
        make_controller(
            "dcc", load_scenario("table2-constant"), baselines={"dcc": tmp_path / "no.pt"}
        )
