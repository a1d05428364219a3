"""Calibration: a simulated Go1 with known joint damping, friction and armature and a
payload walks for 15 s; the parameters come back from its log, and the observer given
them stops reading phantom forces. Bad logs (a push among them) are refused, naming
what is wrong, and write nothing."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from hybrid_hac.cli import main
from hybrid_hac.compliance import ControllerConfig, HybridController
from hybrid_hac.errors import InputError
from hybrid_hac.estimation.calibration import Calibration, calibrate, load_log
from hybrid_hac.robot import load_robot
from hybrid_hac.robot_params import RobotParams
from hybrid_hac.sim.driver import MujocoDriver

TRUTH = RobotParams(
    joint_damping=tuple(np.linspace(1.0, 2.0, 12)),
    joint_friction=(0.3,) * 12,
    armature=tuple(np.linspace(0.005, 0.015, 12)),
    payload_mass=1.5,
    payload_position=(0.06, -0.03, 0.04),
    imu_position=(0.0, -0.04, -0.00617),
)
"""The plant: a Go1 whose joints are not the URDF's (0.01 N m s/rad, 0.2 N m, none),
carrying a 1.5 kg payload off its trunk's centre of mass, its IMU 1.6 cm forward and
2.7 cm to the left of the URDF's (at the URDF's height)."""


def _command(t):  # forward, sideways and turning, so that every joint swings both ways
    return [0.3 + 0.4 * np.sin(0.5 * t), 0.2 * np.sin(0.3 * t), 0.3 * np.sin(0.7 * t)]


@pytest.fixture(scope="module")
def walk():
    """15 s of the shipped low level walking the plant (200 Hz log), and the loaded
    controller (compliance off: nothing corrects the command)."""
    cfg = ControllerConfig(observer_substeps=4, inference="eager")
    ctrl = HybridController.from_pretrained("go1_low", config=cfg, compliance="none")
    drv = MujocoDriver(load_robot("go1", TRUTH), substeps=4, record=True)
    drv.run(ctrl, _command, duration=15.0)
    assert drv.data.qpos[2] > 0.2  # it walked the whole log
    return ctrl, drv


def test_calibration_recovers_the_plants_joints_within_tolerance(walk):
    """Damping within 10 % and armature within 25 % of the truth on every joint;
    Coulomb friction within 0.1 N m (MuJoCo's friction loss is a soft constraint, not
    the fit's smooth sign: it builds up over 0.05-3 rad/s, so the fit leaves out the
    samples slower than ``min_speed``; with all of them the friction found is up to
    0.16 N m short and the difference is taken as damping); each joint's residual
    falls tenfold; under 5 s of CPU."""
    _, drv = walk
    t0 = time.process_time()
    cal = calibrate(drv.log, load_robot("go1"))
    assert time.process_time() - t0 < 5.0
    p = cal.params
    np.testing.assert_allclose(p.joint_damping, TRUTH.joint_damping, rtol=0.10)
    np.testing.assert_allclose(p.armature, TRUTH.armature, rtol=0.25)
    np.testing.assert_allclose(p.joint_friction, TRUTH.joint_friction, atol=0.1)
    slow = calibrate(drv.log, load_robot("go1"), min_speed=0.0).params
    short = np.asarray(TRUTH.joint_friction) - np.asarray(slow.joint_friction)
    assert (
        short.max() > 0.12
        and short.max() > 1.5 * np.abs(np.asarray(p.joint_friction) - TRUTH.joint_friction).max()
    )
    assert (np.array(cal.residual_rms_after) < 0.1 * np.array(cal.residual_rms_before)).all()
    assert min(cal.swing_samples) >= 100 and cal.duration == pytest.approx(15.0, abs=0.01)
    assert any("rotational inertia" in u for u in cal.unidentified)


def test_calibration_finds_the_payload_as_an_equivalent_trunk(walk):
    """The payload comes back as the trunk's mass offset (within 0.1 kg of 1.5 kg) and
    its centre-of-mass shift: the equivalent trunk's COM, worked out by hand from the
    URDF's trunk (m0, c0) and the payload, within 3 mm across and 6 mm vertically.
    The trunk rows' vertical residual falls at least fourfold."""
    _, drv = walk
    robot = load_robot("go1")
    cal = calibrate(drv.log, robot)
    m0 = robot.pin_model.inertias[1].mass
    c0 = np.asarray(robot.pin_model.inertias[1].lever)
    mp, rp = TRUTH.payload_mass, np.asarray(TRUTH.payload_position)
    shift = (m0 * c0 + mp * rp) / (m0 + mp) - c0  # about (+2.4, -1.6, +1.6) cm
    assert cal.params.trunk_mass_offset == pytest.approx(mp, abs=0.1)
    np.testing.assert_allclose(cal.params.trunk_com_offset[:2], shift[:2], atol=0.003)
    assert cal.params.trunk_com_offset[2] == pytest.approx(shift[2], abs=0.006)
    assert cal.trunk_residual_rms_after[2] < 0.25 * cal.trunk_residual_rms_before[2]
    assert max(cal.trunk_std) < 0.01
    # the IMU across (its height is the URDF's: not separable from the COM's height)
    np.testing.assert_allclose(cal.params.imu_position[:2], TRUTH.imu_position[:2], atol=0.004)
    assert cal.params.imu_position[2] == pytest.approx(robot.imu_position[2])


def test_the_calibrated_observer_reads_no_phantom_force(walk):
    """The same plant walking at 1 m/s with nobody pushing: the observer with the
    URDF's joints reads > 10 N of horizontal force, with the calibrated ones < 3 N
    (from_pretrained(calibration=...) with the saved file)."""
    ctrl, drv = walk
    cal = calibrate(drv.log, load_robot("go1"))
    path = cal.save(drv_path := _tmp_json())
    assert Calibration.load(drv_path) == cal
    phantom = {}
    for name, calib in (("urdf", None), ("calibrated", path)):
        c = HybridController.from_pretrained(
            "go1_low", config=ctrl.config, compliance="none", calibration=calib
        )
        outs = MujocoDriver(load_robot("go1", TRUTH), substeps=4).run(c, [1.0, 0, 0], 4.0)
        f = np.array([o.observer.force_body[:2] for o in outs[100:]])
        phantom[name] = float(np.sqrt(np.mean(np.sum(f**2, axis=1))))
    assert phantom["urdf"] > 10.0 and phantom["calibrated"] < 3.0, phantom


def test_the_calibration_names_the_observer_settings_its_parameters_hold_under(walk):
    """The interval friction rule, and a band that holds the calibrated observer's
    force wobble on the log: the share of its force within the band of the 1 s moving
    mean, counted here from its own run of the observer, is 95 %. With them the same
    plant's walk at 1 m/s reads less phantom force than with the parameters alone,
    and a 25 N push is read within 2.5 N from 0.3 s after its onset."""
    from hybrid_hac.estimation import ExternalForceObserver

    ctrl, drv = walk
    cal = calibrate(drv.log, load_robot("go1"))
    band = cal.observer["force_band"]
    assert cal.observer["friction_velocity"] == "interval"
    assert band == pytest.approx(cal.force_wobble_p95, abs=1e-3)
    assert 0.5 < band < 10.0 and cal.force_wobble_rms < band
    obs = ExternalForceObserver(
        load_robot("go1", cal.params), 0.005, friction_velocity="interval", strict=False
    )
    f = np.array([obs.update(s).force_world for s in drv.log])[400:]
    mean = np.array([f[i : i + 200].mean(axis=0) for i in range(len(f) - 199)])
    inside = np.linalg.norm(f[100 : 100 + len(mean)] - mean, axis=1) <= band
    assert inside.mean() == pytest.approx(0.95, abs=0.005)
    read = {}
    for name, calib in (("params", dataclasses.replace(cal, observer={})), ("named", cal)):
        c = HybridController.from_pretrained(
            "go1_low", config=ctrl.config, compliance="none", calibration=calib
        )
        outs = MujocoDriver(load_robot("go1", TRUTH), substeps=4).run(c, [1.0, 0, 0], 4.0)
        f = np.array([o.observer.force_world[:2] for o in outs[100:]])
        read[name] = float(np.sqrt(np.mean(np.sum(f**2, axis=1))))
    assert read["named"] < read["params"], read

    def push(t, d):
        d.data.xfrc_applied[d.trunk, 1] = 25.0 if t >= 1.5 else 0.0

    c = HybridController.from_pretrained(
        "go1_low", config=ctrl.config, compliance="none", calibration=cal
    )
    outs = MujocoDriver(load_robot("go1", TRUTH), substeps=4).run(c, [0.5, 0, 0], 3.5, push)
    err = [o.observer.force_world[:2] - [0.0, 25.0] for o in outs if o.t >= 1.8]
    assert float(np.sqrt(np.mean(np.sum(np.square(err), axis=1)))) < 2.5


def test_a_log_too_short_for_the_wobble_gets_no_band(walk):
    _, drv = walk
    cal = calibrate(drv.log[:700], load_robot("go1"), min_duration=3.0)
    assert cal.observer == {"friction_velocity": "interval"}
    assert cal.force_wobble_p95 is None
    assert any(u.startswith("force_band: the log holds under 4 s") for u in cal.unidentified)


def test_from_pretrained_takes_the_calibrations_observer_settings_over_defaults_only(
    caplog, tmp_path
):
    """Fields at their default take the calibration's value; a field the config set
    is kept, with a warning naming both; an unknown setting is refused by name; a
    file written before the settings were stored loads with the interval rule."""
    from hybrid_hac.compliance.controller import with_calibrated_observer
    from hybrid_hac.errors import ConfigError
    from hybrid_hac.estimation import ObserverConfig

    cal = Calibration(
        params=RobotParams(), residual_rms_before=(), residual_rms_after=(),
        swing_samples=(), unidentified=(), duration=15.0,
        observer={"friction_velocity": "interval", "force_band": 3.5},
    )  # fmt: skip
    c = HybridController.from_pretrained("go1_low", compliance="none", calibration=cal)
    assert (c.config.observer.friction_velocity, c.config.observer.force_band) == (
        "interval", 3.5,
    )  # fmt: skip
    mine = ControllerConfig(observer=ObserverConfig(force_band=2.0))
    with caplog.at_level("WARNING"):
        kept = with_calibrated_observer(mine, cal.observer)
    assert kept.observer.force_band == 2.0 and kept.observer.friction_velocity == "interval"
    assert "force_band: the config's 2.0 kept; the calibration names 3.5" in caplog.text
    with pytest.raises(ConfigError, match=r"unknown \['force_bnad'\]"):
        with_calibrated_observer(mine, {"force_bnad": 1.0})
    import json

    d = cal.to_dict()
    del d["observer"], d["force_wobble_rms"], d["force_wobble_p95"]
    (tmp_path / "old.json").write_text(json.dumps(d))
    assert Calibration.load(tmp_path / "old.json").observer == {"friction_velocity": "interval"}


def _tmp_json():
    import tempfile
    from pathlib import Path

    return Path(tempfile.mkdtemp()) / "calibration.json"


def test_bad_logs_are_refused_naming_the_problem(walk):
    _, drv = walk
    robot = load_robot("go1")
    log = drv.log
    with pytest.raises(InputError, match=r"covers 2\.00 s; expected at least 10 s"):
        calibrate(log[:401], robot)
    nan = list(log)
    nan[500] = dataclasses.replace(nan[500], joint_vel=np.full(12, np.nan))
    with pytest.raises(InputError, match="sample 500 is not usable: joint_vel: holds NaN"):
        calibrate(nan, robot)
    back = list(log)
    back[700] = dataclasses.replace(back[700], timestamp=0.0)
    with pytest.raises(InputError, match="time does not advance at sample 700"):
        calibrate(back, robot)
    fallen = list(log)
    fallen[900] = dataclasses.replace(fallen[900], quat_wxyz=np.array([0.0, 1.0, 0.0, 0.0]))
    with pytest.raises(InputError, match="it fell"):
        calibrate(fallen, robot)
    with pytest.raises(InputError, match=r"min_speed: expected a speed >= 0 \[rad/s\], got -1"):
        calibrate(log, robot, min_speed=-1.0)


def test_a_log_with_a_push_is_refused(walk):
    """12 s of the same plant walking, someone pushing it sideways with 15 N for 3 s:
    the message names the force and when."""
    ctrl, _ = walk
    drv = MujocoDriver(load_robot("go1", TRUTH), substeps=4, record=True)

    def push(t, d):
        d.data.xfrc_applied[d.trunk, 1] = 15.0 if 5.0 <= t < 8.0 else 0.0

    drv.run(ctrl, _command, duration=12.0, disturb=push)
    with pytest.raises(InputError, match=r"an external force of 1\d\.\d N .* t = [5-7]\."):
        calibrate(drv.log, load_robot("go1"))


def test_the_command_line_writes_a_calibration_and_nothing_for_a_bad_log(walk, tmp_path):
    _, drv = walk
    log = drv.save_log(tmp_path / "walk.npz")
    assert len(load_log(log)) == len(drv.log)
    out = tmp_path / "calib.json"
    assert main(["calibrate", str(log), "-o", str(out)]) == 0
    assert Calibration.load(out).params.joint_damping is not None
    short = tmp_path / "short.npz"
    from hybrid_hac.estimation.calibration import save_log

    save_log(drv.log[:100], short)
    bad_out = tmp_path / "bad.json"
    assert main(["calibrate", str(short), "-o", str(bad_out)]) == 2
    assert not bad_out.exists()
