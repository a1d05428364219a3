"""The estimator encoder's cost in the PPO update: forward and backward of the encoder,
heads and actor on one mini-batch, per encoder and history length.

    python benchmarks/bench_encoder.py [--batch 6144] [--threads 2] [--repeats 5]

Prints one line per variant (median seconds per mini-batch) and the ratio to the
paper's MLP over 10 steps; ``--json F`` writes them.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import torch

from hybrid_hac.policy.networks import ActorCriticConfig, HacActorCritic

VARIANTS = {
    "mlp_10": {"history_len": 10, "encoder_type": "mlp", "encoder_hidden": (256, 128)},
    "mlp_50": {"history_len": 50, "encoder_type": "mlp", "encoder_hidden": (256, 128)},
    "conv1d_50_c16": {
        "history_len": 50,
        "encoder_type": "conv1d",
        "encoder_hidden": (128,),
        "conv_embed": 16,
        "conv_channels": (16, 16, 16),
    },
    "conv1d_50_c32": {"history_len": 50, "encoder_type": "conv1d", "encoder_hidden": (128,)},
}


def time_variant(sizes: dict, batch: int, repeats: int) -> float:
    cfg = ActorCriticConfig(
        obs_dim=71,
        critic_obs_dim=200,
        actor_hidden=(256, 128, 64),
        critic_hidden=(256, 128, 64),
        **sizes,
    )
    net = HacActorCritic(cfg)
    opt = torch.optim.Adam(net.parameters())
    history = torch.randn(batch, cfg.history_len, cfg.obs_dim)
    times = []
    for _ in range(repeats + 1):
        t0 = time.perf_counter()
        out = net.estimator_forward(history)
        mean = net.action_mean(history[:, -1], out.latent)
        loss = out.latent.square().mean() + mean.square().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        times.append(time.perf_counter() - t0)
    return statistics.median(times[1:])  # the first call warms the kernels


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=6144, help="mini-batch (24 576 / 4)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    res = {k: time_variant(v, args.batch, args.repeats) for k, v in VARIANTS.items()}
    base = res["mlp_10"]
    for k, v in res.items():
        print(f"encoder_step_s {k}={v:.3f} ratio_to_mlp_10={v / base:.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"args": vars(args), "seconds": res}, f, indent=2)


if __name__ == "__main__":
    main()
