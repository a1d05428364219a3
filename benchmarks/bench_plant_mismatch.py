"""The model-based observer on Go1 plants that differ from its model.

Each plant is a Go1 built with other physical parameters
(:class:`~hybrid_hac.robot_params.RobotParams`: joint damping and armature, trunk
mass, payload, friction, IMU position, motor strength), driven in MuJoCo by the
shipped low level alone (``compliance="none"``: the estimates are reported, nothing
corrects the command) through :class:`~hybrid_hac.sim.driver.MujocoDriver` at 200 Hz.
The observer runs three times on the same plant: with the URDF's model (a robot it was
not told about), calibrated (``hybrid_hac.estimation.calibration.calibrate`` on a 15 s
log of the plant walking with varied commands: the joints' damping, friction and
armature), and with the plant's own parameters (the bound of what a calibration can
reach). With no push, every newton it reads is phantom.

    python benchmarks/bench_plant_mismatch.py [--seconds 6] [--plants nominal damped ...]
        [--json F]

Prints a table (horizontal phantom force RMS [N] after the first 2 s, vertical mean,
survival) per plant, scenario and observer model, and a last line
``plant_mismatch_phantom plants=N worst_nominal_model=X worst_calibrated_stand=S
worst_calibrated=C worst_true_model=Y``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from hybrid_hac.compliance import ControllerConfig, HybridController
from hybrid_hac.robot import load_robot
from hybrid_hac.robot_params import RobotParams
from hybrid_hac.sim.driver import MujocoDriver

PLANTS: dict[str, RobotParams] = {
    "nominal": RobotParams(),
    "damped": RobotParams(joint_damping=tuple(np.linspace(1.0, 2.0, 12)), armature=(0.01,) * 12),
    "heavy": RobotParams(payload_mass=2.0, payload_position=(0.05, 0.02, 0.05)),
    "light-soft-feet": RobotParams(trunk_mass_offset=-0.36, foot_radius=0.025),
    "friction-imu": RobotParams(
        joint_friction=(0.5,) * 12, imu_position=(0.0, -0.04, 0.0), motor_strength=0.9
    ),
    "all": RobotParams(
        trunk_mass_offset=-0.36,
        trunk_com_offset=(0.01, 0.0, 0.0),
        payload_mass=1.0,
        payload_position=(0.08, 0.0, 0.05),
        joint_damping=tuple(np.linspace(1.0, 2.0, 12)),
        joint_friction=(0.4,) * 12,
        armature=(0.01,) * 12,
        motor_strength=0.9,
        imu_position=(-0.02, -0.05, 0.0),
        foot_radius=0.025,
    ),
}
"""The plants: the URDF's Go1 and Go1s that differ in one group of parameters or all."""

OWN = "plant's own"
"""The observer model with the plant's own parameters."""

SCENARIOS: dict[str, float] = {"stand": 0.0, "walk 0.5 m/s": 0.5, "walk 1.0 m/s": 1.0}
"""Scenario -> forward command [m/s] (no push: every force read is phantom)."""


def _base() -> HybridController:
    return HybridController.from_pretrained(
        "go1_low",
        config=ControllerConfig(observer_substeps=4, inference="eager"),
        compliance="none",
    )


def calibrated(plant: RobotParams, seconds: float = 15.0) -> tuple[RobotParams, float]:
    """The plant's parameters as calibrated from a log of it walking, and the CPU
    time of the calibration [s]."""
    from hybrid_hac.estimation.calibration import calibrate

    drv = MujocoDriver(load_robot("go1", plant), substeps=4, record=True)

    def command(t):
        return [0.3 + 0.4 * np.sin(0.5 * t), 0.2 * np.sin(0.3 * t), 0.3 * np.sin(0.7 * t)]

    drv.run(_base(), command, duration=seconds)
    t0 = time.process_time()
    cal = calibrate(drv.log, load_robot("go1"))
    return cal.params, time.process_time() - t0


def run(plant: RobotParams, observer_params: RobotParams, vx: float, seconds: float) -> dict:
    plant_robot = load_robot("go1", plant)
    base = _base()
    ctrl = HybridController(
        load_robot("go1", observer_params), base.low, None, base.config, deploy=base.deploy
    )
    drv = MujocoDriver(plant_robot, substeps=4)
    outs = drv.run(ctrl, [vx, 0.0, 0.0], duration=seconds)
    f = np.array([o.observer.force_body for o in outs[round(2.0 / ctrl.dt) :]])
    return {
        "phantom_xy_rms": float(np.sqrt(np.mean(np.sum(f[:, :2] ** 2, axis=1)))),
        "phantom_z_mean": float(f[:, 2].mean()),
        "survived": bool(drv.data.qpos[2] > 0.15),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--plants", nargs="+", default=list(PLANTS), choices=list(PLANTS))
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    t0 = time.perf_counter()
    rows, res = [], {}
    cpu = []
    for name in args.plants:
        plant = PLANTS[name]
        cal, seconds = calibrated(plant)
        cpu.append(seconds)
        for scen, vx in SCENARIOS.items():
            models = (("URDF model", RobotParams()), ("calibrated", cal), (OWN, plant))
            for model, params in models:
                r = run(plant, params, vx, args.seconds)
                res[f"{name}/{scen}/{model}"] = r
                rows.append((name, scen, model, r))
    print("| plant | scenario | observer model | phantom xy RMS (N) | phantom z mean (N) | up |")
    print("| --- | --- | --- | ---: | ---: | --- |")
    for name, scen, model, r in rows:
        print(
            f"| {name} | {scen} | {model} | {r['phantom_xy_rms']:.2f} | "
            f"{r['phantom_z_mean']:.1f} | {'yes' if r['survived'] else 'no'} |"
        )

    def worst(model, scen=None):
        return max(r["phantom_xy_rms"] for (_, s, m, r) in rows if m == model and scen in (None, s))

    print(f"({time.perf_counter() - t0:.0f} s; calibration {max(cpu):.2f} s CPU at most)")
    print(
        f"plant_mismatch_phantom plants={len(args.plants)} "
        f"worst_nominal_model={worst('URDF model'):.2f} "
        f"worst_calibrated_stand={worst('calibrated', 'stand'):.2f} "
        f"worst_calibrated={worst('calibrated'):.2f} worst_true_model={worst(OWN):.2f}"
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"args": vars(args), "results": res}, f, indent=2)


if __name__ == "__main__":
    main()
