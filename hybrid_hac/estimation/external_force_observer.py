"""The model-based external-force estimator: momentum observer + KF + contact QP.

One :meth:`ExternalForceObserver.update` per proprioception sample:

1. check the sample (shapes, NaN/inf, unit quaternion, contact flags);
2. contact-point Jacobians at the measured ``q`` (trunk position is irrelevant to the
   dynamics and set to zero);
3. :class:`BaseVelocityKF`: predict with the accelerometer, correct with the legs that
   were in stance at the previous step (the contact state needs the residual, which
   needs the velocity: a one-sample lag);
4. :class:`MomentumObserver` on ``v = (R^T v_world, gyro, dq)``;
5. per-leg foot forces from the leg's joint rows alone (``f_i = J_leg,i^-T r_leg,i``,
   which holds when nothing but the ground touches the legs) give the vertical force
   used for the contact state (hysteresis between ``contact_force_off`` and
   ``contact_force_on``), unless the sample carries contact flags;
6. :class:`ContactWrenchQP` splits the residual into foot forces and the trunk force
   (world frame, at the trunk centre of mass);
7. optionally a first-order low-pass on the trunk force (``force_filter_tau``).

The estimate is ``healthy=False`` during the first ``settle_time`` after a reset (the
observer starts at ``r = 0`` while the feet already carry the weight), on bad input
(``strict=False``), when the QP fails or the force is implausibly large.
"""

from __future__ import annotations

import logging

import numpy as np

from hybrid_hac.errors import ConfigError, InputError
from hybrid_hac.estimation.base_velocity_kf import BaseVelocityKF
from hybrid_hac.estimation.contact_qp import ContactKinematics, ContactWrenchQP
from hybrid_hac.estimation.momentum_observer import MomentumObserver
from hybrid_hac.estimation.types import ForceEstimate, ProprioSample
from hybrid_hac.robot import RobotModel

__all__ = ["ExternalForceObserver", "sample_from_mujoco"]

logger = logging.getLogger(__name__)

_FIELDS: tuple[tuple[str, int], ...] = (
    ("joint_pos", 12),
    ("joint_vel", 12),
    ("joint_torque", 12),
    ("gyro", 3),
    ("accel", 3),
    ("quat_wxyz", 4),
)


class ExternalForceObserver:
    """Model-based estimate of the external force on the trunk (an :class:`Estimator`).

    Args:
        robot: the robot description.
        dt: sample period [s] (0.005 at the 200 Hz physics rate, 0.02 at the 50 Hz
            policy rate).
        gain: momentum-observer gain [1/s] (``gain * dt < 1``).
        mu: ground friction coefficient of the contact QP.
        strict: raise :class:`InputError` on a bad sample (True) or return an
            unhealthy estimate and leave the state untouched (False).
        friction_model: subtract the joint friction model in the observer.
        force_filter_tau: time constant of the low-pass on the trunk force [s]
            (0: none).
        contact_force_on: vertical foot force above which a foot enters stance [N].
        contact_force_off: vertical foot force below which it leaves stance [N].
        settle_time: how long after a reset the estimate is unhealthy [s] (default
            ``3 / gain``).
        max_force: a larger trunk force marks the estimate unhealthy [N] (default 5
            times the robot's weight).
        trunk_wrench: ``"force"`` or ``"wrench"`` (see :class:`ContactWrenchQP`).
        kf_options: keyword arguments of :class:`BaseVelocityKF`.
        quat_tol: tolerance on the quaternion's unit norm.
    """

    def __init__(
        self,
        robot: RobotModel,
        dt: float,
        gain: float = 40.0,
        mu: float = 0.6,
        strict: bool = True,
        friction_model: bool = True,
        force_filter_tau: float = 0.02,
        contact_force_on: float = 6.0,
        contact_force_off: float = 2.0,
        settle_time: float | None = None,
        max_force: float | None = None,
        trunk_wrench: str = "force",
        kf_options: dict | None = None,
        quat_tol: float = 1e-3,
    ) -> None:
        if not contact_force_on > contact_force_off >= 0:
            raise ConfigError(
                "contact_force_on > contact_force_off >= 0 required; got "
                f"{contact_force_on!r}, {contact_force_off!r}"
            )
        if not force_filter_tau >= 0:
            raise ConfigError(f"force_filter_tau: expected >= 0 [s]; got {force_filter_tau!r}")
        self.robot = robot
        self.dt = float(dt)
        self.strict = bool(strict)
        self.observer = MomentumObserver(robot, gain, dt, friction_model=friction_model)
        self.qp = ContactWrenchQP(robot, mu=mu, trunk_wrench=trunk_wrench)
        self.kf = BaseVelocityKF(robot, dt, **(kf_options or {}))
        self.kinematics = ContactKinematics(robot)
        self.gain = float(np.max(self.observer.gain))
        self.force_filter_tau = float(force_filter_tau)
        self.contact_force_on = float(contact_force_on)
        self.contact_force_off = float(contact_force_off)
        self.settle_time = 3.0 / self.gain if settle_time is None else float(settle_time)
        self.max_force = 5.0 * robot.total_mass * 9.81 if max_force is None else float(max_force)
        self.quat_tol = float(quat_tol)
        nq, nv = robot.pin_model.nq, robot.pin_model.nv
        self._idx_q = robot.pin_joint_q_index
        self._idx_v = robot.pin_joint_v_index
        # Per-leg joint columns (Pinocchio v indices) in canonical leg order.
        self._leg_cols = self._idx_v.reshape(4, 3)
        # Scratch.
        self._q = np.zeros(nq)
        self._v = np.zeros(nv)
        self._dq_pin = np.zeros(12)
        self._R = np.eye(3)
        self._buf = np.zeros(46)
        # J (4, 3, nv) flat index of M[i, b, a] = J[i, a, leg_cols[i, b]].
        leg = np.arange(4)[:, None, None]
        a = np.arange(3)[None, None, :]
        self._leg_JT_index = (leg * 3 * nv + a * nv + self._leg_cols[:, :, None]).astype(np.intp)
        self._roll1 = np.array([1, 2, 0])
        self._roll2 = np.array([2, 0, 1])
        # dq in Pinocchio's joint order from the sample buffer (joint_vel at 12:24).
        self._dq_pin_from_buf = 12 + np.argsort(self._idx_v)
        self.reset()

    # ---------------------------------------------------------------- state
    def reset(self) -> None:
        """Forget the history (start of an episode)."""
        self.observer.reset()
        self.qp.reset()
        self.kf.reset()
        self._contacts = np.zeros(4, dtype=bool)
        self._confidence = [0.0] * 4
        self._force_world = np.zeros(3)
        self._foot_forces = np.zeros((4, 3))
        self._time = 0.0
        self._missed = 0
        self._last: ForceEstimate | None = None

    # ---------------------------------------------------------- validation
    def _problems(self, sample: ProprioSample) -> list[str]:
        """Fast check; the slow :meth:`ProprioSample.problems` only names what failed."""
        buf = self._buf
        try:
            k = 0
            for name, n in _FIELDS:
                a = getattr(sample, name)
                if a.shape != (n,):
                    return sample.problems(self.quat_tol)
                buf[k : k + n] = a
                k += n
            qn = buf[42] * buf[42] + buf[43] * buf[43] + buf[44] * buf[44] + buf[45] * buf[45]
            ok = bool(np.isfinite(buf).all()) and abs(np.sqrt(qn) - 1.0) <= self.quat_tol
            ok = ok and np.isfinite(sample.timestamp)
            if sample.contacts is not None and np.shape(sample.contacts) != (4,):
                ok = False
        except (AttributeError, TypeError, ValueError):
            ok = False
        if ok:
            return []
        try:
            bad = sample.problems(self.quat_tol)
        except Exception as exc:  # a field that is not an array at all
            bad = [f"sample: cannot be read ({exc})"]
        return bad or ["sample: unreadable field"]

    def _unhealthy(self, problems: list[str]) -> ForceEstimate:
        last = self._last
        if last is None:
            return ForceEstimate(
                force_world=np.zeros(3),
                force_body=np.zeros(3),
                healthy=False,
                source="observer",
                problems=tuple(problems),
            )
        return ForceEstimate(
            force_world=last.force_world.copy(),
            force_body=last.force_body.copy(),
            healthy=False,
            foot_forces_world=last.foot_forces_world.copy(),
            contacts=last.contacts.copy(),
            base_velocity_world=last.base_velocity_world.copy(),
            residual=last.residual.copy(),
            source="observer",
            problems=tuple(problems),
        )

    # -------------------------------------------------------------- update
    def update(self, sample: ProprioSample) -> ForceEstimate:
        """Consume one sample and return the current estimate.

        Args:
            sample: one :class:`ProprioSample` (canonical joint order).

        Returns:
            :class:`ForceEstimate` with ``force_world`` / ``force_body`` (3,) [N] at the
            trunk COM, ``foot_forces_world`` (4, 3) [N], ``contacts`` (4,),
            ``base_velocity_world`` (3,) [m/s], ``residual`` (18,) Pinocchio's
            convention, ``source="observer"``. On a bad sample with ``strict=False``:
            the previous values with ``healthy=False`` and ``problems``.

        Raises:
            InputError: a bad sample with ``strict=True`` (the message names the field).
        """
        problems = self._problems(sample)
        if problems:
            if self.strict:
                raise InputError("bad proprioception sample: " + "; ".join(problems))
            logger.debug("skipping a bad sample: %s", problems)
            self._missed += 1
            return self._unhealthy(problems)
        buf = self._buf
        dt_eff = self.dt * (self._missed + 1)
        if self.gain * dt_eff >= 1.0:
            # A gap too long for the discrete observer: restart it (and stay unhealthy
            # while it settles).
            logger.warning("observer restarted after %d missed samples", self._missed)
            self.observer.reset()
            self._time = 0.0
            dt_eff = self.dt
        step_dt = None if self._missed == 0 else dt_eff
        self._missed = 0

        # --- configuration (Pinocchio's convention) and orientation
        w, x, y, z = buf[42:46].tolist()
        inv = 1.0 / (w * w + x * x + y * y + z * z) ** 0.5
        w, x, y, z = w * inv, x * inv, y * inv, z * inv
        q = self._q
        q[3:7] = (x, y, z, w)
        q[self._idx_q] = buf[0:12]
        R = self._R
        R[:] = (
            (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
            (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
            (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
        )
        gyro = buf[36:39]
        dq_pin = self._dq_pin
        dq_pin[:] = buf[self._dq_pin_from_buf]

        # --- kinematics and base velocity
        J = self.kinematics.compute(q)
        kf = self.kf
        kf.predict(R, buf[39:42], step_dt)
        legs = kf.leg_measurements(J, gyro, dq_pin)
        kf.correct(legs, self._confidence)
        v_world = kf.kf.x[:, 0]

        # --- momentum observer
        v = self._v
        np.dot(v_world, R, out=v[0:3])  # R^T v_world
        v[3:6] = gyro
        v[6:] = dq_pin
        r = self.observer.step(q, v, buf[24:36], step_dt)

        # --- contact state from the legs' own rows (or the given flags)
        fz = self._leg_normal_forces(J, r)
        contacts = self._contacts
        confidence = self._confidence
        if sample.contacts is not None:
            for i in range(4):
                c = bool(sample.contacts[i])
                contacts[i] = c
                confidence[i] = 1.0 if c else 0.0
        else:
            f_on, f_off = self.contact_force_on, self.contact_force_off
            span = f_on - f_off
            for i in range(4):
                f = fz[i]
                c = f > f_off if contacts[i] else f > f_on
                contacts[i] = c
                confidence[i] = min((f - f_off) / span, 1.0) if c else 0.0

        # --- contact QP
        sol = self.qp.solve_unchecked(r, J, R, contacts)
        solved = self.qp.last_solved
        force_qp = sol[12:15]

        # --- output filter
        h = self.dt if step_dt is None else step_dt
        self._time += h
        fw = self._force_world
        if self.force_filter_tau > 0.0 and self._time > 1.5 * self.dt:
            fw += (h / (self.force_filter_tau + h)) * (force_qp - fw)
        else:
            fw[:] = force_qp

        problems_out: list[str] = []
        if self._time < self.settle_time:
            problems_out.append("observer settling after a reset")
        if not solved:
            problems_out.append("contact QP not solved")
        fmax = float(np.abs(fw).max())
        if not fmax <= self.max_force:
            problems_out.append("force estimate diverged")
            if not np.isfinite(fmax):
                fw[:] = 0.0
                self.observer.reset()
                self.kf.reset()
                self._time = 0.0
        est = ForceEstimate(
            force_world=fw.copy(),
            force_body=fw @ R,
            healthy=not problems_out,
            foot_forces_world=sol[0:12].reshape(4, 3).copy(),
            contacts=contacts.copy(),
            base_velocity_world=v_world.copy(),
            residual=r.copy(),
            source="observer",
            problems=tuple(problems_out),
        )
        self._last = est
        return est

    def _leg_normal_forces(self, J: np.ndarray, r: np.ndarray) -> np.ndarray:
        """(4,) vertical foot forces [N] from each leg's joint rows: ``J_leg^T f = r_leg``.

        Cramer's rule on the four 3x3 systems at once (rows m_b of ``M = J_leg^T``:
        ``f_z = sum_b (m_{b+1} x m_{b+2})_z r_b / det M``).
        """
        M = J.reshape(-1)[self._leg_JT_index]  # (4, 3, 3): M[i] = J_leg,i^T
        rr = r[self._leg_cols]  # (4, 3)
        U = M[:, self._roll1]
        V = M[:, self._roll2]
        Cr = U[..., self._roll1] * V[..., self._roll2]
        Cr -= U[..., self._roll2] * V[..., self._roll1]
        det = np.einsum("ij,ij->i", M[:, 0], Cr[:, 0])
        fz = np.einsum("ij,ij->i", Cr[:, :, 2], rr)
        with np.errstate(divide="ignore", invalid="ignore"):
            fz /= det
        fz[~np.isfinite(fz)] = 0.0
        return fz.tolist()


def sample_from_mujoco(robot: RobotModel, data, timestamp: float | None = None) -> ProprioSample:
    """A :class:`ProprioSample` from one robot's ``mujoco.MjData`` (``robot.mujoco_model()``).

    Joint positions and velocities come from ``qpos``/``qvel`` in the canonical order,
    torques from the ``joint_torque`` sensor (actuator torque only: MuJoCo's joint
    friction loss and damping are not in it), gyro and accelerometer from the IMU
    sensors. The orientation is the free joint's quaternion (w, x, y, z): the
    ``trunk_quat`` sensor is a MuJoCo ``body`` frame sensor, which reports the
    orientation of the trunk's INERTIA frame, not of the trunk frame.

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
