"""End-to-end stage-one training throughput, and env-only throughput in the same run.

    python benchmarks/bench_train.py --num-envs 1024 --iterations 4 [--json out.json]
        [--friction-cone elliptic|pyramidal]

Training samples/s count every robot-step of an iteration (rollout with policy
inference, storage, normalizer updates, then the PPO + L_sup update) over its wall
time. Env-only samples/s step the same environment with random actions and no torch.
Medians over the iterations (the first, a warm-up, is dropped).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


def main() -> None:
    from hybrid_hac.rl.train import LowLevelConfig, _Run
    from hybrid_hac.robot import FRICTION_CONES
    from hybrid_hac.sim import EnvConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--num-envs", type=int, default=1024)
    ap.add_argument("--iterations", type=int, default=4)
    ap.add_argument("--torch-threads", type=int, default=2)
    ap.add_argument("--backend", default="mujoco", choices=["mujoco", "warp"])
    ap.add_argument("--warp-device", default="cuda", choices=["cuda", "cpu"])
    ap.add_argument(
        "--update-precision",
        default="auto",
        choices=["auto", "bf16", "fp32"],
        help="PPOConfig.update_precision (auto: bf16 on a CPU with AMX)",
    )
    ap.add_argument(
        "--friction-cone",
        default="elliptic",
        choices=tuple(FRICTION_CONES),
        help="EnvConfig.friction_cone (pyramidal: the default before 2026-12-18)",
    )
    ap.add_argument("--json")
    args = ap.parse_args()
    torch.set_num_threads(args.torch_threads)
    cfg = LowLevelConfig(
        env=EnvConfig(
            num_envs=args.num_envs,
            backend=args.backend,
            warp_device=args.warp_device,
            friction_cone=args.friction_cone,
        ),
        torch_threads=args.torch_threads,
        ppo=dataclasses.replace(LowLevelConfig().ppo, update_precision=args.update_precision),
    )
    run = _Run(cfg, Path(tempfile.mkdtemp()))
    train, roll, upd = [], [], []
    for i in range(args.iterations + 1):
        m = run.iterate()
        if i:
            train.append(m["perf/samples_per_s"])
            roll.append(m["perf/rollout_s"])
            upd.append(m["perf/update_s"])
    env = run.env
    rng = np.random.default_rng(0)
    steps = cfg.num_steps_per_env
    env_rates = []
    for _ in range(args.iterations):
        acts = rng.uniform(-1, 1, (steps, env.num_envs, 12))
        t0 = time.perf_counter()
        for a in acts:
            env.step(a)
        env_rates.append(steps * env.num_envs / (time.perf_counter() - t0))
    res = {
        "num_envs": args.num_envs,
        "update_precision": run.ppo.precision,
        "friction_cone": args.friction_cone,
        "samples_per_iteration": steps * args.num_envs,
        "train_samples_per_s": float(np.median(train)),
        "env_only_samples_per_s": float(np.median(env_rates)),
        "rollout_s": float(np.median(roll)),
        "update_s": float(np.median(upd)),
        "train_rounds": train,
        "env_rounds": env_rates,
    }
    print(f"| quantity ({args.num_envs} robots, {steps} steps/robot/iteration) | value |")
    print("| --- | --- |")
    tr = res["train_samples_per_s"]
    print(f"| training samples/s (rollout + PPO/L_sup update) | {tr:,.0f} |")
    print(f"| env-only samples/s (random actions) | {res['env_only_samples_per_s']:,.0f} |")
    print(f"| rollout time per iteration [s] | {res['rollout_s']:.2f} |")
    print(f"| update time per iteration [s] | {res['update_s']:.2f} |")
    print(f"| update precision | {run.ppo.precision} |")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2))
    env.close()
    print(f"train_samples_per_s={res['train_samples_per_s']:.0f}")
    print(f"env_only_samples_per_s={res['env_only_samples_per_s']:.0f}")
    ratio = res["train_samples_per_s"] / res["env_only_samples_per_s"]
    print(f"train_vs_env_only_ratio={ratio:.3f}")


if __name__ == "__main__":
    main()
