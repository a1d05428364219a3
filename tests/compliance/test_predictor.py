"""The model bridge's predictor against the simulated robot it predicts.

A Go1 in MuJoCo (the driver: the robot a controller drives) walks on stepping targets
under a push; from one of its samples, with its true trunk velocity and the push, the
predictor is driven by the same targets and must stay with it for the bridge's
length: the same model, so only its own start (the trunk's height from the lowest
foot, the contacts taken afresh) and the half-step by which a sample lags the period
set them apart.
"""

from __future__ import annotations

import numpy as np
import pytest

from hybrid_hac.compliance.predictor import StatePredictor
from hybrid_hac.errors import ConfigError
from hybrid_hac.robot import load_robot, quat_to_rotmat_wxyz
from hybrid_hac.sim.driver import MujocoDriver

DT = 0.02


class _Targets:
    """Joint targets of a trot in place: calves lifted in diagonal pairs at 2 Hz."""

    def __init__(self, robot):
        self.q0 = robot.default_joint_pos

    def __call__(self, t: float) -> np.ndarray:
        q = self.q0.copy()
        phase = np.sin(2 * np.pi * 2.0 * t)
        lift = 0.4 * np.array([max(phase, 0), max(-phase, 0), max(-phase, 0), max(phase, 0)])
        q[2::3] -= lift
        q[1::3] += 0.5 * lift
        return q


class _Out:  # what MujocoDriver.apply reads
    def __init__(self, targets, robot):
        self.joint_targets = targets
        self.kp = np.full(12, robot.kp)
        self.kd = np.full(12, robot.kd)


def _tilt(qa: np.ndarray, qb: np.ndarray) -> float:
    """Angle between two orientations' trunk z axes [rad]."""
    za, zb = quat_to_rotmat_wxyz(qa)[:, 2], quat_to_rotmat_wxyz(qb)[:, 2]
    return float(np.arccos(np.clip(za @ zb, -1.0, 1.0)))


@pytest.mark.parametrize("imu", [False, True], ids=["blind", "imu"])
def test_the_prediction_stays_with_the_robot_for_the_bridge(imu):
    robot = load_robot("go1")
    drv = MujocoDriver(robot, substeps=4)
    targets = _Targets(robot)
    push = np.array([12.0, -18.0, 0.0])
    pred = StatePredictor(robot, DT)
    errors, tilts = [], []
    for k in range(round(2.6 / DT)):
        t = k * DT
        drv.data.xfrc_applied[drv.trunk, 0:3] = push if t >= 1.0 else 0.0
        *_, s = drv.period()
        if k == round(2.0 / DT):  # the last good sample
            v = drv.data.qvel[drv.qvel_free : drv.qvel_free + 3].copy()
            pred.start(s, v, push)
            assert pred.running
        elif k > round(2.0 / DT):
            pred.step(drv.data.ctrl[drv.actuators], s.quat_wxyz if imu else None,
                      s.gyro if imu else None)  # fmt: skip
            p = pred.sample(s)
            errors.append(np.abs(p.joint_pos - s.joint_pos).max())
            tilts.append(_tilt(p.quat_wxyz, s.quat_wxyz))
        drv.apply(_Out(targets(t), robot))
    assert pred.running
    errors, tilts = np.array(errors), np.array(tilts)
    # 0.6 s (30 periods): the joints within 0.03 rad on average (0.08 at worst), the
    # trunk's tilt within 0.02 rad blind (and the IMU's where it is given).
    assert np.mean(errors) < 0.04 and np.max(errors) < 0.12, errors.round(3)
    assert np.max(tilts) < (1e-6 if imu else 0.04), tilts.round(3)


def test_a_prediction_that_falls_over_ends():
    robot = load_robot("go1")
    drv = MujocoDriver(robot, substeps=4)
    *_, s = drv.period()
    pred = StatePredictor(robot, DT)
    pred.start(s, np.zeros(3), np.array([0.0, 400.0, 0.0]))  # a shove no robot stands
    steps = 0
    while pred.running and steps < 100:
        pred.step(robot.default_joint_pos)
        steps += 1
    assert not pred.running and steps < 100


def test_the_control_period_must_be_whole_physics_steps():
    with pytest.raises(ConfigError, match="whole number of physics steps"):
        StatePredictor(load_robot("go1"), 0.0123)
