"""Environment throughput against bare MuJoCo stepping of the same models.

With N robots on the mixed terrain, all randomization and disturbances on, and
random actions, this measures policy steps per second of ``LocomotionEnv.step`` and,
in the same run, raw physics steps per second of the SAME robot models (same
per-robot parameters and height fields, same states, same thread count, the same
kind of random joint targets held for each policy period) stepped by
``mujoco.rollout`` with no Python work between physics steps: one rollout call of
``steps x decimation`` physics steps per robot, the fastest bare stepping. The two are
measured in alternating rounds and compared by their medians, so a shared, noisy
machine affects both alike.

    python benchmarks/bench_env.py --num-envs 1024 [--backend mujoco] [--json out.json]

Last line: ``env_vs_raw_physics_ratio=<x>`` with
x = (env policy steps/s x decimation) / (raw physics steps/s).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

import numpy as np


def _memory_for(num_envs: int) -> float:
    """Peak RSS [GB] of a fresh process that builds and steps ``num_envs`` robots."""
    code = (
        "import resource, numpy as np\n"
        "from hybrid_hac.sim import EnvConfig, LocomotionEnv\n"
        f"env = LocomotionEnv(EnvConfig(num_envs={num_envs}), seed=0)\n"
        "env.reset()\n"
        "for _ in range(5): env.step(np.zeros((env.num_envs, 12)))\n"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return int(out.stdout.strip().splitlines()[-1]) / 1024**2


def main() -> None:
    from hybrid_hac.sim import EnvConfig, LocomotionEnv

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--num-envs", type=int, default=1024)
    ap.add_argument("--threads", type=int, default=0, help="0 = all cores")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=20, help="policy steps per env round")
    ap.add_argument("--backend", default="mujoco", choices=["mujoco", "warp"])
    ap.add_argument("--warp-device", default="cuda", choices=["cuda", "cpu"])
    ap.add_argument("--memory-envs", type=int, default=4096, help="0 to skip")
    ap.add_argument("--json", help="write the results here")
    args = ap.parse_args()

    cfg = EnvConfig(
        num_envs=args.num_envs,
        num_threads=args.threads,
        backend=args.backend,
        warp_device=args.warp_device,
    )
    env = LocomotionEnv(cfg, seed=0)
    env.reset()
    rng = np.random.default_rng(0)
    n = env.num_envs
    for _ in range(10):  # warm up, let robots settle into varied states
        env.step(rng.uniform(-1, 1, (n, 12)))

    dec = cfg.decimation
    raw_nstep = args.steps * dec
    # The same kind of input as the env's random actions: a random target per robot
    # and policy step, held for the `decimation` physics steps.
    control = np.zeros((n, raw_nstep, env.sl.ncontrol))
    targets = env.robot.default_joint_pos + cfg.action_scale * rng.uniform(
        -1, 1, (n, args.steps, 1, 12)
    )
    control[:, :, env.sl.ctrl] = np.broadcast_to(targets, (n, args.steps, dec, 12)).reshape(
        n, raw_nstep, 12
    )
    env_rates, raw_rates = [], []
    for _ in range(args.rounds):
        acts = rng.uniform(-1, 1, (args.steps, n, 12))
        t0 = time.perf_counter()
        for a in acts:
            env.step(a)
        env_rates.append(args.steps * n / (time.perf_counter() - t0))
        state0 = env.state.copy()
        t0 = time.perf_counter()
        env.backend.step(state0, control)
        raw_rates.append(raw_nstep * n / (time.perf_counter() - t0))
    env_sps = float(np.median(env_rates))
    raw_pps = float(np.median(raw_rates))
    ratio = env_sps * dec / raw_pps
    mem = _memory_for(args.memory_envs) if args.memory_envs else float("nan")
    res = {
        "num_envs": n,
        "threads": env.backend.num_threads if hasattr(env.backend, "num_threads") else args.threads,
        "backend": args.backend,
        "cpu_count": os.cpu_count(),
        "env_policy_steps_per_s": env_sps,
        "env_physics_steps_per_s": env_sps * dec,
        "raw_physics_steps_per_s": raw_pps,
        "env_rounds": env_rates,
        "raw_rounds": raw_rates,
        "memory_gb_at": {str(args.memory_envs): mem},
        "self_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2,
        "env_vs_raw_physics_ratio": ratio,
    }
    print(f"| quantity ({n} robots, mixed terrain, all randomization, {args.backend}) | value |")
    print("| --- | --- |")
    print(f"| env policy steps/s (median of {args.rounds}) | {env_sps:,.0f} |")
    print(f"| env physics steps/s (x{dec}) | {env_sps * dec:,.0f} |")
    print(f"| raw mujoco.rollout physics steps/s | {raw_pps:,.0f} |")
    print(f"| peak memory with {args.memory_envs} robots [GB] | {mem:.2f} |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)
    env.close()
    print(f"env_vs_raw_physics_ratio={ratio:.3f}")


if __name__ == "__main__":
    main()
