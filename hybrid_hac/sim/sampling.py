"""Proprioception samples from MuJoCo: what a Go1's sensors would report.

:func:`sample_from_mujoco` reads one :class:`~hybrid_hac.estimation.ProprioSample`
from the project's robot model (its joint, gyro, accelerometer and torque sensors),
:func:`step_and_sample` steps it and reports the torque and accelerometer as the step
realized them (:mod:`hybrid_hac.sim.sensors`), and :func:`samples_from_env_proprio` /
:func:`env_proprio_samples` cut samples out of the batched
:meth:`~hybrid_hac.sim.env.LocomotionEnv.proprio`. The estimators consume these
samples and never import the simulator.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from hybrid_hac.errors import InputError
from hybrid_hac.estimation.types import SAMPLE_SHAPES, ProprioSample
from hybrid_hac.robot import RobotModel
from hybrid_hac.sim.sensors import actuator_parameters, realized_readings

__all__ = [
    "env_proprio_samples",
    "sample_from_mujoco",
    "samples_from_env_proprio",
    "step_and_sample",
]


def sample_from_mujoco(robot: RobotModel, data, timestamp: float | None = None) -> ProprioSample:
    """A :class:`ProprioSample` from one robot's ``mujoco.MjData`` (``robot.mujoco_model()``).

    Joint positions and velocities come from ``qpos``/``qvel`` in the canonical order,
    torques from the ``joint_torque`` sensor (actuator torque only: MuJoCo's joint
    friction loss and damping are not in it), gyro and accelerometer from the IMU
    sensors. The orientation is the free joint's quaternion (w, x, y, z): the
    ``trunk_quat`` sensor is a MuJoCo ``body`` frame sensor, which reports the
    orientation of the trunk's INERTIA frame, not of the trunk frame.

    MuJoCo computes ``sensordata`` at the START of ``mj_step`` and then advances
    ``qpos``/``qvel``: right after ``mj_step`` the two belong to different instants.
    Call this after ``mj_forward`` (sensors and state of one instant, as the
    simulator's :meth:`LocomotionEnv.proprio` gives them), not right after ``mj_step``.

    Args:
        robot: the robot description.
        data: ``mujoco.MjData`` of ``robot.mujoco_model()``.
        timestamp: sample time [s] (default ``data.time``).
    """
    layout = robot.mujoco_layout
    sd = data.sensordata
    sens = layout.sensors
    return ProprioSample(
        joint_pos=data.qpos[layout.qpos_joints].copy(),
        joint_vel=data.qvel[layout.qvel_joints].copy(),
        joint_torque=sd[sens["joint_torque"]].copy(),
        gyro=sd[sens["gyro"]].copy(),
        accel=sd[sens["accel"]].copy(),
        quat_wxyz=data.qpos[3:7].copy(),
        timestamp=float(data.time if timestamp is None else timestamp),
    )


def step_and_sample(
    robot: RobotModel, model, data, timestamp: float | None = None
) -> ProprioSample:
    """Take the sample of ``data``'s current state, then ``mj_step`` it.

    The sample's joint torque and accelerometer are what the robot's sensors read
    over that step (:mod:`hybrid_hac.sim.sensors`: the torque that reached the joints
    under MuJoCo's implicit damping, the IMU's mean specific force), as
    :meth:`LocomotionEnv.proprio` reports them; the other fields are those of
    :func:`sample_from_mujoco` at the step's start. ``data`` is left after the step.
    """
    mujoco.mj_forward(model, data)
    s = sample_from_mujoco(robot, data, timestamp)
    qpos0, qvel0 = data.qpos.copy(), data.qvel.copy()
    mujoco.mj_step(model, data)
    params = tuple(p[0] for p in actuator_parameters(robot, [model]))
    tau, acc = realized_readings(
        robot, params, s.joint_torque, qpos0, qvel0, data.qpos, data.qvel, model.opt.timestep
    )
    return dataclasses.replace(s, joint_torque=tau, accel=acc)


_PROPRIO_KEYS = ("joint_pos", "joint_vel", "joint_torque", "gyro", "accel", "quat_wxyz", "time")


def samples_from_env_proprio(
    proprio: dict[str, np.ndarray], i: int, k: int, with_contacts: bool = False
) -> ProprioSample:
    """One :class:`ProprioSample` from the batched simulator's ``LocomotionEnv.proprio()``.

    Sample ``k`` of a policy step is the state at the start of physics step ``k``
    with the sensor values MuJoCo computed there; every field is of that instant.
    Feed an observer with ``dt = physics_dt`` every sample (``k = 0 .. dec - 1``,
    200 Hz), or with ``dt = dec * physics_dt`` the last one (``k = dec - 1``,
    50 Hz); :func:`env_proprio_samples` does either for one robot.

    Args:
        proprio: ``LocomotionEnv.proprio()``: ``joint_pos``, ``joint_vel``,
            ``joint_torque`` [N, dec, 12] (canonical order), ``gyro``, ``accel``
            [N, dec, 3] (trunk frame), ``quat_wxyz`` [N, dec, 4], ``time`` [N, dec],
            ``foot_contacts`` [N, dec, 4] (bool).
        i: robot index in ``[0, N)``.
        k: physics-step index in ``[0, dec)`` (negative counts from the end).
        with_contacts: pass the simulator's foot-contact flags as ``contacts`` (the
            observer then uses them instead of its own force-based detection; off by
            default: they are ground truth that a Go1 without foot sensors lacks).

    Raises:
        InputError: a missing key, or a field of another shape.
    """
    missing = [key for key in _PROPRIO_KEYS if key not in proprio]
    if with_contacts and "foot_contacts" not in proprio:
        missing.append("foot_contacts")
    if missing:
        raise InputError(f"proprio: missing keys {missing} (expected LocomotionEnv.proprio())")
    t = np.asarray(proprio["time"])
    if t.ndim != 2:
        raise InputError(f"proprio['time']: expected shape [N, dec], got {t.shape}")
    n, dec = t.shape
    if not (-n <= i < n and -dec <= k < dec):
        raise InputError(f"proprio: index (i={i}, k={k}) outside [N={n}, dec={dec}]")
    vals = {}
    for key, (size,) in SAMPLE_SHAPES.items():
        arr = np.asarray(proprio[key])
        if arr.shape != (n, dec, size):
            raise InputError(
                f"proprio[{key!r}]: expected shape ({n}, {dec}, {size}), got {arr.shape}"
            )
        vals[key] = np.array(arr[i, k], dtype=np.float64)
    contacts = None
    if with_contacts:
        contacts = np.array(proprio["foot_contacts"][i, k], dtype=bool)
    return ProprioSample(timestamp=float(t[i, k]), contacts=contacts, **vals)


def env_proprio_samples(
    proprio: dict[str, np.ndarray], i: int, rate: str = "physics", with_contacts: bool = False
) -> list[ProprioSample]:
    """The samples of one policy step for robot ``i``, oldest first.

    Args:
        proprio: ``LocomotionEnv.proprio()`` (see :func:`samples_from_env_proprio`).
        i: robot index.
        rate: ``"physics"``: all ``dec`` samples (an observer with ``dt =
            physics_dt``); ``"policy"``: the last one only (``dt = dec physics_dt``).
        with_contacts: see :func:`samples_from_env_proprio`.
    """
    if rate not in ("physics", "policy"):
        raise InputError(f"rate: expected 'physics' or 'policy'; got {rate!r}")
    dec = np.shape(proprio["time"])[1] if "time" in proprio else 0
    ks = range(dec) if rate == "physics" else [dec - 1]
    return [samples_from_env_proprio(proprio, i, k, with_contacts) for k in ks]
