"""Quality and speed of ExternalForceObserver on the simulated standing Go1.

The Go1 stands under its PD actuators at the default pose in MuJoCo (physics dt
0.005 s); a force profile (world frame) acts at the trunk COM through
``xfrc_applied``. The observer gets noisy proprioception (the paper's Table III:
gyro +-0.05 rad/s, gravity +-0.05 (a roll/pitch error of +-0.05 rad on the
quaternion), joint position +-0.01 rad, joint velocity +-0.075 rad/s, all uniform;
accelerometer +-0.1 m/s^2 uniform, our choice; joint torque exact: it is the PD
actuator's output) and uses its own KF velocity, never the ground truth.

Profiles (5 s each after a 1 s settling period): x steps 15 N at 1 s then 30 N at
3 s; a 20 N y step at 1 s; a 10 N 0.5 Hz sinusoid along x from 1 s. Per profile:
RMSE per axis after a 0.3 s settling window following each step change, 90 % rise
time, bias, and the median / p99 wall time of one ``update`` (observer + QP + KF),
pinned to one core, with the median time of one ``pinocchio.crba`` call (a 1000-call
loop measured in the same run) as a reference: ``update / crba`` is comparable across
machines and loads. Run at 200 Hz (every physics step) and at 50 Hz (every 4th),
with the SAME observer settings (the observer is rate independent).

Engines (``--engines``, default both): every sample goes to one observer per engine,
the compiled one (``engine="compiled"``, numba) and the NumPy reference, in
alternating order, each timed on its own; the estimates are the first engine's (the
two agree to rounding, ``tests/estimation/test_compiled_observer.py``; the run checks
it on every sample). The time columns are per engine.

Sample k is taken as the simulator's ``LocomotionEnv.proprio()`` takes it: the state
at the start of physics step k with the sensor values MuJoCo computes there
(``mj_forward``), and its truth is the force applied during that step. (Right after
``mj_step`` MuJoCo's ``sensordata`` still belongs to the previous state.) Per profile
the table also says when the first foot left the ground (touch sensor 0) and the
largest trunk pitch: the 30 N x push tips the standing PD robot at the end of its
segment, which is physics, not an estimation error, and stays in the RMSE.

    python benchmarks/bench_observer.py --out bench_observer.json
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import itertools  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from hybrid_hac.estimation import ExternalForceObserver  # noqa: E402
from hybrid_hac.robot import load_robot  # noqa: E402
from hybrid_hac.sim.sampling import step_and_sample  # noqa: E402

SETTLE = 1.0  # [s] before the profile starts
DURATION = 5.0  # [s] per profile
WINDOW = 0.3  # [s] skipped after each step change for the RMSE


def profile_x_steps(t: float) -> np.ndarray:
    return np.array([15.0 if 1.0 <= t < 3.0 else 30.0 if t >= 3.0 else 0.0, 0.0, 0.0])


def profile_y_step(t: float) -> np.ndarray:
    return np.array([0.0, 20.0 if t >= 1.0 else 0.0, 0.0])


def profile_sine(t: float) -> np.ndarray:
    return np.array([10.0 * np.sin(2 * np.pi * 0.5 * (t - 1.0)) if t >= 1.0 else 0.0, 0.0, 0.0])


PROFILES = {
    "x_steps_15_30N": (profile_x_steps, [1.0, 3.0], 0),
    "y_step_20N": (profile_y_step, [1.0], 1),
    "x_sine_10N_0.5Hz": (profile_sine, [1.0], None),
}

# Observer settings per rate (gain * dt < 1).
# Observer settings: the same at both rates (the discretization is exact).
_COMMON = dict(gain=40.0, force_filter_tau=0.02, attitude_tau=0.5)
SETTINGS = {200: dict(_COMMON), 50: dict(_COMMON)}


def _rotvec_quat_wxyz(rv: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(rv))
    if angle < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    axis = rv / angle
    return np.array([np.cos(angle / 2), *(np.sin(angle / 2) * axis)])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def noisy(sample, rng, accel_noise):
    """Table III noise on one sample (uniform)."""
    quat = _quat_mul(
        sample.quat_wxyz, _rotvec_quat_wxyz(np.array([*rng.uniform(-0.05, 0.05, 2), 0.0]))
    )
    return dataclasses.replace(
        sample,
        joint_pos=sample.joint_pos + rng.uniform(-0.01, 0.01, 12),
        joint_vel=sample.joint_vel + rng.uniform(-0.075, 0.075, 12),
        gyro=sample.gyro + rng.uniform(-0.05, 0.05, 3),
        accel=sample.accel + rng.uniform(-accel_noise, accel_noise, 3),
        quat_wxyz=quat / np.linalg.norm(quat),
    )


def run_profile(robot, name, rate_hz, rng, accel_noise, engines=("compiled", "numpy")):
    fn, changes, step_axis = PROFILES[name]
    m = robot.mujoco_model()
    d = mujoco.MjData(m)
    layout = robot.mujoco_layout
    d.qpos[:] = robot.default_mujoco_qpos()
    d.ctrl[:] = robot.default_joint_pos
    every = round(1.0 / (rate_hz * m.opt.timestep))
    observers = [
        ExternalForceObserver(robot, dt=every * m.opt.timestep, engine=e, **SETTINGS[rate_hz])
        for e in engines
    ]
    ts, est, ref = [], [], []
    wall = {e: [] for e in engines}
    worst_diff = 0.0
    touch = layout.sensors["foot_touch"]
    liftoff, max_pitch = float("nan"), 0.0
    n = round((SETTLE + DURATION) / m.opt.timestep)
    for k in range(n):
        t = d.time - SETTLE
        f = fn(t)
        d.xfrc_applied[layout.trunk_body, :3] = f
        if k % every == 0:
            if t >= 0.0:
                w, x, y, z = d.qpos[3:7]
                max_pitch = max(max_pitch, abs(np.arcsin(np.clip(2 * (w * y - z * x), -1, 1))))
                if np.isnan(liftoff) and np.any(d.sensordata[touch] <= 0.0):
                    liftoff = t
            # This state's sample, with the torque and accelerometer of the step that
            # follows (as LocomotionEnv.proprio()); the step is taken here.
            s = noisy(step_and_sample(robot, m, d, timestamp=t), rng, accel_noise)
            outs = [None] * len(engines)
            order = range(len(engines)) if len(ts) % 2 == 0 else reversed(range(len(engines)))
            for j in order:
                t0 = time.perf_counter()
                outs[j] = observers[j].update(s)
                wall[engines[j]].append(time.perf_counter() - t0)
            e = outs[0]
            for o in outs[1:]:
                worst_diff = max(worst_diff, float(np.abs(o.force_world - e.force_world).max()))
            ts.append(t)
            est.append(e.force_world)
            ref.append(f)
        else:
            mujoco.mj_step(m, d)
    ts, est, ref = np.array(ts), np.array(est), np.array(ref)
    err = est - ref
    settled = np.zeros(len(ts), dtype=bool)
    bounds = [*changes, DURATION]
    settled[(ts >= 0.3) & (ts < changes[0])] = True  # before the first change
    for a, b in itertools.pairwise(bounds):
        settled[(ts >= a + WINDOW) & (ts < b)] = True
    rmse = np.sqrt((err[settled] ** 2).mean(axis=0))
    bias = err[settled].mean(axis=0)
    rise = []
    if step_axis is not None:
        for c in changes:
            before = fn(c - 1e-6)[step_axis]
            after = fn(c + 1e-6)[step_axis]
            target = before + 0.9 * (after - before)
            sel = np.flatnonzero(ts >= c)
            crossed = sel[np.sign(after - before) * (est[sel, step_axis] - target) >= 0]
            rise.append(float(ts[crossed[0]] - c) if len(crossed) else float("nan"))
    skip = round(0.2 * rate_hz)
    timing = {}
    for eng, w in wall.items():
        wall_us = np.array(w[skip:]) * 1e6
        timing[eng] = {
            "update_median_us": float(np.median(wall_us)),
            "update_p99_us": float(np.percentile(wall_us, 99)),
        }
    return {
        "profile": name,
        "rate_hz": rate_hz,
        "rmse_N": rmse.tolist(),
        "bias_N": bias.tolist(),
        "rise_time_90_s": rise,
        "engines": list(engines),
        "timing": timing,
        "update_median_us": timing[engines[0]]["update_median_us"],
        "update_p99_us": timing[engines[0]]["update_p99_us"],
        "engines_max_force_difference_N": worst_diff,
        "first_liftoff_s": liftoff,
        "max_pitch_rad": max_pitch,
        "settings": SETTINGS[rate_hz],
    }


def crba_reference_us(robot, n: int = 1000, repeats: int = 5) -> float:
    """Median over ``repeats`` of the mean time of one ``pin.crba`` in an n-call loop [us]."""
    import pinocchio as pin

    model = robot.pin_model
    data = model.createData()
    q = pin.neutral(model)
    q[robot.pin_joint_q_index] = robot.default_joint_pos
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            pin.crba(model, data, q)
        out.append((time.perf_counter() - t0) / n * 1e6)
    return float(np.median(out))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="bench_observer.json", help="JSON results file")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--accel-noise", type=float, default=0.1, help="uniform +- [m/s^2]")
    ap.add_argument("--rates", type=int, nargs="+", default=[200, 50], choices=[200, 50])
    ap.add_argument(
        "--engines",
        nargs="+",
        default=["compiled", "numpy"],
        choices=["compiled", "numpy"],
        help="observer engines, timed side by side (the first gives the estimates)",
    )
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    robot = load_robot("go1")
    rng = np.random.default_rng(args.seed)
    results = []
    for rate in args.rates:
        for name in PROFILES:
            ref_before = crba_reference_us(robot)
            r = run_profile(robot, name, rate, rng, args.accel_noise, tuple(args.engines))
            r["crba_reference_us"] = 0.5 * (ref_before + crba_reference_us(robot))
            r["update_over_crba"] = r["update_median_us"] / r["crba_reference_us"]
            for t in r["timing"].values():
                t["update_over_crba"] = t["update_median_us"] / r["crba_reference_us"]
            results.append(r)
    header = (
        f"{'profile':18s} {'rate':>5s} {'RMSE x/y/z [N]':>20s} {'bias x/y/z [N]':>20s} "
        f"{'rise90 [ms]':>12s} "
        + "".join(f"{e[:4] + ' med':>10s} {e[:4] + ' p99':>9s} " for e in args.engines)
        + f"{'crba [us]':>9s} {'med/crba':>8s} {'lift-off':>8s} {'pitch':>6s}"
    )
    print(header)
    print("-" * len(header))
    for r in results:
        rise = "/".join(f"{1e3 * x:.0f}" for x in r["rise_time_90_s"]) or "-"
        print(
            f"{r['profile']:18s} {r['rate_hz']:5d} "
            f"{'/'.join(f'{x:.2f}' for x in r['rmse_N']):>20s} "
            f"{'/'.join(f'{x:+.2f}' for x in r['bias_N']):>20s} {rise:>12s} "
            + "".join(
                f"{t['update_median_us']:10.1f} {t['update_p99_us']:9.1f} "
                for t in (r["timing"][e] for e in args.engines)
            )
            + f"{r['crba_reference_us']:9.2f} {r['update_over_crba']:8.1f} "
            f"{r['first_liftoff_s']:8.2f} {r['max_pitch_rad']:6.3f}"
        )
    meta = {
        "machine": platform.platform(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "mujoco": mujoco.__version__,
        "accel_noise_uniform": args.accel_noise,
        "seed": args.seed,
    }
    with open(args.out, "w") as fh:
        json.dump({"meta": meta, "results": results}, fh, indent=2)
    print(f"wrote {args.out}")
    first = args.engines[0]  # the default engine's median over every profile and rate
    medians = [r["timing"][first]["update_median_us"] for r in results]
    print(f"observer_update_median_us={float(np.median(medians)):.1f}")


if __name__ == "__main__":
    main()
