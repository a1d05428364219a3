"""How well CAN a learned estimator read the trunk's velocity from proprioception?

The low level's velocity head reads the policy's own input (joint angles and speeds,
gyro, gravity direction, command and actions over 10 steps). This probe fits, on the
same walks, supervised MLPs over windows of the per-step features of
:mod:`hybrid_hac.estimation.proprio_force` (sensor noise and per-robot errors as the
force estimator's training draws them, :class:`~.force_net_train.SensorNoise`) to the
trunk's true linear velocity (trunk frame, at the end of the step the window ends
with), once on the channels the policy also reads (``policy``: gravity, gyro, joint
angles and speeds) and once on all of them (``all``: with the accelerometer and the
motors' torques), and scores both beside the policy's own head on walks they never
saw: the force protocol on the card's seed (``model-card-force``) and the card's flat
walk at 1 m/s (``model-card-flat``).

    python -m hybrid_hac.experiments.velocity_probe --low go1_low_v2 --seeds 100 101 102 \\
        --num-envs 128 [--history 20] [--epochs 20] [--json runs/velocity_probe.json]

The walks are the force estimator's (:func:`~.force_net_train.collect`): random
commands, persistent forces up to 50 N re-drawn every 4 s, Table III randomization,
every second one with the real-actuator randomization as well.
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import numpy as np

from hybrid_hac.estimation.proprio_force import ForceNetConfig, feature_slices

CHANNELS = {
    "policy": ("gravity", "gyro", "joint_pos", "joint_vel"),
    "all": ("gravity", "gyro", "accel", "joint_pos", "joint_vel", "joint_torque"),
}
"""The feature channels each fit reads (the others are held at zero)."""

TESTS = ("model-card-force", "model-card-flat")
"""The held-out walks: the card's force protocol and its flat 1 m/s walk (own seeds)."""


def velocity_run(run: dict, channels: tuple[str, ...]) -> dict:
    """``run`` (:func:`~.force_net_train.collect`'s) relabelled for a velocity fit: the
    label is the true velocity and only ``channels`` of the features are kept."""
    sl = feature_slices()
    keep = np.zeros(run["features"].shape[-1], bool)
    for c in channels:
        keep[sl[c]] = True
    return {**run, "features": np.where(keep, run["features"], 0.0).astype(np.float32),
            "force": run["velocity"]}  # fmt: skip


def head_score(run: dict) -> dict[str, float]:
    """The policy head's velocity error [m/s] on ``run``'s scored steps."""
    from hybrid_hac.eval import metrics as M

    return M.estimation_rmse(run["head_velocity"], run["velocity"], run["ok"])


def fit_score(
    name: str,
    train: list[dict],
    tests: dict[str, dict],
    history: int,
    epochs: int,
    hidden: tuple[int, ...] = ForceNetConfig.hidden,
) -> dict[str, dict[str, float]]:
    """Fit the ``name`` channel set (:data:`CHANNELS`) on ``train`` (an MLP of ``hidden``
    layers over ``history`` steps, the force estimator's fit); its error on each test
    run [m/s] (:func:`~hybrid_hac.eval.metrics.estimation_rmse`, all scored windows)."""
    from hybrid_hac.eval import metrics as M
    from hybrid_hac.experiments.force_net_train import fit, predict

    cfg = ForceNetConfig(history=history, hidden=tuple(hidden), memory_s=0.0, force_scale=1.0)
    net = fit([velocity_run(r, CHANNELS[name]) for r in train], cfg, epochs=epochs)
    out = {}
    for key, run in tests.items():
        est = predict(net, velocity_run(run, CHANNELS[name]))
        ok = run["ok"] & np.isfinite(est).all(-1)
        out[key] = M.estimation_rmse(est, run["velocity"], ok)
    return out


def main(argv: list[str] | None = None) -> None:
    from hybrid_hac.eval.scenario import load_scenario
    from hybrid_hac.experiments.force_net_train import collect

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--low", default="go1_low_v2")
    ap.add_argument("--seeds", type=int, nargs="+", default=[100, 101, 102])
    ap.add_argument("--num-envs", type=int, default=128)
    ap.add_argument("--history", type=int, default=20)
    ap.add_argument("--epochs", type=int, default=20)
    ap.add_argument("--episode-length", type=float, help="[s] (default the scenarios' 20 s)")
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    train = [
        collect(args.low, seed, args.num_envs, i % 2 == 1, None, args.episode_length)
        for i, seed in enumerate(args.seeds)
    ]
    tests = {
        sc: collect(
            args.low,
            load_scenario(sc).seed,
            args.num_envs,
            False,
            None,
            args.episode_length,
            sc,
            require_forces=False,
        )
        for sc in TESTS
    }
    results = {"head": {k: head_score(r) for k, r in tests.items()}}
    for name in CHANNELS:
        results[name] = fit_score(name, train, tests, args.history, args.epochs)
    print("| estimator | walk | 3-D RMSE | x | y | z (m/s) |")
    print("| --- | --- | ---: | ---: | ---: | ---: |")
    for who, per in results.items():
        for sc, e in per.items():
            print(f"| {who} | {sc} | {e['rmse']:.3f} | {e['rmse_x']:.3f} | "
                  f"{e['rmse_y']:.3f} | {e['rmse_z']:.3f} |")  # fmt: skip
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"args": vars(args), "results": results}, indent=1))
    flat = {who: per["model-card-flat"]["rmse"] for who, per in results.items()}
    print("velocity_probe " + " ".join(f"{k}_flat_rmse={v:.3f}" for k, v in flat.items()))


if __name__ == "__main__":
    main()
