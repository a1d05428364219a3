"""Soak: the documented deploy recipe on a simulated Go1 for minutes of pushes, command
changes and sensor faults; what falls, where, and what grows.

The controller is ``HybridController.from_pretrained("go1_low", "go1_high_b10",
ControllerConfig(observer_substeps=4))`` fed 200 Hz samples by
:class:`~hybrid_hac.sim.driver.MujocoDriver`. Per seed, for ``--seconds`` of robot
time: a new command every 5 s (``vx`` in [-0.5, 1.0] m/s, ``vy`` in [-0.3, 0.3],
``wz`` in [-0.5, 0.5], a third of them zero), a horizontal push of 15-30 N in a random
direction switched on or off every 5-9 s, and every ~60 s a 2 s burst of 0.1-0.6 s
fault segments (``--faults``: NaN gyro, a frozen stream, NaN joints) with one longer
frozen stream (3 s) every ``--long-every`` bursts.

A fall is the trunk tilted past 60 degrees, or below 0.12 m on a rung where the policy
walks (a controlled sit-down is not a fall); the robot is then set back on its feet and the
controller reset. A fall is counted under ``fault`` when a fault segment was active in
the last second, else under the supervisor's mode. A controlled sit-down's touch-down
speed is the trunk's downward speed at its first contact with the ground. Also
reported: mode and rung shares, the controller's step latency per 60 s window
(median, 99th percentile), the resident memory's slope [MB per robot-hour] after the
first minute.

``--plant`` soaks a Go1 other than the controller's model (a plant of
``bench_plant_mismatch.py``), uncalibrated; ``--config KEY=VALUE ...`` changes fields of
the recipe's configuration (``LadderConfig``, ``ObserverConfig``, ``ControllerConfig``).

    python benchmarks/bench_soak.py [--seconds 600] [--seeds 0 1 2]
        [--faults gyro frozen joints] [--realtime] [--warmup 120] [--plant nominal]
        [--config KEY=VALUE ...] [--json F]

Last line: ``soak falls_fault=A falls_fallback=B sitdown_speed_max=C
rss_slope_mb_per_h=D`` (falls summed over the seeds; ``falls_fallback`` those in
ANALYTIC or NO_COMPLIANCE outside faults).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import resource
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_fault_trials import recipe_config
from bench_plant_mismatch import PLANTS

from hybrid_hac.compliance import ControllerConfig, HybridController
from hybrid_hac.compliance.ladder import Rung
from hybrid_hac.robot import load_robot, quat_to_rotmat_wxyz
from hybrid_hac.sim.driver import MujocoDriver

FAULTS = ("gyro", "frozen", "joints")
"""Fault segment kinds: NaN gyro, a frozen stream (the last period again), NaN joints."""


def _rss_mb() -> float:
    """Resident memory [MB] (Linux ``/proc``; the peak from ``getrusage`` elsewhere)."""
    try:
        with open("/proc/self/statm") as f:
            pages = int(f.read().split()[1])
        return pages * resource.getpagesize() / 2**20
    except OSError:  # pragma: no cover
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _schedule(rng: np.random.Generator, seconds: float, faults, long_every: int):
    """Fault segments ``[(t0, t1, kind)]``: a burst every ~60 s."""
    segs, t, burst = [], 30.0, 0
    while t < seconds - 5.0:
        burst += 1
        if long_every and burst % long_every == 0:
            segs.append((t, t + 3.0, "frozen"))
        else:
            u = t
            while u < t + 2.0:
                d = rng.uniform(0.1, 0.6)
                segs.append((u, u + d, str(rng.choice(faults))))
                u += d + rng.uniform(0.1, 0.4)
        t += rng.uniform(50.0, 70.0)
    return segs


def soak(
    seed: int,
    seconds: float,
    faults,
    long_every: int,
    realtime: bool,
    plant: str = "nominal",
    config: ControllerConfig | None = None,
) -> dict:
    rng = np.random.default_rng(seed)
    ctrl = HybridController.from_pretrained(
        "go1_low", "go1_high_b10", config or ControllerConfig(observer_substeps=4)
    )
    drv = MujocoDriver(load_robot("go1", PLANTS[plant]), substeps=4)
    trunk_geoms = set(np.flatnonzero(drv.model.geom_bodyid == drv.trunk))
    segs = _schedule(rng, seconds, faults, long_every)
    dt = ctrl.dt
    steps = round(seconds / dt)
    command = np.zeros(3)
    push = np.zeros(3)
    next_command, next_push = 0.0, rng.uniform(5.0, 9.0)
    frozen = None
    falls: list[dict] = []
    sitdowns: list[float] = []
    in_sit, touched = False, False
    modes, rungs = Counter(), Counter()
    # The latency of the current 60 s window only, preallocated: a list of every step's
    # time would itself grow the resident memory by ~6 MB per robot-hour.
    window = round(60.0 / dt)
    lat = np.zeros(window)
    lat_windows, rss = [], []
    last_fault_end = -math.inf
    seg_i = 0
    wall0 = time.perf_counter()
    for k in range(steps):
        t = k * dt
        if t >= next_command:
            if rng.random() < 1 / 3:
                command = np.zeros(3)
            else:
                command = np.array(
                    [rng.uniform(-0.5, 1.0), rng.uniform(-0.3, 0.3), rng.uniform(-0.5, 0.5)]
                )
            next_command += 5.0
        if t >= next_push:
            if push.any():
                push = np.zeros(3)
            else:
                a = rng.uniform(0, 2 * np.pi)
                push = rng.uniform(15.0, 30.0) * np.array([np.cos(a), np.sin(a), 0.0])
            next_push += rng.uniform(5.0, 9.0)
        drv.data.xfrc_applied[drv.trunk, 0:3] = push
        while seg_i < len(segs) and segs[seg_i][1] <= t:
            last_fault_end = segs[seg_i][1]
            seg_i += 1
        kind = segs[seg_i][2] if seg_i < len(segs) and segs[seg_i][0] <= t else None
        if kind == "frozen" and frozen is not None:
            inter, s = frozen
            for _ in range(drv.substeps):
                vz = drv.data.qvel[drv.qvel_free + 2]
                drv.step()
                if in_sit and not touched and _trunk_contact(drv, trunk_geoms):
                    touched = True
                    sitdowns.append(-vz)
        else:
            *inter, s = drv.period()
            if in_sit and not touched and _trunk_contact(drv, trunk_geoms):
                touched = True
                sitdowns.append(-drv.data.qvel[drv.qvel_free + 2])
            if kind == "frozen":
                frozen = (inter, s)
            else:
                frozen = None
                if kind is not None:
                    bad = ("joint_pos", "joint_vel") if kind == "joints" else ("gyro",)
                    nan = {f: np.full(np.shape(getattr(s, f)), np.nan) for f in bad}
                    s = dataclasses.replace(s, **nan)
                    inter = [dataclasses.replace(x, **nan) for x in inter]
        t0 = time.perf_counter()
        out = ctrl.step(s, command, inter)
        lat[k % window] = time.perf_counter() - t0
        drv.apply(out)
        modes[out.mode.value] += 1
        rungs[out.rung.value] += 1
        sitting = out.rung in (Rung.SIT, Rung.DAMP)
        if sitting and not in_sit:
            touched = False
        in_sit = sitting
        z = drv.data.qpos[drv.qpos_free + 2]
        up = quat_to_rotmat_wxyz(drv.data.qpos[drv.qpos_free + 3 : drv.qpos_free + 7])[2, 2]
        if (out.rung.policy_runs and z < 0.12) or up < 0.5:
            cause = "fault" if (kind is not None or t - last_fault_end < 1.0) else out.mode.value
            falls.append({"t": t, "cause": cause, "mode": out.mode.value, "fault": kind,
                          "rung": out.rung.value, "z": float(z), "up": float(up),
                          "since_fault": t - last_fault_end,
                          "rungs": [c.to_rung.value for c in ctrl.ladder.changes][-5:],
                          "push": float(np.linalg.norm(push))})  # fmt: skip
            drv.reset()
            ctrl.reset()
            frozen = None
        if (k + 1) % window == 0:
            w = lat * 1e3
            lat_windows.append((float(np.median(w)), float(np.percentile(w, 99))))
        if (k + 1) % round(10.0 / dt) == 0:
            rss.append((t, _rss_mb()))
        if realtime:
            ahead = (k + 1) * dt - (time.perf_counter() - wall0)
            if ahead > 0:
                time.sleep(ahead)
    late = [(t, m) for t, m in rss if t >= 60.0]
    slope = float(np.polyfit([t for t, _ in late], [m for _, m in late], 1)[0] * 3600.0) if (
        len(late) >= 3
    ) else math.nan  # fmt: skip
    n = sum(modes.values())
    return {
        "seed": seed,
        "seconds": seconds,
        "wall_s": time.perf_counter() - wall0,
        "segments": Counter(k for _, _, k in segs),
        "falls": falls,
        "sitdown_speeds": sitdowns,
        "mode_shares": {m: c / n for m, c in modes.items()},
        "rung_shares": {r: c / n for r, c in rungs.items()},
        "latency_ms_windows": lat_windows,
        "rss_mb": rss,
        "rss_slope_mb_per_h": slope,
        "transitions_kept": len(ctrl.supervisor.transitions),
    }


def _trunk_contact(drv: MujocoDriver, trunk_geoms: set) -> bool:
    con = drv.data.contact
    return any({con.geom1[i], con.geom2[i]} & trunk_geoms for i in range(drv.data.ncon))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=600.0, help="robot time per seed [s]")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--faults", nargs="+", default=list(FAULTS), choices=list(FAULTS))
    ap.add_argument("--long-every", type=int, default=3, help="every n-th burst: 3 s frozen")
    ap.add_argument("--realtime", action="store_true", help="pace the loop at 50 Hz")
    ap.add_argument(
        "--warmup",
        type=float,
        default=120.0,
        help="robot seconds of the same soak (seed 10000; a burst of short faults, then a "
        "long frozen stream) run first and not reported: the process's one-time growth "
        "(numba's kernels, allocator pools, code paths first taken) is not a leak",
    )
    ap.add_argument("--plant", choices=sorted(PLANTS), default="nominal")
    ap.add_argument(
        "--config",
        nargs="*",
        default=[],
        metavar="KEY=VALUE",
        help="LadderConfig, ObserverConfig or ControllerConfig fields over the deploy "
        "recipe's (as bench_fault_trials.py --variants)",
    )
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)
    cfg = recipe_config(args.config)
    if args.warmup > 0:
        soak(10_000, args.warmup, args.faults, 2, False, args.plant, cfg)
    results = [
        soak(s, args.seconds, args.faults, args.long_every, args.realtime, args.plant, cfg)
        for s in args.seeds
    ]
    falls = [f for r in results for f in r["falls"]]
    by = Counter(f["cause"] for f in falls)
    print("| seed | robot s | wall s | falls (cause) | sit-downs (max touch-down m/s) | "
          "modes (%) | rungs (%) | latency median / p99 (ms) | RSS slope (MB/h) |")  # fmt: skip
    print("| --- | ---: | ---: | --- | --- | --- | --- | --- | ---: |")
    for r in results:
        fc = Counter(f["cause"] for f in r["falls"])
        sd = r["sitdown_speeds"]
        lw = r["latency_ms_windows"]
        lat = f"{np.median([a for a, _ in lw]):.2f} / {max(b for _, b in lw):.2f}" if lw else ""
        print(
            f"| {r['seed']} | {r['seconds']:.0f} | {r['wall_s']:.0f} | {len(r['falls'])} "
            f"({dict(fc)}) | {len(sd)} ({max(sd) if sd else float('nan'):.2f}) | "
            + ", ".join(f"{m} {100 * v:.1f}" for m, v in sorted(r["mode_shares"].items()))
            + " | "
            + ", ".join(f"{m} {100 * v:.1f}" for m, v in sorted(r["rung_shares"].items()))
            + f" | {lat} | {r['rss_slope_mb_per_h']:.2f} |"
        )
    speeds = [v for r in results for v in r["sitdown_speeds"]]
    slope = max(r["rss_slope_mb_per_h"] for r in results)
    print(
        f"soak falls_fault={by.get('fault', 0)} "
        f"falls_fallback={by.get('analytic', 0) + by.get('no_compliance', 0)} "
        f"sitdown_speed_max={max(speeds) if speeds else float('nan'):.2f} "
        f"rss_slope_mb_per_h={slope:.2f}"
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"args": vars(args), "results": results}, f, indent=2, default=str)


if __name__ == "__main__":
    main()
