"""Fault trials: what the degradation ladder does with one fault in the middle of a walk.

Each trial: the documented deploy recipe (``HybridController.from_pretrained("go1_low",
"go1_high_b10", ControllerConfig(observer_substeps=4))``) walks a simulated Go1 on a
random command (``vx`` in [-0.5, 1.0] m/s, ``vy`` in [-0.3, 0.3], ``wz`` in [-0.5,
0.5]) for 2-2.5 s, half of the trials under a 15-30 N horizontal push in a random
direction; then one fault segment of ``--durations`` seconds (``--fault``: a frozen
stream, the last period again, or NaN joints), then 3 s of good data. A fall is the
trunk tilted past 60 degrees, or below 0.12 m on a rung where the policy walks.
The same trials (same seeds) run for each ladder setting of ``--variants``
(``NAME:KEY=VALUE,...`` over :class:`~hybrid_hac.compliance.ladder.LadderConfig`,
:class:`~hybrid_hac.estimation.ObserverConfig` and ``ControllerConfig.transfer_time``;
``default`` is the shipped configuration), so the
falls compare pair by pair.

``--plant`` drives a Go1 other than the controller's model (a plant of
``bench_plant_mismatch.py``: other joint damping, masses, friction, ...), uncalibrated:
the ladder on a robot whose joints, masses and IMU are not the model's; with
``--calibrate`` the controller loads a calibration of that plant first (its model,
hence the model bridge's, the identified one).

    python benchmarks/bench_fault_trials.py [--trials 24] [--durations 0.3 0.6 3.0]
        [--fault frozen] [--variants default hold:replay_gait=false] [--plant nominal]
        [--calibrate] [--json F]

Last line per variant: ``fault_trials variant=NAME falls=A trials=N sitdown_speed_max=S``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_plant_mismatch import PLANTS

from hybrid_hac.compliance import ControllerConfig, HybridController
from hybrid_hac.compliance.ladder import LadderConfig
from hybrid_hac.config import parse_assignment
from hybrid_hac.estimation import ObserverConfig
from hybrid_hac.robot import load_robot, quat_to_rotmat_wxyz
from hybrid_hac.sim.driver import MujocoDriver


def _variant(text: str) -> tuple[str, ControllerConfig]:
    """``NAME:KEY=VALUE,...``: the name and :func:`recipe_config` of the assignments."""
    name, _, sets = text.partition(":")
    return name, recipe_config([a for a in sets.split(",") if a])


def recipe_config(assignments: list[str]) -> ControllerConfig:
    """The deploy recipe's configuration with ``KEY=VALUE`` assignments: keys of
    :class:`LadderConfig`, of :class:`ObserverConfig` (``force_band``) or of
    :class:`ControllerConfig` (``transfer_time``)."""
    changes = dict(parse_assignment(a) for a in assignments)
    parts = {}
    for part, cls in (("ladder", LadderConfig), ("observer", ObserverConfig)):
        keys = {f.name for f in dataclasses.fields(cls)}
        parts[part] = cls(**{k: changes.pop(k) for k in list(changes) if k in keys})
    return ControllerConfig(observer_substeps=4, **parts, **changes)


def _trunk_contact(drv: MujocoDriver, trunk_geoms: set) -> bool:
    con = drv.data.contact
    return any({con.geom1[i], con.geom2[i]} & trunk_geoms for i in range(drv.data.ncon))


def trial(
    ctrl: HybridController, seed: int, duration: float, fault: str, plant: str = "nominal"
) -> dict:
    """One trial (see the module docstring): ``{"fell", "rung", "t", "touch", "rungs"}``."""
    rng = np.random.default_rng(seed)
    command = np.array([rng.uniform(-0.5, 1.0), rng.uniform(-0.3, 0.3), rng.uniform(-0.5, 0.5)])
    a = rng.uniform(0.0, 2.0 * np.pi)
    push = rng.uniform(15.0, 30.0) * np.array([np.cos(a), np.sin(a), 0.0])
    push *= rng.random() < 0.5
    t0 = 2.0 + rng.uniform(0.0, 0.5)
    t1 = t0 + duration
    drv = MujocoDriver(load_robot("go1", PLANTS[plant]), substeps=4)
    trunk_geoms = set(np.flatnonzero(drv.model.geom_bodyid == drv.trunk))
    ctrl.reset()
    frozen, touch, fell = None, None, None
    seen = []
    for k in range(round((t1 + 3.0) / ctrl.dt)):
        t = k * ctrl.dt
        drv.data.xfrc_applied[drv.trunk, 0:3] = push
        faulty = t0 <= t < t1
        if faulty and fault == "frozen" and frozen is not None:
            inter, s = frozen
            for _ in range(drv.substeps):
                vz = drv.data.qvel[drv.qvel_free + 2]
                drv.step()
                if touch is None and _trunk_contact(drv, trunk_geoms):
                    touch = -vz
        else:
            *inter, s = drv.period()
            if faulty and fault == "frozen":
                frozen = (inter, s)
            elif faulty:
                nan = {f: np.full(12, np.nan) for f in ("joint_pos", "joint_vel")}
                s = dataclasses.replace(s, **nan)
                inter = [dataclasses.replace(x, **nan) for x in inter]
        out = ctrl.step(s, command, inter)
        drv.apply(out)
        if not seen or seen[-1] != out.rung.value:
            seen.append(out.rung.value)
        z = drv.data.qpos[drv.qpos_free + 2]
        up = quat_to_rotmat_wxyz(drv.data.qpos[drv.qpos_free + 3 : drv.qpos_free + 7])[2, 2]
        if (out.rung.policy_runs and z < 0.12) or up < 0.5:
            fell = {"rung": out.rung.value, "t": t - t0}
            break
    return {
        "seed": seed,
        "duration": duration,
        "push": float(np.linalg.norm(push)),
        "command": command.tolist(),
        "fell": fell is not None,
        "fall": fell,
        "touch": touch,
        "rungs": seen,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=24, help="trials per duration")
    ap.add_argument("--durations", type=float, nargs="+", default=[0.3, 0.6, 3.0])
    ap.add_argument("--fault", choices=["frozen", "joints"], default="frozen")
    ap.add_argument(
        "--variants",
        nargs="+",
        default=["default", "hold:replay_gait=false", "no-transfer:transfer_time=0"],
    )
    ap.add_argument("--plant", choices=sorted(PLANTS), default="nominal")
    ap.add_argument(
        "--calibrate",
        action="store_true",
        help="calibrate on the plant first (bench_plant_mismatch.calibrated: a 15 s log, "
        "loaded as from_pretrained(calibration=...))",
    )
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    cal = None
    if args.calibrate:
        from bench_plant_mismatch import calibrated

        cal, _ = calibrated(PLANTS[args.plant])
    results = {}
    for text in args.variants:
        name, cfg = _variant(text)
        ctrl = HybridController.from_pretrained("go1_low", "go1_high_b10", cfg, calibration=cal)
        wall = time.perf_counter()
        runs = [
            trial(ctrl, 1000 * i + round(100 * d), d, args.fault, args.plant)
            for d in args.durations
            for i in range(args.trials)
        ]
        falls = [r for r in runs if r["fell"]]
        touches = [r["touch"] for r in runs if r["touch"] is not None]
        by_duration = {
            str(d): sum(r["fell"] for r in runs if r["duration"] == d) for d in args.durations
        }
        results[name] = {
            "ladder": dataclasses.asdict(cfg.ladder),
            "transfer_time": cfg.transfer_time,
            "falls_by_duration": by_duration,
            "falls_by_rung": dict(Counter(r["fall"]["rung"] for r in falls)),
            "falls_pushed": sum(r["push"] > 0 for r in falls),
            "sitdown_speed_max": max(touches, default=0.0),
            "wall_s": time.perf_counter() - wall,
            "runs": runs,
        }
        print(
            f"{name}: falls by duration {by_duration}, by rung "
            f"{results[name]['falls_by_rung']}, pushed {results[name]['falls_pushed']}, "
            f"{results[name]['wall_s']:.0f} s"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"args": vars(args), "results": results}, f, indent=1)
    for name, r in results.items():
        n = args.trials * len(args.durations)
        print(
            f"fault_trials variant={name} falls={sum(r['falls_by_duration'].values())} "
            f"trials={n} sitdown_speed_max={r['sitdown_speed_max']:.2f}"
        )


if __name__ == "__main__":
    main()
