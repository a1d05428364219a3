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


def test_imu_lever_arm_on_a_spinning_trunk(robot):
    """The trunk spins about its own origin (v_origin = 0) at a varying yaw rate; the
    accelerometer 6.7 cm off the origin reads the tangential and centripetal terms.
    With the gyro the KF's prediction keeps v = 0 (to the rule's error); without it
    the IMU's own velocity (omega x r, up to 0.2 m/s here) leaks in."""
    r = robot.imu_position
    assert np.linalg.norm(r) > 0.05
    dt = 0.005
    with_gyro = BaseVelocityKF(robot, dt)
    without = BaseVelocityKF(robot, dt)
    worst_with, worst_without = 0.0, 0.0
    yaw = 0.0
    for k in range(400):
        t = k * dt
        wz, dwz = 3.0 * np.sin(2 * np.pi * t), 3.0 * 2 * np.pi * np.cos(2 * np.pi * t)
        w, dw = np.array([0.0, 0.0, wz]), np.array([0.0, 0.0, dwz])
        c, s = np.cos(yaw), np.sin(yaw)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        # Specific force at the IMU (trunk frame): dw x r + w x (w x r) + g up.
        acc = np.cross(dw, r) + np.cross(w, np.cross(w, r)) + np.array([0.0, 0.0, 9.81])
        with_gyro.predict(R, acc, None, w)
        without.predict(R, acc, None)
        worst_with = max(worst_with, np.abs(with_gyro.velocity_world).max())
        worst_without = max(worst_without, np.abs(without.velocity_world).max())
        yaw += wz * dt
    assert worst_with < 0.02  # the left rule's error on a 1 Hz yaw-rate swing
    assert worst_without > 0.1


def test_outlier_gate_drops_a_leg_in_swing(robot):
    """Three stance legs agree on 0.5 m/s; a fourth (still counted in stance after its
    lift-off) reports the swing velocity. Gated, the estimate stays at 0.5 m/s."""
    truth = np.array([0.5, 0.0, 0.0])
    legs = np.tile(truth, (4, 1))
    legs[2] = [-1.5, 0.3, 0.4]
    gated = BaseVelocityKF(robot, 0.005)
    plain = BaseVelocityKF(robot, 0.005, outlier_gate=None)
    for kf in (gated, plain):
        kf.reset(truth)
        for _ in range(50):
            kf.predict(np.eye(3), np.array([0.0, 0.0, 9.81]))
            kf.correct(legs, np.ones(4))
    # (the first corrections, while P is still the initial 0.5 m/s, let it in a little)
    np.testing.assert_allclose(gated.velocity_world, truth, atol=1e-3)
    assert np.linalg.norm(plain.velocity_world - truth) > 0.3
    # Every stance leg disagreeing (the trunk really changed speed): all are used.
    kf = BaseVelocityKF(robot, 0.005)
    kf.reset(truth)
    kf.predict(np.eye(3), np.array([0.0, 0.0, 9.81]))
    kf.correct(np.tile([1.5, 0.0, 0.0], (4, 1)), np.ones(4))
    assert kf.velocity_world[0] > 0.6
