"""Trunk linear velocity from the IMU and the kinematics of the stance legs.

State ``x = v_world`` (3,) [m/s], the velocity of the trunk frame origin in the world
frame, held in a :class:`filterpy.kalman.KalmanFilter` (``x`` (3, 1), ``P``, ``Q``,
``R``, ``F = I``, ``B = dt I``, ``H = I``).

* Predict: ``v <- v + (R_world_body a_imu + g_world) dt - (u_k - u_{k-1})`` with the
  accelerometer's specific force ``a_imu`` (trunk frame, +9.81 up at rest), ``g_world
  = (0, 0, -9.81)`` and the lever-arm velocity ``u = R_world_body (omega x r_imu)``:
  the accelerometer sits at ``r_imu`` (:attr:`RobotModel.imu_position`, 6.7 cm
  sideways on the Go1), and the velocity it integrates is the IMU's, ``v_origin +
  u``; the trunk-origin velocity changes by the IMU's change minus that of ``u``
  (exact; without it a trot's roll-rate swing of 3 rad/s is a 0.2 m/s error that
  comes and goes every step). ``predict`` without a gyro skips the term. Process
  noise ``Q = accel_noise_density^2 dt I`` (a continuous white acceleration noise,
  so the filter is rate independent).
* Update, one velocity measurement per stance leg: a stance foot's contact point
  does not move, so ``0 = v_world + omega_world x (p_c - p_trunk) + J_leg dq`` gives
  ``v_world = -(omega x r_foot) - J_leg dq`` (world frame), computed as
  ``-J_c[:, 3:] v[3:]`` from the world-aligned contact-point Jacobian (its trunk
  linear block is ``R_world_body``). Each leg's measurement noise is
  ``leg_velocity_noise^2 / c_i`` with ``c_i`` in (0, 1] its stance confidence, and is
  multiplied by ``transition_noise_scale`` for ``transition_time`` seconds after a
  touch-down (a leg near lift-off has a confidence near 0, hence a large noise).

The accelerometer is integrated over the interval from the previous sample to this
one with the previous sample's world acceleration (``quadrature="left"``, default:
exact for a simulator that holds each sample's forces over the following step, as
MuJoCo's semi-implicit Euler does; the trapezoid's half-step shift at a touch-down,
where the trunk's acceleration jumps by 50 m/s^2 within a step, is a velocity error of
0.1 m/s for one sample, which the momentum observer reads as a 300 N force on that
sample) or with the mean of the previous and the current one
(``quadrature="trapezoid"``); the current one alone for the first step after a
reset.

The stacked update with ``H_i = I`` and a block-diagonal ``R`` equals one update with
the information-weighted mean ``z = sum w_i z_i / sum w_i`` and ``R = I / sum w_i``
(``w_i = 1 / sigma_i^2``). Every matrix of the filter is then a multiple of the
identity (``F = H = I``, ``Q``, ``R`` and the initial ``P`` are isotropic), so ``P``
stays ``p I`` (the fast path reads ``p = P[0, 0]``: set only isotropic ``P``) and the
update is scalar: ``k = p / (p + r)``, ``x += k (z - x)``,
``p <- (1 - k) p``. ``fast=True`` (default) applies that closed form (``kf.P`` is kept
equal to ``p I``); ``fast=False`` calls filterpy's generic ``predict``/``update``
(same numbers, slower; a test compares them).
"""

from __future__ import annotations

import numpy as np
from filterpy.kalman import KalmanFilter

from hybrid_hac.errors import ConfigError
from hybrid_hac.estimation.contact_qp import ContactKinematics
from hybrid_hac.robot import RobotModel, quat_to_rotmat_wxyz, quat_wxyz_to_xyzw

__all__ = ["BaseVelocityKF", "GRAVITY_WORLD"]


GRAVITY_WORLD = np.array([0.0, 0.0, -9.81])
"""Gravity acceleration in the world frame [m/s^2] (z up)."""


class BaseVelocityKF:
    """Kalman filter of the trunk linear velocity, world frame.

    Args:
        robot: the robot description.
        dt: sample period [s].
        accel_noise_density: accelerometer (and model) noise density
            [m/s^2 / sqrt(Hz)]; ``Q = density^2 dt I``.
        leg_velocity_noise: std of one firm stance leg's velocity measurement [m/s].
        transition_noise_scale: variance factor for a leg shortly after touch-down.
        transition_time: how long after a touch-down the factor applies [s].
        initial_velocity_std: std of the initial velocity [m/s].
        fast: use the closed-form 3x3 update (default) instead of filterpy's generic
            ``predict``/``update``.
        quadrature: ``"left"`` (default) or ``"trapezoid"`` (see the module docstring).
        outlier_gate: a stance leg whose measurement is further than this many
            standard deviations (per axis, of prediction plus measurement) from the
            prediction is not used, unless all are (``None``: no gate).
    """

    def __init__(
        self,
        robot: RobotModel,
        dt: float,
        accel_noise_density: float = 0.05,
        leg_velocity_noise: float = 0.05,
        transition_noise_scale: float = 10.0,
        transition_time: float = 0.05,
        initial_velocity_std: float = 0.5,
        fast: bool = True,
        quadrature: str = "left",
        outlier_gate: float | None = 4.0,
    ) -> None:
        if outlier_gate is not None and not outlier_gate > 0:
            raise ConfigError(f"outlier_gate: expected None or > 0; got {outlier_gate!r}")
        self.outlier_gate = outlier_gate
        if quadrature not in ("left", "trapezoid"):
            raise ConfigError(f"quadrature: expected 'left' or 'trapezoid'; got {quadrature!r}")
        self.quadrature = quadrature
        if not dt > 0:
            raise ConfigError(f"dt: expected a positive sample period [s]; got {dt!r}")
        for name, val in (
            ("accel_noise_density", accel_noise_density),
            ("leg_velocity_noise", leg_velocity_noise),
            ("initial_velocity_std", initial_velocity_std),
        ):
            if not val > 0:
                raise ConfigError(f"{name}: expected a positive value; got {val!r}")
        if not transition_noise_scale >= 1:
            raise ConfigError(
                f"transition_noise_scale: expected >= 1; got {transition_noise_scale!r}"
            )
        self.robot = robot
        self.dt = float(dt)
        self.accel_noise_density = float(accel_noise_density)
        self.leg_velocity_noise = float(leg_velocity_noise)
        self.transition_noise_scale = float(transition_noise_scale)
        self.transition_time = float(transition_time)
        self.initial_velocity_std = float(initial_velocity_std)
        self.fast = bool(fast)
        self.kinematics = ContactKinematics(robot)
        self._idx_q = robot.pin_joint_q_index
        self._idx_v = robot.pin_joint_v_index
        self.kf = KalmanFilter(dim_x=3, dim_z=3, dim_u=3)
        self.kf.F = np.eye(3)
        self.kf.H = np.eye(3)
        self._I3 = np.eye(3)
        # Scratch.
        self._q = np.zeros(robot.pin_model.nq)
        self._v = np.zeros(robot.pin_model.nv)
        self._leg_v = np.zeros((4, 3))
        self._acc_world = np.zeros(3)
        self._acc_prev = np.zeros(3)
        self._acc_mean = np.zeros(3)
        self._have_acc = False
        self._since_touchdown = np.full(4, np.inf)
        self._was_stance = [False] * 4
        self._w = np.zeros(4)
        self.leg_velocities_world = self._leg_v
        """(4, 3) the latest per-leg velocity measurements [m/s] (overwritten)."""
        self.leg_std = np.full(4, np.inf)
        """(4,) the latest per-leg measurement std [m/s] (inf: not used)."""
        self.imu_position = robot.imu_position
        self._lever = np.zeros(3)
        self._have_lever = False
        self._z = np.zeros(3)
        self.last_increment = np.zeros(3)
        """(3,) the velocity change of the latest prediction, IMU only [m/s] (overwritten)."""
        self.reset()

    @property
    def velocity_world(self) -> np.ndarray:
        """(3,) current estimate of the trunk linear velocity, world frame [m/s] (a copy)."""
        return self.kf.x[:, 0].copy()

    def reset(self, velocity_world: np.ndarray | None = None) -> None:
        """Restart from ``velocity_world`` (3,) [m/s] (default zero) and the initial std."""
        kf = self.kf
        kf.x = (
            np.zeros((3, 1))
            if velocity_world is None
            else np.array(velocity_world, dtype=float).reshape(3, 1)  # a copy
        )
        kf.P = np.eye(3) * self.initial_velocity_std**2
        kf.B = np.eye(3) * self.dt
        kf.Q = np.eye(3) * self.accel_noise_density**2 * self.dt
        kf.R = np.eye(3) * self.leg_velocity_noise**2
        self._since_touchdown[:] = np.inf
        self._was_stance[:] = [False] * 4
        self.leg_std[:] = np.inf
        self._have_acc = False
        self._have_lever = False

    def restart(self) -> None:
        """After a gap in the samples: keep the velocity and its covariance, and forget
        what belonged to the last sample before the gap (its acceleration and lever-arm
        velocity, the legs' stance and touch-down clocks).

        The covariance is not inflated for the unseen interval on purpose: the first
        stance legs after a gap are often touching down (a foot landing from a blind
        step, its velocity off by up to 1.2 m/s), and a filter that trusts them over its
        prior reads a velocity change that did not happen as tens of newtons; the
        prior of a pushed, walking Go1 after 0.6 s unseen was off by 0.1-0.3 m/s per
        axis, which the legs then pull in at the filter's usual rate."""
        self._since_touchdown[:] = np.inf
        self._was_stance[:] = [False] * 4
        self.leg_std[:] = np.inf
        self._have_acc = False
        self._have_lever = False

    # ---------------------------------------------------------------- steps
    def predict(
        self,
        R_world_body: np.ndarray,
        accel_body: np.ndarray,
        dt: float | None = None,
        gyro: np.ndarray | None = None,
    ):
        """Propagate with the accelerometer over the interval (see ``quadrature``).

        Args:
            R_world_body: (3, 3) trunk orientation.
            accel_body: (3,) specific force at the IMU, trunk frame [m/s^2].
            dt: elapsed time [s] (default: the nominal period).
            gyro: (3,) trunk angular velocity, trunk frame [rad/s]: with it the
                IMU's lever arm is accounted for (see the module docstring).
        """
        dt = self.dt if dt is None else float(dt)
        acc = self._acc_world
        np.dot(R_world_body, accel_body, out=acc)
        acc += GRAVITY_WORLD
        mean = self._acc_mean
        if self._have_acc:
            if self.quadrature == "left":
                mean[:] = self._acc_prev
            else:
                np.add(acc, self._acc_prev, out=mean)
                mean *= 0.5
        else:
            mean[:] = acc
            self._have_acc = True
        self._acc_prev[:] = acc
        kf = self.kf
        inc = self.last_increment
        inc[:] = mean
        inc *= dt
        if gyro is not None:
            r = self.imu_position
            wx, wy, wz = gyro
            lever = np.dot(
                R_world_body,
                (wy * r[2] - wz * r[1], wz * r[0] - wx * r[2], wx * r[1] - wy * r[0]),
            )
            if self._have_lever:
                inc -= lever
                inc += self._lever
            self._lever[:] = lever
            self._have_lever = True
        else:
            self._have_lever = False
        if self.fast:
            kf.x[:, 0] += inc
            P = kf.P
            np.multiply(self._I3, P[0, 0] + self.accel_noise_density**2 * dt, out=P)
        else:
            kf.B = np.eye(3) * dt
            kf.Q = np.eye(3) * self.accel_noise_density**2 * dt
            kf.predict(u=(inc / dt).reshape(3, 1))
        self._since_touchdown += dt

    def leg_measurements(
        self,
        foot_jacobians: np.ndarray,
        gyro: np.ndarray,
        joint_vel_pin: np.ndarray,
    ) -> np.ndarray:
        """Per-leg trunk velocity from stance kinematics, ``-J_c[:, 3:] v[3:]``.

        Args:
            foot_jacobians: (4, 3, 18) world-aligned contact-point Jacobians.
            gyro: (3,) trunk angular velocity, trunk frame [rad/s].
            joint_vel_pin: (12,) joint velocities in PINOCCHIO's order [rad/s].

        Returns:
            (4, 3) trunk velocity, world frame [m/s], one row per leg (overwritten by
            the next call).
        """
        v = self._v
        v[0:3] = 0.0
        v[3:6] = gyro
        v[6:] = joint_vel_pin
        np.matmul(foot_jacobians, v, out=self._leg_v)
        np.negative(self._leg_v, out=self._leg_v)
        return self._leg_v

    def correct(self, leg_velocities_world: np.ndarray, stance_confidence) -> None:
        """Fuse the stance legs' velocity measurements.

        Args:
            leg_velocities_world: (4, 3) per-leg trunk velocity [m/s].
            stance_confidence: (4,) in [0, 1]; 0 = swing (not used).
        """
        sigma2 = self.leg_velocity_noise**2
        w = self._w
        since = self._since_touchdown
        was = self._was_stance
        wsum = 0.0
        for i in range(4):
            c = min(float(stance_confidence[i]), 1.0)
            if c > 0.0:
                if not was[i]:
                    since[i] = 0.0
                    was[i] = True
                var = sigma2 / c
                if since[i] < self.transition_time:
                    var *= self.transition_noise_scale
                w[i] = 1.0 / var
                wsum += w[i]
                self.leg_std[i] = var**0.5
            else:
                was[i] = False
                w[i] = 0.0
                self.leg_std[i] = np.inf
        if wsum == 0.0:
            return
        gate = self.outlier_gate
        legs = leg_velocities_world.tolist()  # plain floats: 4 x 3 is too small for numpy
        if gate is not None:
            # A stance leg whose velocity disagrees with the prediction beyond ``gate``
            # standard deviations (a foot slipping, or still counted in stance after
            # its lift-off) is left out, unless every stance leg would be.
            x0, x1, x2 = self.kf.x[:, 0].tolist()
            bound = gate * gate * 3.0
            p = float(self.kf.P[0, 0])
            out = []
            for i in range(4):
                if w[i] > 0.0:
                    a, b, c = legs[i]
                    d2 = (a - x0) ** 2 + (b - x1) ** 2 + (c - x2) ** 2
                    if d2 > bound * (p + 1.0 / w[i]):
                        out.append(i)
            if out and len(out) < sum(1 for i in range(4) if w[i] > 0.0):
                for i in out:
                    w[i] = 0.0
                    self.leg_std[i] = np.inf
                wsum = float(w[0] + w[1] + w[2] + w[3])
        w0, w1, w2, w3 = w.tolist()
        z = self._z
        for j in range(3):
            z[j] = (w0 * legs[0][j] + w1 * legs[1][j] + w2 * legs[2][j] + w3 * legs[3][j]) / wsum
        r_var = 1.0 / wsum
        kf = self.kf
        if self.fast:
            P = kf.P
            p = P[0, 0]
            k = p / (p + r_var)
            x = kf.x[:, 0]
            z -= x
            z *= k
            x += z
            np.multiply(self._I3, (1.0 - k) * p, out=P)
        else:
            kf.update(z.reshape(3, 1), R=r_var * np.eye(3))

    def update(
        self,
        quat_wxyz: np.ndarray,
        gyro: np.ndarray,
        accel: np.ndarray,
        joint_pos: np.ndarray,
        joint_vel: np.ndarray,
        stance_confidence: np.ndarray,
        dt: float | None = None,
    ) -> np.ndarray:
        """One full step from raw proprioception (computes its own kinematics).

        Args:
            quat_wxyz: (4,) trunk orientation, world <- trunk (w, x, y, z).
            gyro: (3,) trunk angular velocity, trunk frame [rad/s].
            accel: (3,) specific force, trunk frame [m/s^2].
            joint_pos: (12,) canonical order [rad].
            joint_vel: (12,) canonical order [rad/s].
            stance_confidence: (4,) in [0, 1], canonical leg order.
            dt: elapsed time [s] (default: the nominal period).

        Returns:
            (3,) trunk linear velocity, world frame [m/s].
        """
        quat_wxyz = np.asarray(quat_wxyz, dtype=np.float64)
        R = quat_to_rotmat_wxyz(quat_wxyz)
        q = self._q
        q[3:7] = quat_wxyz_to_xyzw(quat_wxyz)
        q[self._idx_q] = joint_pos
        J = self.kinematics.compute(q)
        dq_pin = np.empty(12)
        dq_pin[self._idx_v - 6] = joint_vel
        gyro = np.asarray(gyro, dtype=np.float64)
        self.predict(R, np.asarray(accel, dtype=np.float64), dt, gyro)
        legs = self.leg_measurements(J, gyro, dq_pin)
        self.correct(legs, np.asarray(stance_confidence, dtype=np.float64))
        return self.velocity_world
