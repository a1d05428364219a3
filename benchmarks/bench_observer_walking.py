"""ExternalForceObserver on WALKING Go1s driven by a trained low-level policy.

The second half of the observer benchmark ("repeat with the robot
walking once a trained policy exists; target RMSE <= 2.0 N"). ``num_envs`` Go1s walk
at ``--speed`` m/s (heading +x world) on flat ground in :class:`LocomotionEnv`, driven
by the low-level checkpoint; the same world-frame force profiles as
``bench_observer.py`` act on the trunk COM (x steps 15 N at 1 s then 30 N at 3 s; a
20 N y step at 1 s; a 10 N 0.5 Hz x sinusoid from 1 s; each run 6 s including 1 s of
settling). One observer per robot takes every physics sample of
``LocomotionEnv.proprio()`` (200 Hz) or every 4th (50 Hz), with the paper's Table III
sensor noise added as in ``bench_observer.py``, and uses its own velocity filter.
Randomization is off: the observer's model is the nominal robot (with the paper's
trunk-mass randomization a 1 kg error alone is a 9.8 N bias in z).

Scored samples: after a 0.3 s window following each force change, on robots that
have not fallen (samples from 0.5 s before a fall on are dropped: a robot tipping
over is not walking). Per profile and rate it prints the RMSE per axis, the bias, the
share of scored samples, and the same RMSE of the policy's learned force head on the
same samples for comparison (in the trunk frame, against the force of the step its
history ends with, the quantity it is trained on), and the RMSE of the observer's
trunk velocity (its velocity filter, world frame, against the true velocity at the
step's end, one physics step after the step's last sample).

    python benchmarks/bench_observer_walking.py --out bench_observer_walking.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_observer import DURATION, PROFILES, SETTLE, WINDOW, noisy

from hybrid_hac.estimation import ExternalForceObserver
from hybrid_hac.eval import build_script, scenario_env_config, scenario_from_dict
from hybrid_hac.policy.checkpoint import resolve_checkpoint
from hybrid_hac.rl import load_low_level_policy
from hybrid_hac.sim import LocomotionEnv
from hybrid_hac.sim.sampling import env_proprio_samples

BEFORE_FALL = 0.5  # [s] dropped before a fall

_SEGMENTS = {
    "x_steps_15_30N": [
        {"start": SETTLE + 1.0, "end": SETTLE + 3.0, "force": [15.0, 0.0, 0.0], "frame": "world"},
        {"start": SETTLE + 3.0, "force": [30.0, 0.0, 0.0], "frame": "world"},
    ],
    "y_step_20N": [{"start": SETTLE + 1.0, "force": [0.0, 20.0, 0.0], "frame": "world"}],
}


def _scenario(name: str, n: int, speed: float, seed: int) -> dict:
    if name in _SEGMENTS:
        disturbances = {"segments": _SEGMENTS[name]}
    else:  # the sine, sampled at the policy rate as piecewise-constant segments
        dt = 0.02
        # Boundaries half a policy step off the step times, each shared by two
        # neighbours (no gap, no overlap where the script sums active segments).
        n_seg = round((DURATION - 1.0) / dt)
        edges = [SETTLE + 1.0 + (k - 0.5) * dt for k in range(n_seg + 1)]
        segs = []
        for k in range(n_seg):
            f = PROFILES[name][0](1.0 + k * dt)  # profile time (0 = end of settling)
            segs.append({"start": edges[k], "end": edges[k + 1], "force": f.tolist()})
        disturbances = {"segments": [{**s, "frame": "world"} for s in segs]}
    return {
        "name": f"observer-walking-{name}",
        "num_envs": n,
        "episode_length": SETTLE + DURATION + 0.1,
        "seed": seed,
        "noise": True,
        "randomization": False,
        "terrain": {"types": ["flat"]},
        "commands": [{"start": 0.0, "command": [speed, 0.0, 0.0]}],
        "disturbances": disturbances,
        "controllers": ["hac-low"],
    }


def run(
    policy,
    name: str,
    rate: int,
    n: int,
    speed: float,
    seed: int,
    accel_noise: float,
    observer_options: dict | None = None,
):
    sc = scenario_from_dict(_scenario(name, n, speed, seed))
    cfg = dataclasses.replace(scenario_env_config(sc), initial_yaw=0.0, num_threads=1)
    env = LocomotionEnv(cfg, seed=seed)
    env.set_disturbance_script(build_script(sc, n))
    every = 1 if rate == 200 else cfg.decimation
    observers = [
        ExternalForceObserver(
            env.robot, dt=cfg.physics_dt * every, strict=False, **(observer_options or {})
        )
        for _ in range(n)
    ]
    rng = np.random.default_rng(seed)
    steps = round((SETTLE + DURATION) / env.dt)
    t = np.zeros(steps)
    est = np.full((steps, n, 3), np.nan)
    learned_err = np.zeros((steps, n, 3))  # trunk frame, against the force it estimates
    truth = np.zeros((steps, n, 3))
    vel_err = np.full((steps, n, 3), np.nan)  # observer's velocity filter, world frame
    alive = np.ones((steps, n), bool)
    healthy = np.zeros((steps, n), bool)
    obs = env.reset()
    fell_at = np.full(n, np.inf)
    with torch.inference_mode():
        for k in range(steps):
            h = torch.from_numpy(np.ascontiguousarray(obs["history"], dtype=np.float32))
            _, f_hat, _ = policy.estimate(h)
            # The head estimates the force of the observation's step, in its frame
            # (the training target obs["force_body"]).
            learned_err[k] = f_hat.numpy() - obs["force_body"]
            actions = policy.act_inference(h).numpy().astype(np.float64)
            obs, _, _, info = env.step(actions)
            t[k] = k * env.dt + env.dt - SETTLE  # profile time at the step's end
            tr = info["truth"]
            truth[k] = tr.force_world
            p = env.proprio()
            for i in range(n):
                if not np.isfinite(fell_at[i]):
                    samples = env_proprio_samples(p, i)[every - 1 :: every]
                    for s in samples:
                        e = observers[i].update(noisy(s, rng, accel_noise))
                    est[k, i] = e.force_world
                    healthy[k, i] = e.healthy
                    # (the step's last sample is one physics step before the truth)
                    vel_err[k, i] = e.base_velocity_world - tr.base_lin_vel_world[i]
            newly = info["failures"] & ~np.isfinite(fell_at)
            fell_at[newly] = t[k]
            alive[k] = ~np.isfinite(fell_at)
    env.close()
    changes = PROFILES[name][1]
    scored = np.zeros((steps, n), bool)
    bounds = [0.3, *changes, DURATION]
    starts = [0.3] + [c + WINDOW for c in changes]
    for a, b in zip(starts, bounds[1:]):
        scored[(t >= a) & (t < b)] = True
    scored &= healthy & alive
    scored &= t[:, None] < fell_at[None, :] - BEFORE_FALL
    e_o = (est - truth)[scored]
    e_l = learned_err[scored]
    e_v = vel_err[scored]
    nan3 = [np.nan] * 3
    return {
        "profile": name,
        "rate_hz": rate,
        "num_robots": n,
        "speed_mps": speed,
        "falls": int(np.isfinite(fell_at).sum()),
        "scored_share": float(scored.mean()),
        "rmse_N": np.sqrt(np.mean(e_o**2, axis=0)).tolist() if len(e_o) else [np.nan] * 3,
        "bias_N": np.mean(e_o, axis=0).tolist() if len(e_o) else [np.nan] * 3,
        "learned_rmse_N": np.sqrt(np.mean(e_l**2, axis=0)).tolist() if len(e_l) else [np.nan] * 3,
        "velocity_rmse_mps": np.sqrt(np.mean(e_v**2, axis=0)).tolist() if len(e_v) else nan3,
        "velocity_bias_mps": np.mean(e_v, axis=0).tolist() if len(e_v) else nan3,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--low", default="go1_low", help="low-level checkpoint (name or path)")
    ap.add_argument("--num-envs", type=int, default=8)
    ap.add_argument("--speed", type=float, default=0.5, help="forward command [m/s]")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--accel-noise", type=float, default=0.1)
    ap.add_argument("--rates", type=int, nargs="+", default=[200, 50], choices=[200, 50])
    ap.add_argument("--out", default="bench_observer_walking.json")
    ap.add_argument(
        "--confidence-force",
        type=float,
        default=None,
        help="ExternalForceObserver confidence_force [N] (default: the observer's; "
        "6 = before 2026-12-14: full weight from contact_force_on)",
    )
    args = ap.parse_args()
    torch.set_num_threads(1)
    path = resolve_checkpoint(args.low, "go1_low", "low-level")
    policy, _, meta = load_low_level_policy(path)
    opts = {} if args.confidence_force is None else {"confidence_force": args.confidence_force}
    results = [
        run(policy, name, rate, args.num_envs, args.speed, args.seed, args.accel_noise, opts)
        for rate in args.rates
        for name in PROFILES
    ]
    print(f"checkpoint {path.name}: {meta.get('samples', 0):,} samples")
    header = (
        f"{'profile':18s} {'rate':>5s} {'observer RMSE x/y/z [N]':>24s} "
        f"{'bias x/y/z [N]':>20s} {'learned RMSE x/y/z [N]':>23s} "
        f"{'velocity RMSE [m/s]':>20s} {'scored':>7s} {'falls':>6s}"
    )
    print(header)
    print("-" * len(header))
    for r in results:
        print(
            f"{r['profile']:18s} {r['rate_hz']:5d} "
            f"{'/'.join(f'{x:.2f}' for x in r['rmse_N']):>24s} "
            f"{'/'.join(f'{x:+.2f}' for x in r['bias_N']):>20s} "
            f"{'/'.join(f'{x:.2f}' for x in r['learned_rmse_N']):>23s} "
            f"{'/'.join(f'{x:.3f}' for x in r['velocity_rmse_mps']):>20s} "
            f"{r['scored_share']:7.2f} {r['falls']:3d}/{r['num_robots']}"
        )
    meta_out = {
        "machine": platform.platform(),
        "checkpoint": str(path),
        "samples": meta.get("samples"),
        "accel_noise_uniform": args.accel_noise,
        "observer_options": opts,
    }
    with open(args.out, "w") as fh:
        json.dump({"meta": meta_out, "results": results}, fh, indent=2)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
