"""What a robot's torque sensors and accelerometer read over one MuJoCo step.

MuJoCo reports ``actuator_force`` and the accelerometer at the START of a step, from
the explicit dynamics. The robot model integrates with ``implicitfast``, which
treats the position actuators' damping ``kv`` (and the joints' damping) implicitly:
it solves ``(M + h D) dv = h f`` with ``D = diag(kv + damping)`` on the actuated
joints, so over the step a motor delivers

    tau_motor = actuator_force - kv (dq_{k+1} - dq_k)

(``kv`` is dropped for an actuator clamped at its force range: MuJoCo takes no
velocity derivative there), and the joint's own viscous damping takes
``-damping dq_{k+1}`` of it (its Coulomb friction is a constraint force). Verified
to machine precision against ``M dv / h + qfrc_bias - qfrc_constraint +
damping dq_{k+1}`` after ``mj_step`` (``tests/sim/test_env.py``). The implicit
correction is not small for the light calves: up to 4 N m at a touch-down, and the
trunk's realized velocity change then differs from the accelerometer's explicit
reading by up to 0.05 m/s per 5 ms step (rms 0.01 m/s in z on a trotting Go1: 26 N
of apparent force on the trunk for a momentum balance).

A real motor's torque sensor (or current-based estimate) measures what the motor
delivers, not what the joint's damping, friction and rotor inertia take of it, and a
real accelerometer the motion that happens, so the simulator reports those: the
motor torque above and the IMU's MEAN specific force over the step, from the
realized change of the IMU site's velocity (``v_imu = v + R (omega x r_imu)``), in
the trunk frame at the step's start. Both are exact for the step the sample's other
values start. An observer that models the joints' damping, friction and armature
subtracts them itself.
"""

from __future__ import annotations

import numpy as np

from hybrid_hac.robot import RobotModel, quat_to_rotmat_wxyz

__all__ = [
    "GRAVITY",
    "actuator_parameters",
    "applied_joint_torque",
    "mean_specific_force",
    "realized_readings",
]

GRAVITY = 9.81
"""[m/s^2] (the robot models' ``opt.gravity`` is (0, 0, -9.81))."""


def applied_joint_torque(
    actuator_force: np.ndarray,
    joint_vel_start: np.ndarray,
    joint_vel_end: np.ndarray,
    kv: np.ndarray,
    force_limit: np.ndarray,
) -> np.ndarray:
    """The torque each motor delivered over a step [N m], ``(..., 12)``.

    Args:
        actuator_force: (..., 12) MuJoCo's actuator output at the step's start.
        joint_vel_start, joint_vel_end: (..., 12) joint velocities before and after.
        kv: (..., 12) or (12,) the actuators' velocity gains [N m s/rad] (>= 0).
        force_limit: (..., 12) or (12,) the actuators' force range (symmetric) [N m].
    """
    clamped = np.abs(actuator_force) >= np.asarray(force_limit) - 1e-9
    c = np.where(clamped, 0.0, kv)
    return actuator_force - c * (joint_vel_end - joint_vel_start)


def mean_specific_force(
    lin_vel_world_start: np.ndarray,
    lin_vel_world_end: np.ndarray,
    ang_vel_body_start: np.ndarray,
    ang_vel_body_end: np.ndarray,
    R_start: np.ndarray,
    R_end: np.ndarray,
    imu_position: np.ndarray,
    dt: float,
) -> np.ndarray:
    """The IMU's mean specific force over a step, trunk frame at the start [m/s^2].

    Args:
        lin_vel_world_start, lin_vel_world_end: (..., 3) trunk-origin velocity, world.
        ang_vel_body_start, ang_vel_body_end: (..., 3) trunk angular velocity, trunk frame.
        R_start, R_end: (..., 3, 3) trunk orientations (world <- trunk).
        imu_position: (3,) or (..., 3) IMU position in the trunk frame [m].
        dt: step [s].

    Returns:
        (..., 3) ``R_start^T ((v_imu,end - v_imu,start) / dt + (0, 0, g))``: +g up at rest.
    """
    r = np.asarray(imu_position, dtype=np.float64)

    def v_imu(v, w, R):
        return v + np.einsum("...ij,...j->...i", R, np.cross(w, r))

    a = (
        v_imu(lin_vel_world_end, ang_vel_body_end, R_end)
        - v_imu(lin_vel_world_start, ang_vel_body_start, R_start)
    ) / dt
    a[..., 2] += GRAVITY
    return np.einsum("...ji,...j->...i", R_start, a)


def actuator_parameters(robot: RobotModel, models) -> tuple[np.ndarray, ...]:
    """``(kv, force_limit)``, each ``[len(models), 12]`` in canonical joint order, read
    from each (possibly randomized) ``MjModel``."""
    acts = robot.mujoco_layout.actuators
    kv = np.stack([-np.asarray(m.actuator_biasprm[acts, 2]) for m in models])
    limit = np.stack([np.asarray(m.actuator_forcerange[acts, 1]) for m in models])
    return kv, limit


def realized_readings(
    robot: RobotModel,
    params: tuple[np.ndarray, ...],
    motor_torque: np.ndarray,
    qpos_start: np.ndarray,
    qvel_start: np.ndarray,
    qpos_end: np.ndarray,
    qvel_end: np.ndarray,
    dt: float,
    imu_position: np.ndarray | None = None,
    imu_rotation: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``(joint_torque [..., 12], accel [..., 3])`` that steps realized.

    Args:
        robot: the robot description.
        params: :func:`actuator_parameters` of the steps' models, broadcastable
            against ``[..., 12]``.
        motor_torque: ``[..., 12]`` the actuators' output at each step's start,
            canonical order (MuJoCo's ``joint_torque`` sensor).
        qpos_start, qvel_start, qpos_end, qvel_end: ``[..., nq]`` / ``[..., nv]``
            MuJoCo's ``qpos``/``qvel`` before and after each step.
        dt: the physics step [s].
        imu_position: ``(3,)`` or broadcastable ``[..., 3]`` IMU position in the trunk
            frame [m]; ``None``: the robot's (:attr:`RobotModel.imu_position`).
        imu_rotation: broadcastable ``[..., 3, 3]`` ``R_trunk_imu`` of a tilted IMU
            (the reading is ``R_trunk_imu^T`` of the trunk-frame one); ``None``: none.
    """
    dofs = robot.mujoco_layout.qvel_joints
    kv, limit = params
    tau = applied_joint_torque(motor_torque, qvel_start[..., dofs], qvel_end[..., dofs], kv, limit)

    def rot(qpos):
        q = np.asarray(qpos[..., 3:7], dtype=np.float64)
        return quat_to_rotmat_wxyz(q / np.linalg.norm(q, axis=-1, keepdims=True))

    acc = mean_specific_force(
        qvel_start[..., 0:3],
        qvel_end[..., 0:3],
        qvel_start[..., 3:6],
        qvel_end[..., 3:6],
        rot(qpos_start),
        rot(qpos_end),
        robot.imu_position if imu_position is None else imu_position,
        dt,
    )
    if imu_rotation is not None:
        acc = np.einsum("...ji,...j->...i", imu_rotation, acc)
    return tau, acc
