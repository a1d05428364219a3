"""Data-parallel training (gloo on CPU): two ranks update like one process on their
concatenated batch, and a run started on two ranks resumes on one."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import torch

from hybrid_hac.policy.checkpoint import load_checkpoint

pytestmark = pytest.mark.skipif(
    not torch.distributed.is_available(), reason="torch built without torch.distributed"
)

# One update of the low-level PPO on T steps x N robots per rank. The single process
# gets both ranks' robots side by side (2N); one mini-batch per epoch, so each rank's
# mini-batch is half of the single process's and the mean losses agree. Every next
# observation is valid here: the reconstruction loss is a mean over the valid ones, and
# the ranks' means are averaged with equal weights (as RSL-RL's are), which is the
# concatenated mean only where the ranks have as many valid samples.
WORKER = textwrap.dedent(
    """
    import os, sys
    import numpy as np, torch
    from hybrid_hac.policy.networks import ActorCriticConfig, HacActorCritic
    from hybrid_hac.rl import distributed
    from hybrid_hac.rl.ppo import PPO, PPOConfig, RolloutStorage

    T, N, H, OBS, CRITIC, A = 4, 6, 3, 5, 7, 2
    mode, out = sys.argv[1], sys.argv[2]
    torch.set_num_threads(1)
    rank, world = distributed.setup()

    def data(seed):
        g = torch.Generator().manual_seed(seed)
        return {
            "history": torch.randn(T, N, H, OBS, generator=g),
            "critic_obs": torch.randn(T, N, CRITIC, generator=g),
            "noise": torch.randn(T, N, A, generator=g),
            "rewards": torch.randn(T, N, generator=g),
            "dones": torch.rand(T, N, generator=g) < 0.15,
            "vel": torch.randn(T, N, 3, generator=g),
            "force": 20.0 * torch.randn(T, N, 3, generator=g),
            "next_obs": torch.randn(T, N, OBS, generator=g),
            "last_critic": torch.randn(N, CRITIC, generator=g),
        }

    if mode == "single":
        parts = [data(100), data(101)]
        d = {k: torch.cat([p[k] for p in parts], dim=1 if k != "last_critic" else 0)
             for k in parts[0]}
        n = 2 * N
    else:
        d, n = data(100 + rank), N
    torch.manual_seed(1 + 7 * rank)  # different initial weights: rank 0's are broadcast
    ac = HacActorCritic(ActorCriticConfig(
        obs_dim=OBS, critic_obs_dim=CRITIC, history_len=H, num_actions=A,
        encoder_hidden=(16,), latent_dim=4, head_hidden=(8,), decoder_hidden=(8,),
        actor_hidden=(16,), critic_hidden=(16,)))
    if mode == "single":
        torch.manual_seed(1)
        ac = HacActorCritic(ac.config)
    distributed.broadcast_parameters(ac)
    ppo = PPO(ac, PPOConfig(num_learning_epochs=2, num_mini_batches=1, desired_kl=1e-4,
                            update_precision="fp32"))
    st = RolloutStorage(T, n, (H, OBS), CRITIC, A, seed=5 + rank)
    ac.train()
    for t in range(T):
        with torch.no_grad():
            latent = ac.latent(d["history"][t])
            dist = ac.distribution(d["history"][t][:, -1], latent)
            actions = dist.mean + dist.stddev * d["noise"][t]
            values = ac.evaluate(d["critic_obs"][t])
        st.add(history=d["history"][t], critic_obs=d["critic_obs"][t], actions=actions,
               log_probs=dist.log_prob(actions).sum(-1), values=values,
               action_mean=dist.mean, action_std=dist.stddev, rewards=d["rewards"][t],
               dones=d["dones"][t], time_outs=torch.zeros(n, dtype=torch.bool),
               base_lin_vel_body=d["vel"][t], force_body=d["force"][t],
               next_obs=d["next_obs"][t], next_obs_valid=torch.ones(n, dtype=torch.bool))
        ac.update_normalizers(d["history"][t], d["critic_obs"][t])
    ppo.compute_returns(st, d["last_critic"])
    stats = ppo.update(st)
    if rank == 0:
        arrays = {f"p{i}": p.detach().numpy() for i, p in enumerate(ac.parameters())}
        arrays.update({f"b{i}": b.numpy() for i, b in enumerate(ac.buffers())})
        np.savez(out, lr=stats["lr"], **arrays)
    distributed.teardown()
    """
)

RESUME_WORKER = textwrap.dedent(
    """
    import sys, torch
    from hybrid_hac.rl import distributed
    from hybrid_hac.rl.train import LowLevelConfig, NetworkConfig, train_low
    from hybrid_hac.sim import EnvConfig

    distributed.setup()
    cfg = LowLevelConfig(
        env=EnvConfig(num_envs=4, num_threads=1),
        network=NetworkConfig(encoder_hidden=(32,), actor_hidden=(32,),
                              critic_hidden=(32,), decoder_hidden=(16,)),
        num_steps_per_env=4, total_samples=int(sys.argv[2]), seed=3, torch_threads=1,
        checkpoint_interval_s=1e9)
    train_low(cfg, sys.argv[1], progress=False)
    distributed.teardown()
    """
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _launch(code: str, args: list[str], world: int, tmp_path) -> None:
    """Run ``code`` as ``world`` ranks (the environment torchrun would set)."""
    script = tmp_path / "worker.py"
    script.write_text(code)
    port = str(_free_port())
    procs = []
    for r in range(world):
        env = {
            **os.environ,
            "RANK": str(r),
            "LOCAL_RANK": str(r),
            "WORLD_SIZE": str(world),
            "MASTER_ADDR": "127.0.0.1",
            "MASTER_PORT": port,
        }
        if world == 1:
            env["WORLD_SIZE"] = "1"
        procs.append(
            subprocess.Popen(
                [sys.executable, str(script), *args],
                env=env,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
            )
        )
    for p in procs:
        out, _ = p.communicate(timeout=300)
        assert p.returncode == 0, out


def test_two_ranks_update_like_one_process_on_the_concatenated_batch(tmp_path):
    _launch(WORKER, ["ddp", str(tmp_path / "ddp.npz")], 2, tmp_path)
    _launch(WORKER, ["single", str(tmp_path / "one.npz")], 1, tmp_path)
    ddp, one = np.load(tmp_path / "ddp.npz"), np.load(tmp_path / "one.npz")
    assert set(ddp.files) == set(one.files)
    # the adaptive rate moved (desired_kl is tiny) and the same way on both
    assert float(one["lr"]) != 1e-3 and float(ddp["lr"]) == pytest.approx(float(one["lr"]))
    for k in one.files:
        np.testing.assert_allclose(ddp[k], one[k], rtol=1e-4, atol=2e-6, err_msg=k)


def test_a_run_started_on_two_ranks_resumes_on_one(tmp_path):
    from hybrid_hac.rl.train import LowLevelConfig, NetworkConfig, train_low
    from hybrid_hac.sim import EnvConfig

    per_rank_iteration = 4 * 4
    _launch(RESUME_WORKER, [str(tmp_path / "two"), str(2 * 2 * per_rank_iteration)], 2, tmp_path)
    two = load_checkpoint(tmp_path / "two" / "checkpoint.pt")
    assert (two["iteration"], two["samples"]) == (2, 4 * per_rank_iteration)  # both ranks'
    cfg = LowLevelConfig(
        env=EnvConfig(num_envs=4, num_threads=1),
        network=NetworkConfig(
            encoder_hidden=(32,), actor_hidden=(32,), critic_hidden=(32,), decoder_hidden=(16,)
        ),
        num_steps_per_env=4,
        total_samples=5 * per_rank_iteration,
        seed=3,
        torch_threads=1,
        checkpoint_interval_s=1e9,
    )
    path = train_low(
        cfg, tmp_path / "one", resume=tmp_path / "two" / "checkpoint.pt", progress=False
    )
    one = load_checkpoint(path)
    assert (one["iteration"], one["samples"]) == (3, 5 * per_rank_iteration)
    changed = [k for k, v in one["model"].items() if not torch.equal(v, two["model"][k])]
    assert changed  # it trained on from the two ranks' weights
