"""The robot carried on by its model while its sensors fail (the model bridge).

When the joints' readings are lost (NaN, or the whole stream frozen) the low-level
policy has nothing to walk on, and a replayed gait cycle cannot react to what the
robot does: a robot in a push's transient (accelerating, its gait bent) tips over on
it. :class:`StatePredictor` is a MuJoCo copy of the robot (the controller's
:class:`~hybrid_hac.robot.RobotModel`, on flat ground) started from the last good
sample, with the observer's trunk velocity and external force: each control period
it is driven by the targets the robot was given, pushed by that force, and its trunk
orientation and body rates are reset to the IMU's while those still read (a
joints-only fault). Its joints (and, blind, its trunk) are what the policy walks on
until the data return or the ladder sits the robot down.

It predicts for a second or two at most: flat ground, the model's masses and
actuators, the push held constant. Past that the ladder's sit-down takes over in any
case.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from hybrid_hac.errors import ConfigError
from hybrid_hac.estimation.types import ProprioSample
from hybrid_hac.robot import RobotModel, mujoco_layout

__all__ = ["StatePredictor"]


class StatePredictor:
    """A MuJoCo copy of the robot driven blind (see the module docstring).

    Args:
        robot: the robot's model (its ``mujoco_model()`` on a plane at z = 0).
        dt: the control period [s], a whole number of the model's physics steps.
    """

    def __init__(self, robot: RobotModel, dt: float) -> None:
        self.robot = robot
        self.model = robot.mujoco_model()
        self.data = mujoco.MjData(self.model)
        n = dt / self.model.opt.timestep
        if not (n >= 1 and abs(n - round(n)) < 1e-6):
            raise ConfigError(
                f"StatePredictor.dt: expected a whole number of physics steps of "
                f"{self.model.opt.timestep} s, got {dt!r}"
            )
        self.substeps = round(n)
        lay = mujoco_layout(robot, self.model)
        self._qj, self._vj, self._act = lay.qpos_joints, lay.qvel_joints, lay.actuators
        self._trunk = lay.trunk_body
        self._feet = lay.foot_geoms
        self._sink = self._standing_sink()
        self.running = False
        """Whether :meth:`start` gave it a state that it still holds (finite, upright)."""

    def _standing_sink(self) -> float:
        """How far the model's feet sink into its ground when it stands [m] (MuJoCo's
        soft contact carries the weight on a penetration): a state started with the
        lowest foot there, not on the surface, starts on the contact forces it had."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[2] = self.robot.trunk_height + 0.02
        d.qpos[3] = 1.0
        d.qpos[self._qj] = self.robot.default_joint_pos
        d.ctrl[self._act] = self.robot.default_joint_pos
        for _ in range(round(1.0 / m.opt.timestep)):
            mujoco.mj_step(m, d)
        mujoco.mj_kinematics(m, d)
        return float(np.min(d.geom_xpos[self._feet, 2] - m.geom_size[self._feet, 0]))

    def start(
        self,
        sample: ProprioSample,
        velocity_world: np.ndarray | None,
        force_world: np.ndarray | None,
    ) -> None:
        """Take the robot's state from its last good sample.

        Args:
            sample: the last good sample (joints, orientation, body rates).
            velocity_world: (3,) the trunk's velocity [m/s] (the observer's), or None
                (at rest).
            force_world: (3,) the external force on the trunk [N] (the observer's),
                held for the whole prediction, or None (none).
        """
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[3:7] = np.asarray(sample.quat_wxyz, dtype=np.float64)
        d.qpos[self._qj] = sample.joint_pos
        mujoco.mj_kinematics(m, d)
        bottom = d.geom_xpos[self._feet, 2] - m.geom_size[self._feet, 0]
        surface = -float(bottom.min())  # the trunk height with the lowest foot on the ground
        v = np.zeros(3) if velocity_world is None else np.asarray(velocity_world, float)
        d.qvel[0:3] = v if np.isfinite(v).all() else 0.0
        d.qvel[3:6] = sample.gyro  # the free joint's angular velocity is in its body frame
        d.qvel[self._vj] = sample.joint_vel
        f = np.zeros(3) if force_world is None else np.asarray(force_world, float)
        d.xfrc_applied[:] = 0.0
        d.xfrc_applied[self._trunk, 0:3] = f if np.isfinite(f).all() else 0.0
        d.ctrl[self._act] = sample.joint_pos
        d.qpos[2] = surface + self._sink
        mujoco.mj_forward(m, d)
        self.running = bool(np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all())

    def step(
        self,
        targets: np.ndarray,
        quat_wxyz: np.ndarray | None = None,
        gyro: np.ndarray | None = None,
    ) -> None:
        """One control period driven by ``targets`` (12,) [rad] at the walking gains;
        then, when given, the trunk's orientation and body rates [rad/s] are the IMU's.
        A state that is no longer finite or upright ends the prediction
        (:attr:`running` False)."""
        if not self.running:
            return
        m, d = self.model, self.data
        d.ctrl[self._act] = targets
        for _ in range(self.substeps):
            mujoco.mj_step(m, d)
        if quat_wxyz is not None:
            d.qpos[3:7] = quat_wxyz
        if gyro is not None:
            d.qvel[3:6] = gyro
        mujoco.mj_kinematics(m, d)
        _, x, y, _ = d.qpos[3:7]
        upright = 1.0 - 2.0 * (x * x + y * y)  # the trunk z axis' vertical component
        self.running = bool(
            np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all() and upright > 0.5
        )

    @property
    def velocity_world(self) -> np.ndarray:
        """(3,) the predicted trunk velocity, world frame [m/s]."""
        return self.data.qvel[0:3].copy()

    def sample(self, like: ProprioSample) -> ProprioSample:
        """``like`` (the sensors' sample) with the predicted joints, orientation and
        body rates in place of its own (its torques, accelerometer and time kept)."""
        d = self.data
        q = d.qpos[3:7].copy()
        q /= math.sqrt(float(q @ q))
        return ProprioSample(
            joint_pos=d.qpos[self._qj].copy(),
            joint_vel=d.qvel[self._vj].copy(),
            joint_torque=like.joint_torque,
            gyro=d.qvel[3:6].copy(),
            accel=like.accel,
            quat_wxyz=q,
            timestamp=like.timestamp,
            contacts=like.contacts,
        )
