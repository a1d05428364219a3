"""Latency of one ``HybridController.step`` on one core, full stack.

Learned estimator and low-level policy, high-level residual policy, observer +
contact QP + velocity KF fed ``--substeps`` sensor samples per step (4: a 200 Hz
stream, the deploy recipe's ``observer_substeps=4``), supervisor, ladder, with torch
limited to one thread. The samples come from the standing Go1 in MuJoCo (recorded
first, so the simulator is not timed). ``--profile N`` prints the N functions with the
most own time (cProfile) of a second pass over the same samples.

    python benchmarks/bench_controller.py [--low go1_low] [--high go1_high_b10]
        [--steps 2000] [--substeps 4] [--profile 25] [--json out.json]

Targets: median <= 0.3 ms, p99 <= 1 ms.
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
    ap.add_argument("--substeps", type=int, default=4, help="sensor samples per control step")
    ap.add_argument("--profile", type=int, default=0, help="print the N costliest functions")
    ap.add_argument(
        "--learned-force",
        help="ControllerConfig.learned_force (e.g. go1_force_net): the proprioceptive "
        "force estimator in the step",
    )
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
    cfg = ControllerConfig(
        supervisor=SupervisorConfig(max_identical_samples=None),
        observer_substeps=args.substeps,
        learned_force=args.learned_force,
    )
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
    n_sub = args.substeps
    for _ in range(args.steps + 100):
        d.ctrl[:] = robot.default_joint_pos + rng.normal(scale=0.02, size=12)
        period = []
        for j in range(4):
            mujoco.mj_step(m, d)
            if j % (4 // n_sub) == 4 // n_sub - 1:
                mujoco.mj_forward(m, d)
                period.append(sample_from_mujoco(robot, d, timestamp=d.time))
        samples.append(period)
    command = np.array([0.5, 0.0, 0.0])
    for p in samples[:100]:  # warm-up (and the supervisor's warm-up dwell)
        ctrl.step(p[-1], command, p[:-1])
    times = np.empty(args.steps)
    modes = []
    for i, p in enumerate(samples[100:]):
        t0 = time.perf_counter()
        out = ctrl.step(p[-1], command, p[:-1])
        times[i] = time.perf_counter() - t0
        modes.append(out.mode.value)
    if args.profile:
        import cProfile
        import pstats

        ctrl.reset()  # the same samples again: from a fresh start (time went back)
        for p in samples[:100]:
            ctrl.step(p[-1], command, p[:-1])
        prof = cProfile.Profile()
        prof.enable()
        for p in samples[100:]:
            ctrl.step(p[-1], command, p[:-1])
        prof.disable()
        pstats.Stats(prof).sort_stats("tottime").print_stats(args.profile)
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
        "substeps": n_sub,
        "high": args.high,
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
