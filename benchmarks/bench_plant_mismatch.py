"""The hybrid controller on Go1 plants that differ from its model, before and after
calibration.

Each plant is a Go1 built with other physical parameters
(:class:`~hybrid_hac.robot_params.RobotParams`: joint damping and armature, trunk
mass, payload, friction, IMU position, motor strength, feet), driven in MuJoCo through
:class:`~hybrid_hac.sim.driver.MujocoDriver` at 200 Hz by the shipped hybrid controller
(``go1_low`` + ``go1_high_b10``, the analytic law as its fallback). Its observer's
model is, in turn, the URDF's (``before``: a robot it was not told about), calibrated
(``after``: :func:`hybrid_hac.estimation.calibration.calibrate` on a 15 s log of the
plant walking with varied commands, loaded as ``from_pretrained(calibration=...)``
loads it: the identified parameters and the observer settings the calibration names,
or with ``--params-only`` the parameters alone) and, for the scenarios without a push,
the plant's own parameters (``own``: the bound a calibration can reach, with the
calibration's observer settings).

Scenarios (6 s each; pushes from 2.0 to 5.5 s, world frame): standing, walking at 0.5
and 1.0 m/s (no push: every newton read is phantom), a 25 N push at the trunk's centre
of mass and a 20 N push 0.15 m ahead of it (a force and a 3 N m yaw torque) while
standing and while walking at 0.5 m/s, and a 2 m/s lateral velocity kick to either
side of a standing robot at :data:`KICK_TIMES` (2.00-2.18 s: four phases of the
half gait period, 0.2 s at the policies' 2.5 Hz clock; whether a kick throws the robot
depends on which feet it finds on the ground, so one kick per side measures the phase
it hits as much as the controller). Reported per plant, scenario and model: the
horizontal phantom force (RMS over 2-6 s, N), the horizontal push error (RMSE of the
observer's world-frame estimate against the applied force from 0.3 s after the onset
to the push's end, N),
the share of control steps in each supervisor mode (after the first 2 s), survival;
and the learned force head's side of the cross-check: its horizontal phantom force and
push error (the same windows) and the share of steps after 2 s, outside a push's first
0.3 s, where the learned and the observer's horizontal forces agree within 3 N (of the
steps with a learned estimate: not while the ladder drives; the learned estimate is the
previous step's latent's, as the supervisor compares them).

    python benchmarks/bench_plant_mismatch.py [--seconds 6] [--plants nominal damped ...]
        [--trunk-wrench wrench|force] [--low go1_low] [--high go1_high_b10]
        [--observer KEY=VALUE ...] [--params-only] [--compliance hybrid|analytic|none]
        [--json F]

Prints the table and a last line ``plant_mismatch plants=N worst_phantom_stand=X
worst_phantom_walk=Y worst_push_stand=Z worst_push_walk=W kick_survival_min=S``
(after calibration; ``kick_survival_min`` the smallest share of kicks survived over
the plants) and a second ``plant_mismatch_learned agree_3n_min=A learned_free_min=L
learned_phantom_walk_max=P`` (after calibration, over the plants: the least share of
agreeing steps in the scenarios without a push or kick, the least share of LEARNED
steps in them, the largest learned phantom force walking).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hybrid_hac.compliance import ControllerConfig, HybridController
from hybrid_hac.compliance.controller import with_calibrated_observer
from hybrid_hac.compliance.supervisor import Mode
from hybrid_hac.config import parse_assignment
from hybrid_hac.estimation import ObserverConfig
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

PUSH_START, PUSH_END, SETTLE = 2.0, 5.5, 0.3
"""Push window [s] and the transient after its onset left out of the push error [s]."""

KICK_TIMES = (2.0, 2.06, 2.12, 2.18)
"""When the kicks come [s]: four phases of the gait's half period, on the 50 Hz control
steps at which the disturbance is applied."""

AGREE = 3.0
"""[N] horizontal learned-vs-observer difference counted as agreement."""


@dataclass(frozen=True)
class Scenario:
    """A command and what disturbs the robot.

    Attributes:
        vx: forward command [m/s].
        force: (3,) push on the trunk, world frame [N] (zeros: none).
        lever: (3,) where the push acts, trunk frame, from the centre of mass [m].
        kick: lateral velocity added to the trunk at ``kick_time`` [m/s].
        kick_time: when [s].
    """

    vx: float
    force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    lever: tuple[float, float, float] = (0.0, 0.0, 0.0)
    kick: float = 0.0
    kick_time: float = 2.0

    @property
    def pushed(self) -> bool:
        return any(self.force)

    @property
    def free(self) -> bool:
        return not self.pushed and self.kick == 0.0

    def disturb(self) -> Callable[[float, MujocoDriver], None]:
        force = np.asarray(self.force, dtype=np.float64)
        lever = np.asarray(self.lever, dtype=np.float64)

        def apply(t: float, drv: MujocoDriver) -> None:
            d, b = drv.data, drv.trunk
            if self.pushed:
                on = PUSH_START <= t < PUSH_END
                R = d.xmat[b].reshape(3, 3)
                d.xfrc_applied[b, 0:3] = force if on else 0.0
                d.xfrc_applied[b, 3:6] = np.cross(R @ lever, force) if on else 0.0
            if self.kick and abs(t - self.kick_time) < 1e-9:
                d.qvel[drv.qvel_free + 1] += self.kick

        return apply


SCENARIOS: dict[str, Scenario] = {
    "stand": Scenario(0.0),
    "walk 0.5": Scenario(0.5),
    "walk 1.0": Scenario(1.0),
    "push 25 N, stand": Scenario(0.0, force=(25.0, 0.0, 0.0)),
    "push 20 N off-centre, stand": Scenario(0.0, force=(0.0, 20.0, 0.0), lever=(0.15, 0, 0)),
    "push 25 N, walk 0.5": Scenario(0.5, force=(0.0, 25.0, 0.0)),
    "push 20 N off-centre, walk 0.5": Scenario(0.5, force=(0.0, 20.0, 0.0), lever=(0.15, 0.0, 0.0)),
    **{
        f"kick {k:+.0f} m/s at {t:.2f} s": Scenario(0.0, kick=k, kick_time=t)
        for t in KICK_TIMES
        for k in (2.0, -2.0)
    },
}
"""The scenarios by name (see the module docstring)."""


def _config(trunk_wrench: str, **observer) -> ControllerConfig:
    return ControllerConfig(
        observer_substeps=4,
        inference="eager",
        observer=ObserverConfig(trunk_wrench=trunk_wrench, **observer),
    )


def _command(t: float) -> list[float]:
    """The calibration log's command: forward, sideways and turning."""
    return [0.3 + 0.4 * np.sin(0.5 * t), 0.2 * np.sin(0.3 * t), 0.3 * np.sin(0.7 * t)]


def calibrated(plant: RobotParams, seconds: float = 15.0, low_name: str = "go1_low"):
    """The :class:`Calibration` of ``plant`` from a log of it walking (the low level
    ``low_name`` alone), and the CPU time of the fit [s]."""
    from hybrid_hac.estimation.calibration import calibrate

    drv = MujocoDriver(load_robot("go1", plant), substeps=4, record=True)
    low = HybridController.from_pretrained(low_name, config=_config("wrench"), compliance="none")
    drv.run(low, _command, duration=seconds)
    t0 = time.process_time()
    cal = calibrate(drv.log, load_robot("go1"))
    return cal, time.process_time() - t0


def run(
    plant: RobotParams,
    model,
    scen: Scenario,
    seconds: float,
    cfg,
    low: str = "go1_low",
    high: str = "go1_high_b10",
    own_observer: dict | None = None,
    compliance: str = "hybrid",
) -> dict:
    """One episode on ``plant`` of the hybrid controller (``low`` + ``high``, shipped
    names or paths) whose observer models ``model`` (``None``: the URDF; a
    ``Calibration``: as ``from_pretrained(calibration=...)`` loads it, with the
    observer settings it names; ``RobotParams``: those, with the observer settings
    ``own_observer``, the calibration's), with ``compliance`` (``from_pretrained``'s:
    ``"none"`` is the low level alone); the metrics of the module docstring."""
    cal = None if isinstance(model, RobotParams) else model
    ctrl = HybridController.from_pretrained(
        low, high if compliance == "hybrid" else None, config=cfg, compliance=compliance,
        calibration=cal,
    )  # fmt: skip
    if isinstance(model, RobotParams):
        config = with_calibrated_observer(ctrl.config, own_observer or {})
        ctrl = HybridController(
            load_robot("go1", model), ctrl.low, ctrl.high, config, ctrl.conditioned,
            ctrl.deploy,
        )  # fmt: skip
    drv = MujocoDriver(load_robot("go1", plant), substeps=4)
    outs = drv.run(ctrl, [scen.vx, 0.0, 0.0], duration=seconds, disturb=scen.disturb())
    t = np.array([o.t for o in outs])
    f = np.array([o.observer.force_world for o in outs])
    # the learned head's estimate (NaN where there is none: the first step, the ladder)
    fl = np.array([o.learned.force_world if o.learned is not None else [np.nan] * 3
                   for o in outs])  # fmt: skip
    after = t >= PUSH_START
    out: dict = {
        "survived": bool(drv.data.qpos[drv.qpos_free + 2] > 0.15),
        "modes": {m.value: float(np.mean([o.mode == m for o, a in zip(outs, after) if a]))
                  for m in Mode},
    }  # fmt: skip
    onset = scen.pushed & (t >= PUSH_START) & (t < PUSH_START + SETTLE)
    cmp = after & ~onset & np.isfinite(fl[:, 0])
    gap = np.linalg.norm(fl[cmp, :2] - f[cmp, :2], axis=1)
    out["agree_3n"] = float(np.mean(gap <= AGREE)) if len(gap) else float("nan")
    seen = after & np.isfinite(fl[:, 0])
    if scen.free:
        out["phantom_xy_rms"] = float(np.sqrt(np.mean(np.sum(f[after, :2] ** 2, axis=1))))
        out["learned_phantom_xy_rms"] = (
            float(np.sqrt(np.mean(np.sum(fl[seen, :2] ** 2, axis=1)))) if seen.any() else math.nan
        )
    if scen.pushed:
        win = (t >= PUSH_START + SETTLE) & (t < PUSH_END)
        err = f[win, :2] - np.asarray(scen.force)[:2]
        out["push_err_rmse"] = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
        lw = win & np.isfinite(fl[:, 0])
        lerr = fl[lw, :2] - np.asarray(scen.force)[:2]
        out["learned_push_err_rmse"] = (
            float(np.sqrt(np.mean(np.sum(lerr**2, axis=1)))) if lw.any() else math.nan
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--plants", nargs="+", default=list(PLANTS), choices=list(PLANTS))
    ap.add_argument("--trunk-wrench", default="wrench", choices=["wrench", "force"])
    ap.add_argument("--low", default="go1_low", help="low level (shipped name or path)")
    ap.add_argument("--high", default="go1_high_b10", help="high level (shipped name or path)")
    ap.add_argument(
        "--observer",
        nargs="*",
        default=[],
        metavar="KEY=VALUE",
        help="ObserverConfig fields over the defaults (e.g. force_band=0)",
    )
    ap.add_argument(
        "--params-only",
        action="store_true",
        help="after calibration, the observer keeps its settings (the calibration's "
        "parameters alone, not the observer settings it names)",
    )
    ap.add_argument(
        "--learned-force",
        default=None,
        help="ControllerConfig.learned_force: a proprioceptive force estimator (shipped "
        "name, e.g. go1_force_net, or path) in place of the policy head's force",
    )
    ap.add_argument(
        "--compliance",
        default="hybrid",
        choices=["hybrid", "analytic", "none"],
        help="the controller: the hybrid (default), the analytic law alone, or the low "
        "level alone (what the policy survives without any compliance)",
    )
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    t0 = time.perf_counter()
    cfg = _config(args.trunk_wrench, **dict(parse_assignment(a) for a in args.observer))
    cfg = dataclasses.replace(cfg, learned_force=args.learned_force)
    rows, cal_info = [], {}
    for name in args.plants:
        plant = PLANTS[name]
        cal, cpu = calibrated(plant, low_name=args.low)
        cal_info[name] = {"cpu_s": cpu, **cal.to_dict()}
        if args.params_only:
            cal = dataclasses.replace(cal, observer={})
        for scen_name, scen in SCENARIOS.items():
            models = [("before", None), ("after", cal)]
            if scen.free:
                models.append(("own", plant))
            for model, params in models:
                r = run(
                    plant, params, scen, args.seconds, cfg, args.low, args.high, cal.observer,
                    args.compliance,
                )  # fmt: skip
                rows.append({"plant": name, "scenario": scen_name, "model": model, **r})
    print(
        "| plant | scenario | observer model | phantom xy RMS (N) | push error (N) | "
        "learned: phantom / push error (N) | agree <= 3 N (%) | "
        "learned / analytic / none / safe (%) | up |"
    )
    print("| --- | --- | --- | ---: | ---: | ---: | ---: | --- | --- |")
    for r in rows:
        ph = f"{r['phantom_xy_rms']:.2f}" if "phantom_xy_rms" in r else ""
        pe = f"{r['push_err_rmse']:.2f}" if "push_err_rmse" in r else ""
        lp = r.get("learned_phantom_xy_rms", r.get("learned_push_err_rmse"))
        lp = f"{lp:.2f}" if lp is not None else ""
        modes = " / ".join(f"{100 * r['modes'][m.value]:.0f}" for m in Mode)
        up = "yes" if r["survived"] else "no"
        print(
            f"| {r['plant']} | {r['scenario']} | {r['model']} | {ph} | {pe} | {lp} | "
            f"{100 * r['agree_3n']:.0f} | {modes} | {up} |"
        )

    def worst(key: str, walking: bool) -> float:
        vals = [
            r[key]
            for r in rows
            if r["model"] == "after" and key in r and (SCENARIOS[r["scenario"]].vx > 0) == walking
        ]
        return max(vals) if vals else float("nan")

    kicks = {}
    for r in rows:
        if r["model"] == "after" and SCENARIOS[r["scenario"]].kick:
            kicks.setdefault(r["plant"], []).append(r["survived"])
    kick_min = min(float(np.mean(v)) for v in kicks.values())
    print(
        "kicks survived after calibration: "
        + ", ".join(f"{p} {sum(v)} of {len(v)}" for p, v in kicks.items())
    )
    print(
        f"({time.perf_counter() - t0:.0f} s; calibration "
        f"{max(c['cpu_s'] for c in cal_info.values()):.2f} s CPU at most; "
        f"trunk_wrench={args.trunk_wrench})"
    )
    print(
        f"plant_mismatch plants={len(args.plants)} "
        f"worst_phantom_stand={worst('phantom_xy_rms', False):.2f} "
        f"worst_phantom_walk={worst('phantom_xy_rms', True):.2f} "
        f"worst_push_stand={worst('push_err_rmse', False):.2f} "
        f"worst_push_walk={worst('push_err_rmse', True):.2f} "
        f"kick_survival_min={kick_min:.2f}"
    )
    free = [r for r in rows if r["model"] == "after" and SCENARIOS[r["scenario"]].free]
    walk_phantom = [r["learned_phantom_xy_rms"] for r in free if SCENARIOS[r["scenario"]].vx > 0]
    print(
        f"plant_mismatch_learned agree_3n_min={np.nanmin([r['agree_3n'] for r in free]):.2f} "
        f"learned_free_min={min(r['modes']['learned'] for r in free):.2f} "
        "learned_phantom_walk_max="
        f"{np.nanmax(walk_phantom):.2f}"
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"args": vars(args), "rows": rows, "calibration": cal_info}, f, indent=2)


if __name__ == "__main__":
    main()
