"""BaseVelocityKF: leg kinematics, noise weighting, fast path = filterpy, MuJoCo truth."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from hybrid_hac.errors import ConfigError
from hybrid_hac.estimation import BaseVelocityKF, ContactKinematics
from hybrid_hac.robot import load_robot, quat_to_rotmat_wxyz


@pytest.fixture(scope="module")
def robot():
    return load_robot("go1")


def test_leg_measurement_is_base_velocity_when_feet_are_still(robot):
    """Joint velocities chosen so that every contact point is still: each leg reads v."""
    rng = np.random.default_rng(0)
    kf = BaseVelocityKF(robot, dt=0.005)
    kin = ContactKinematics(robot)
    for _ in range(5):
        q = pin.neutral(robot.pin_model)
        quat = np.array([1.0, *rng.uniform(-0.2, 0.2, 3)])
        quat /= np.linalg.norm(quat)
        q[3:7] = [*quat[1:], quat[0]]
        q[robot.pin_joint_q_index] = robot.default_joint_pos + rng.uniform(-0.2, 0.2, 12)
        J = kin.compute(q).copy()
        v = np.zeros(18)
        v[0:6] = rng.normal(scale=0.5, size=6)
        for i, cols in enumerate(robot.pin_joint_v_index.reshape(4, 3)):
            # J_leg dq = -J_base v_base
            v[cols] = np.linalg.solve(J[i][:, cols], -J[i][:, 0:6] @ v[0:6])
        np.testing.assert_allclose(np.einsum("kij,j->ki", J, v), 0.0, atol=1e-12)
        legs = kf.leg_measurements(J, v[3:6], v[6:])
        v_world = quat_to_rotmat_wxyz(quat) @ v[0:3]
        np.testing.assert_allclose(legs, np.tile(v_world, (4, 1)), atol=1e-12)


def test_noise_weighting_and_transition(robot):
    kf = BaseVelocityKF(
        robot, dt=0.01, leg_velocity_noise=0.1, transition_noise_scale=10.0, transition_time=0.05
    )
    legs = np.array([[1.0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]])
    kf.correct(legs, np.array([1.0, 0.5, 0.0, 1.0]))
    # Just touched down: variance 0.01 / c * 10.
    np.testing.assert_allclose(kf.leg_std, [np.sqrt(0.1), np.sqrt(0.2), np.inf, np.sqrt(0.1)])
    for _ in range(6):
        kf.predict(np.eye(3), np.array([0, 0, 9.81]))
    kf.correct(legs, np.array([1.0, 0.5, 0.0, 1.0]))
    np.testing.assert_allclose(kf.leg_std, [0.1, np.sqrt(0.02), np.inf, 0.1])
    # The information-weighted mean: leg 0 holds weight 1 / (1 + 0.5 + 1) of the x.
    kf3 = BaseVelocityKF(robot, dt=0.01, leg_velocity_noise=0.1, transition_noise_scale=1.0)
    kf3.reset(np.zeros(3))
    kf3.kf.P = np.eye(3) * 1e6  # nearly no prior
    kf3.correct(legs, np.array([1.0, 0.5, 0.0, 1.0]))
    assert kf3.velocity_world[0] == pytest.approx(1.0 / 2.5, rel=1e-4)


def test_fast_path_equals_filterpy(robot):
    rng = np.random.default_rng(1)
    a = BaseVelocityKF(robot, dt=0.005, fast=True)
    b = BaseVelocityKF(robot, dt=0.005, fast=False)
    for k in range(200):
        quat = np.array([1.0, *rng.uniform(-0.1, 0.1, 3)])
        quat /= np.linalg.norm(quat)
        args = (
            quat,
            rng.normal(scale=0.3, size=3),
            rng.normal(size=3) + [0, 0, 9.81],
            robot.default_joint_pos + rng.uniform(-0.1, 0.1, 12),
            rng.normal(scale=0.5, size=12),
            rng.uniform(-0.5, 1.5, 4) * (k % 7 != 0),
        )
        va, vb = a.update(*args), b.update(*args)
        np.testing.assert_allclose(va, vb, atol=1e-12)
        np.testing.assert_allclose(a.kf.P, b.kf.P, atol=1e-14)


def test_tracks_mujoco_trunk_velocity(robot):
    """Standing Go1 pushed sideways: the KF follows the true trunk velocity."""
    m = robot.mujoco_model()
    d = mujoco.MjData(m)
    layout = robot.mujoco_layout
    sens = layout.sensors
    d.qpos[:] = robot.default_mujoco_qpos()
    d.ctrl[:] = robot.default_joint_pos
    for _ in range(100):  # land
        mujoco.mj_step(m, d)
    kf = BaseVelocityKF(robot, dt=m.opt.timestep)
    kf.reset(d.qvel[0:3])
    err = []
    for k in range(400):
        t = k * m.opt.timestep
        d.xfrc_applied[layout.trunk_body, :3] = [0.0, 25.0 * np.sin(2 * np.pi * t), 0.0]
        mujoco.mj_step(m, d)
        v = kf.update(
            d.qpos[3:7],
            d.sensordata[sens["gyro"]],
            d.sensordata[sens["accel"]],
            d.qpos[layout.qpos_joints],
            d.qvel[layout.qvel_joints],
            np.ones(4),
        )
        err.append(v - d.qvel[0:3])
    err = np.array(err)
    speed = np.abs(d.qvel[0:3]).max()
    rms = np.sqrt((err**2).mean(axis=0))
    assert np.all(rms < 0.02), rms  # [m/s]; the trunk sways at up to ~0.1 m/s
    assert speed < 1.0


def test_config_errors(robot):
    with pytest.raises(ConfigError, match="dt"):
        BaseVelocityKF(robot, dt=-1.0)
    with pytest.raises(ConfigError, match="leg_velocity_noise"):
        BaseVelocityKF(robot, dt=0.01, leg_velocity_noise=0.0)
