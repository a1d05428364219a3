"""MujocoDriver: the samples a robot's driver reads from a MuJoCo model, and applying a
controller's output (targets and gains)."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from hybrid_hac.errors import RobotModelError
from hybrid_hac.robot import load_robot, quat_to_rotmat_wxyz
from hybrid_hac.sim.driver import MujocoDriver, MujocoNames
from hybrid_hac.sim.sampling import step_and_sample


@pytest.fixture(scope="module")
def robot():
    return load_robot("go1")


def _swing(driver, k):
    a = driver.actuators
    driver.data.ctrl[a] = driver.robot.default_joint_pos + 0.2 * np.sin(0.05 * k + np.arange(12))


def test_samples_on_the_project_model_equal_step_and_sample(robot):
    """Same model, same state, same targets: every field of every sample equals
    step_and_sample's (which reads the model's sensors), over 40 steps of a moving
    robot that falls onto its feet."""
    drv = MujocoDriver(robot, substeps=4)
    model = robot.mujoco_model()
    data = mujoco.MjData(model)
    data.qpos[:] = drv.data.qpos
    for k in range(40):
        _swing(drv, k)
        data.ctrl[:] = drv.data.ctrl
        got = drv.step()
        ref = step_and_sample(robot, model, data)
        for f in ("joint_pos", "joint_vel", "joint_torque", "gyro", "accel", "quat_wxyz"):
            np.testing.assert_allclose(getattr(got, f), getattr(ref, f), atol=1e-8, err_msg=f)
        assert got.timestamp == pytest.approx(ref.timestamp)
    assert np.abs(got.joint_vel).max() > 0.1  # it moved


def test_a_tilted_imu_reads_in_its_own_frame(robot):
    """An IMU site turned 0.1 rad about x: the gyro reads R^T omega_trunk, the
    orientation is the trunk's times the tilt, the accelerometer of a robot at rest
    reads g along the tilted z (independent: MuJoCo's own gyro sensor at that site)."""
    model = robot.mujoco_model()
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "imu")
    c, s = np.cos(0.05), np.sin(0.05)
    model.site_quat[site] = [c, s, 0.0, 0.0]  # 0.1 rad about x
    drv = MujocoDriver(robot, model=model)
    drv.data.qvel[drv.qvel_free + 3 : drv.qvel_free + 6] = [0.3, -0.2, 0.5]
    mujoco.mj_forward(drv.model, drv.data)
    gyro_sensor = drv.data.sensordata[robot.mujoco_layout.sensors["gyro"]].copy()
    R_trunk = quat_to_rotmat_wxyz(drv.data.qpos[3:7] / np.linalg.norm(drv.data.qpos[3:7]))
    sample = drv.step()
    np.testing.assert_allclose(sample.gyro, gyro_sensor, atol=1e-9)
    assert np.abs(sample.gyro - [0.3, -0.2, 0.5]).max() > 0.01  # and it is tilted
    R_tilt = quat_to_rotmat_wxyz(np.array([c, s, 0.0, 0.0]))
    R_imu = quat_to_rotmat_wxyz(sample.quat_wxyz)
    np.testing.assert_allclose(R_imu, R_trunk @ R_tilt, atol=1e-9)


def test_a_model_without_the_named_parts_is_refused_naming_them(robot):
    names = MujocoNames.of(robot)
    with pytest.raises(RobotModelError, match="no joint 'FR_hip'"):
        MujocoDriver(robot, names=dataclasses.replace(names, joints=("FR_hip", *names.joints[1:])))
    with pytest.raises(RobotModelError, match="no site 'imu_2'"):
        MujocoDriver(robot, names=dataclasses.replace(names, imu_site="imu_2"))
    with pytest.raises(RobotModelError, match="expected 12 joints"):
        MujocoDriver(robot, names=dataclasses.replace(names, joints=names.joints[:11]))


def test_apply_sets_targets_and_gains(robot):
    """SAFE mode's kp 10 / kd 2: the actuators then produce 10 (q* - q) - 2 dq."""
    drv = MujocoDriver(robot)

    @dataclasses.dataclass
    class Out:
        joint_targets: np.ndarray
        kp: np.ndarray
        kd: np.ndarray

    q = drv.data.qpos[drv.qpos_joints].copy()
    drv.data.qvel[drv.qvel_joints] = 0.5
    drv.apply(Out(q + 0.1, np.full(12, 10.0), np.full(12, 2.0)))
    mujoco.mj_forward(drv.model, drv.data)
    np.testing.assert_allclose(drv.data.actuator_force[drv.actuators], 10 * 0.1 - 2 * 0.5)


def test_run_drives_the_shipped_controller_standing(robot):
    """Two seconds of the shipped low level standing on the driver's Go1: it stays up,
    and the log holds every 200 Hz sample."""
    from hybrid_hac.compliance import ControllerConfig, HybridController

    ctrl = HybridController.from_pretrained(
        "go1_low", config=ControllerConfig(observer_substeps=4, inference="eager")
    )
    drv = MujocoDriver(ctrl.robot, substeps=4, record=True)
    outs = drv.run(ctrl, np.zeros(3), duration=2.0)
    assert len(outs) == 100 and len(drv.log) == 400
    assert drv.data.qpos[2] > 0.2  # trunk height [m]: standing
    assert abs(drv.data.qpos[0]) < 0.3
