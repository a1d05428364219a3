"""Latency of one ``HybridController.step`` on one core, full stack.

Learned estimator and low-level policy, high-level residual policy, observer +
contact QP + velocity KF, supervisor, with torch limited to one thread. The samples
come from the standing Go1 in MuJoCo (recorded first, so the simulator is not timed).

    python benchmarks/bench_controller.py [--low go1_low] [--steps 2000] [--json out.json]

Targets: median <= 0.5 ms, p99 <= 2 ms.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--low", default="go1_low", help="low-level checkpoint (path or name)")
    ap.add_argument("--high", help="high-level checkpoint (default: random init, same layout)")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--json")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    import mujoco
    import torch

    torch.set_num_threads(1)
    from hybrid_hac.compliance.controller import (
        ControllerConfig,
        HybridController,
        align_with_high_level,
    )
    from hybrid_hac.compliance.residual_policy import (
        HighLevelActorCritic,
        HighLevelConfig,
        load_high_level_policy,
    )
    from hybrid_hac.compliance.supervisor import SupervisorConfig
    from hybrid_hac.policy.checkpoint import resolve_checkpoint as _resolve
    from hybrid_hac.policy.layouts import high_level_layout
    from hybrid_hac.rl.train import load_low_level_policy
    from hybrid_hac.robot import load_robot
    from hybrid_hac.sim.sampling import sample_from_mujoco

    robot = load_robot("go1")
    low, _, meta = load_low_level_policy(_resolve(args.low))
    cfg = ControllerConfig(supervisor=SupervisorConfig(max_identical_samples=None))
    conditioned = False
    if args.high:
        high, high_meta = load_high_level_policy(_resolve(args.high))
        conditioned = bool(high_meta.get("impedance_conditioned", False))
        cfg = align_with_high_level(cfg, high_meta, warn=False)
    else:
        lay = high_level_layout(low.latent_size)
        high = HighLevelActorCritic(HighLevelConfig(obs_dim=lay.size, critic_obs_dim=10))
    ctrl = HybridController(robot, low, high, cfg, conditioned)

    m = robot.mujoco_model()
    d = mujoco.MjData(m)
    d.qpos[:] = robot.default_mujoco_qpos()
    d.ctrl[:] = robot.default_joint_pos
    rng = np.random.default_rng(0)
    samples = []
    for k in range(args.steps + 100):
        d.ctrl[:] = robot.default_joint_pos + rng.normal(scale=0.02, size=12)
        for _ in range(4):
            mujoco.mj_step(m, d)
        mujoco.mj_forward(m, d)
        samples.append(sample_from_mujoco(robot, d, timestamp=k * 0.02))
    command = np.array([0.5, 0.0, 0.0])
    for s in samples[:100]:  # warm-up (and the supervisor's warm-up dwell)
        ctrl.step(s, command)
    times = np.empty(args.steps)
    modes = []
    for i, s in enumerate(samples[100:]):
        t0 = time.perf_counter()
        out = ctrl.step(s, command)
        times[i] = time.perf_counter() - t0
        modes.append(out.mode.value)
    med, p99 = np.median(times) * 1e3, np.percentile(times, 99) * 1e3
    # A fixed reference in the same run, so the figure can be read on a busy machine.
    import pinocchio as pin

    q = pin.neutral(robot.pin_model)
    pdata = robot.pin_model.createData()
    t0 = time.perf_counter()
    for _ in range(1000):
        pin.crba(robot.pin_model, pdata, q)
    crba_us = (time.perf_counter() - t0) * 1e3
    res = {
        "steps": args.steps,
        "median_ms": med,
        "p99_ms": p99,
        "max_ms": float(times.max() * 1e3),
        "crba_us": crba_us,
        "modes": {m_: modes.count(m_) for m_ in set(modes)},
        "low_checkpoint_samples": meta.get("samples"),
    }
    print("| quantity (one core, torch threads = 1) | value |")
    print("| --- | --- |")
    print(f"| median step [ms] | {med:.3f} |")
    print(f"| p99 step [ms] | {p99:.3f} |")
    print(f"| max step [ms] | {res['max_ms']:.3f} |")
    print(f"| reference: one pin.crba [us] | {crba_us:.2f} |")
    print(f"| modes | {res['modes']} |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)
    print(f"controller_step_median_ms={med:.3f}")
    print(f"controller_step_p99_ms={p99:.3f}")


if __name__ == "__main__":
    main()
