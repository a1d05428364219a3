"""The trainer: resume continues the same run; checkpoints survive SIGKILL; layouts."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
import torch

from hybrid_hac.errors import CheckpointError
from hybrid_hac.policy.checkpoint import check_layout, load_checkpoint, save_checkpoint
from hybrid_hac.rl.train import LowLevelConfig, NetworkConfig, load_low_level_policy, train_low
from hybrid_hac.sim import EnvConfig


def _tiny(samples: int) -> LowLevelConfig:
    return LowLevelConfig(
        env=EnvConfig(num_envs=8, num_threads=1),
        network=NetworkConfig(
            encoder_hidden=(32,), actor_hidden=(32,), critic_hidden=(32,), decoder_hidden=(16,)
        ),
        num_steps_per_env=8,
        total_samples=samples,
        seed=3,
        torch_threads=1,
        checkpoint_interval_s=1e9,
    )


def test_resume_gives_the_same_next_iteration(tmp_path):
    per_iter = 8 * 8
    straight = train_low(_tiny(3 * per_iter), tmp_path / "a", progress=False)
    first = train_low(_tiny(2 * per_iter), tmp_path / "b", progress=False)
    resumed = train_low(_tiny(3 * per_iter), tmp_path / "b2", resume=first, progress=False)
    a = load_checkpoint(straight)
    b = load_checkpoint(resumed)
    assert a["iteration"] == b["iteration"] == 3
    assert a["samples"] == b["samples"] == 3 * per_iter
    for k, v in a["model"].items():
        torch.testing.assert_close(b["model"][k], v, rtol=0, atol=0, msg=k)
    assert a["metrics"]["loss/surrogate"] == b["metrics"]["loss/surrogate"]
    # and the environment continued from the same state
    torch.testing.assert_close(b["env"]["arrays"]["state"], a["env"]["arrays"]["state"])
    # the per-iteration metrics went on across the resume, equal to the straight run's
    for ck in (a, b):
        assert ck["metric_log"]["samples"].tolist() == [per_iter, 2 * per_iter, 3 * per_iter]
    torch.testing.assert_close(
        b["metric_log"]["values"]["loss/surrogate"], a["metric_log"]["values"]["loss/surrogate"]
    )
    # a deployable export leaves them out
    from hybrid_hac.rl.train import policy_checkpoint

    out = load_checkpoint(policy_checkpoint(straight, tmp_path / "deploy.pt"))
    assert "metric_log" not in out and "model" in out


def test_sigkill_mid_checkpoint_leaves_the_previous_one_loadable(tmp_path):
    path = tmp_path / "checkpoint.pt"
    save_checkpoint({"stage": "low", "marker": 1, "blob": torch.zeros(10)}, path)
    code = (
        "import sys, torch\n"
        "from hybrid_hac.policy.checkpoint import save_checkpoint\n"
        "blob = torch.ones(20_000_000)\n"
        "print('ready', flush=True)\n"
        "i = 2\n"
        "while True:\n"
        f"    save_checkpoint({{'stage': 'low', 'marker': i, 'blob': blob}}, {str(path)!r})\n"
        "    i += 1\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    time.sleep(0.4)  # mid-way through writing an 80 MB checkpoint
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    ckpt = load_checkpoint(path)  # whatever was last complete
    assert ckpt["stage"] == "low" and ckpt["marker"] >= 1
    n = ckpt["blob"].numel()
    assert n in (10, 20_000_000)


def test_checkpoint_with_another_layout_is_refused(tmp_path):
    from hybrid_hac.config import to_dict
    from hybrid_hac.policy.layouts import policy_layout

    path = tmp_path / "c.pt"
    sig = policy_layout().signature().replace("joint_pos=12", "joint_pos=11")
    save_checkpoint(
        {
            "stage": "low",
            "config": to_dict(LowLevelConfig()),
            "model": {},
            "layouts": {"policy": sig + ",foot_forces=12"},
        },
        path,
    )
    ckpt = load_checkpoint(path)
    with pytest.raises(CheckpointError, match=r"part 'joint_pos' has size 11, expected 12"):
        check_layout(ckpt, "policy", policy_layout().signature(), str(path))
    with pytest.raises(CheckpointError, match=r"unexpected part 'foot_forces'"):
        load_low_level_policy(path)


def test_not_a_checkpoint(tmp_path):
    bad = tmp_path / "x.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="is not a readable hybrid_hac checkpoint"):
        load_checkpoint(bad)
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")
    other = tmp_path / "high.pt"
    save_checkpoint({"stage": "high"}, other)
    assert load_checkpoint(other, "high")["stage"] == "high"
    with pytest.raises(CheckpointError, match="is a 'high' checkpoint, not 'low'"):
        load_checkpoint(other, "low")
    with pytest.raises(CheckpointError, match="is a 'high' checkpoint, not 'low'"):
        load_low_level_policy(other)


def test_switch_ablation_continues_the_run_with_the_head_frozen_and_zeroed(tmp_path):
    """The fine-tuning ablation: a full run's state, the force head switched off, one
    more iteration: the count goes on, the head's weights stay exactly as they were
    (no gradient reaches them), every other part trains, and the estimate is zero."""
    from hybrid_hac.rl.train import switch_ablation

    per_iter = 8 * 8
    first = train_low(_tiny(per_iter), tmp_path / "a", progress=False)
    dst = tmp_path / "b" / "checkpoint.pt"
    dst.parent.mkdir()
    prov = switch_ablation(first, "no-force", dst)
    assert prov == {
        "path": str(first),
        "samples": per_iter,
        "iteration": 1,
        "from_ablation": "full",
    }
    resumed = train_low(_tiny(2 * per_iter), tmp_path / "b", resume=dst, progress=False)
    a, b = load_checkpoint(first), load_checkpoint(resumed)
    assert b["config"]["ablation"] == "no-force" and b["samples"] == 2 * per_iter
    heads = [k for k in a["model"] if k.startswith("force_head.")]
    assert heads
    for k in heads:
        torch.testing.assert_close(b["model"][k], a["model"][k], rtol=0, atol=0, msg=k)
    for k in ("velocity_head.0.weight", "encoder.0.weight", "actor.0.weight"):
        assert not torch.equal(b["model"][k], a["model"][k]), k
    ac, cfg, _ = load_low_level_policy(resumed)
    _, f_hat, _ = ac.estimate(torch.randn(4, *ac.history_shape))
    assert cfg.ablation == "no-force" and torch.equal(f_hat, torch.zeros(4, 3))
    with pytest.raises(ValueError, match="variant must be one of"):
        switch_ablation(first, "no-head", tmp_path / "c.pt")
    policy = tmp_path / "policy.pt"
    from hybrid_hac.rl.train import policy_checkpoint

    policy_checkpoint(first, policy)
    with pytest.raises(CheckpointError, match="not a training state"):
        switch_ablation(policy, "no-vel", tmp_path / "d.pt")


def test_warm_start_keeps_the_policy_and_the_value_and_adds_critic_inputs(tmp_path):
    """A run with actuator randomization begun from a run without it: every policy
    weight is the source's; the critic reads the 8 new inputs with zero weight, so its
    value of this run's first observation equals the source critic's value of the same
    observation without them (independent: the source network on the shorter input);
    the curricula and the learning rate come along, the sample count does not; a
    source whose encoder reads another history is refused, naming the tensor."""
    import dataclasses

    import numpy as np

    from hybrid_hac.rl.train import _Run, build_actor_critic
    from hybrid_hac.sim.config import ActuatorRandConfig, DomainRandConfig

    src_path = train_low(_tiny(64), tmp_path / "src", progress=False)
    src = load_checkpoint(src_path)
    src_cfg = _tiny(64)
    cfg = dataclasses.replace(
        src_cfg,
        env=dataclasses.replace(
            src_cfg.env, domain_rand=DomainRandConfig(actuator=ActuatorRandConfig(enabled=True))
        ),
    )
    run = _Run(cfg, tmp_path / "dst")
    prov = run.warm_start(src, str(src_path))
    assert prov["new_critic_parts"] == ["actuator_params"] and prov["samples"] == 64
    assert run.samples == 0 and run.ppo.learning_rate == src["ppo"]["learning_rate"]
    state = run.ac.state_dict()
    for k, v in src["model"].items():
        if not (k.startswith("critic.0.") or k.startswith("critic_obs_normalizer")):
            torch.testing.assert_close(state[k], v, rtol=0, atol=0, msg=k)
    lay = run.env.critic_obs_layout
    new = lay.slice("actuator_params")
    assert torch.all(state["critic.0.weight"][:, new] == 0)
    crit = run.obs["critic"]
    keep = np.r_[0 : new.start, new.stop : lay.size]
    src_ac = build_actor_critic(src_cfg, (71, len(keep), 10, 12))
    src_ac.load_state_dict(src["model"])
    src_ac.eval()
    run.ac.eval()
    with torch.no_grad():
        v_new = run.ac.evaluate(torch.from_numpy(crit))
        v_src = src_ac.evaluate(torch.from_numpy(np.ascontiguousarray(crit[:, keep])))
    torch.testing.assert_close(v_new, v_src, rtol=1e-5, atol=1e-5)
    env_src = src["env"]
    np.testing.assert_array_equal(
        run.env.terrain_curriculum.levels, env_src["terrain_curriculum"]["levels"].numpy()
    )
    other = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, history_length=5))
    with pytest.raises(CheckpointError, match=r"encoder\.0\.weight has shape \(32, 710\)"):
        _Run(other, tmp_path / "x").warm_start(src, str(src_path))


def test_the_progress_bar_fields_are_written_once_for_both_stages():
    from hybrid_hac.rl.driver import _postfix

    m = {
        "perf/samples_per_s": 2950.4,
        "train/mean_reward_per_s": 1.43217,
        "episode/terrain_level": 4.567,
        "train/compliance_reward": -0.12345,
    }
    assert _postfix(m, {"terrain": "episode/terrain_level", "vx": "episode/max_command_vx"}) == {
        "sps": "2950",
        "rew": "1.432",
        "terrain": "4.57",
        "vx": "nan",
    }
    assert _postfix(m, {"comp": "train/compliance_reward"})["comp"] == "-0.123"


def test_episode_metrics_average_each_key_over_the_summaries_that_have_it():
    from hybrid_hac.rl.driver import episode_metrics

    out = episode_metrics([{"a": 1.0, "b": 2.0}, {"a": 3.0}, {"a": 5.0, "b": 4.0}])
    assert out == {"episode/a": 3.0, "episode/b": 3.0}
    assert episode_metrics([]) == {}
