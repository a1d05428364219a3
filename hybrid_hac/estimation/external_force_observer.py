"""The model-based external-force estimator: momentum observer + KF + contact QP.

One :meth:`ExternalForceObserver.update` per proprioception sample:

1. check the sample (shapes, NaN/inf, unit quaternion, contact flags);
2. :class:`AttitudeFilter`: the trunk orientation from the gyro and the measured
   quaternion (a per-sample orientation error of 0.03 rad tilts the 125 N the feet
   carry by 3.7 N, which would read as a horizontal push);
3. contact-point Jacobians at the measured ``q`` (trunk position is irrelevant to the
   dynamics and set to zero);
4. :class:`BaseVelocityKF`: predict with the accelerometer, correct with the legs that
   were in stance at the previous step (the contact state needs the residual, which
   needs the velocity: a one-sample lag);
5. :class:`MomentumObserver` on ``v = (R^T v_world, gyro, dq)``;
6. per-leg foot forces from the leg's joint rows alone (``f_i = J_leg,i^-T r_leg,i``,
   which holds when nothing but the ground touches the legs) give the vertical force
   used for the contact state (hysteresis between ``contact_force_off`` and
   ``contact_force_on``), unless the sample carries contact flags, and each stance
   foot's weight in the velocity filter (growing with its load up to
   ``confidence_force``);
7. :class:`ContactWrenchQP` splits into foot forces and the trunk force (world frame,
   at the trunk centre of mass) either the filtered residual ``r`` (``split=
   "residual"``, the textbook order) or, by default (``split="interval"``), each
   interval's UNFILTERED generalized force ``tau_ext_k``
   (:attr:`MomentumObserver.external_force_mean`), every foot a candidate, and the
   split is then low-passed with the observer's own ``exp(-gain h)``;
8. the output filter (:func:`~hybrid_hac.estimation.compiled_observer.output_filter`):
   the trunk force follows the split at ``force_filter_tau`` where it moves by more
   than ``force_band`` and at ``force_slow_tau`` within that band; the torque at
   ``force_filter_tau``.

Steps 2 to 8 run either on the parts' own classes (``engine="numpy"``, the reference)
or, by default, as the compiled kernels of
:mod:`~hybrid_hac.estimation.compiled_observer` (same numbers, about a third of the
time).

Why split before filtering: on a walking robot the split of the lagged residual with
the CURRENT Jacobians is wrong by the change of the legs' Jacobians over the lag
(stance legs sweep backwards: a bias along x), and a foot that lifted off is held at
zero force while its lagged share of ``r`` is not zero (that share goes into the trunk
force). Measured with the exact generalized forces of a MuJoCo replay of a trotting
Go1 (0.5 m/s, 15 and 30 N pushes), split then filtered gave 1.3/0.3/0.5 N RMS against
5.7/1.4/2.3 N for filtered then split. A sample with a joint at its position limit
(its row holds the stop's unsensed torque, and a stretched leg's own rows then hardly
see its vertical foot force) does not update the interval split: the estimate holds
for those samples (the residual split is worse there by 10-30 N).

The estimate is ``healthy=False`` during the first ``settle_time`` after a reset (the
observer starts at ``r = 0`` while the feet already carry the weight), on bad input
(``strict=False``), when the QP fails or the force is implausibly large.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import numbers
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from hybrid_hac.errors import ConfigError, InputError
from hybrid_hac.estimation import compiled_observer
from hybrid_hac.estimation.base_velocity_kf import BaseVelocityKF
from hybrid_hac.estimation.contact_qp import ContactKinematics, ContactWrenchQP
from hybrid_hac.estimation.momentum_observer import MomentumObserver
from hybrid_hac.estimation.types import ForceEstimate, ProprioSample
from hybrid_hac.robot import RobotModel
from hybrid_hac.robot_params import COULOMB_EPS

__all__ = [
    "OBSERVER_GAIN",
    "OBSERVER_MU",
    "AttitudeFilter",
    "ExternalForceObserver",
    "ObserverConfig",
]

logger = logging.getLogger(__name__)

OBSERVER_GAIN = 40.0
"""Default momentum-observer gain [1/s] (the observer and the deployed controller)."""
OBSERVER_MU = 1.0
"""Default friction coefficient of the observer's contact QP (the observer and the
deployed controller)."""


class AttitudeFilter:
    """Complementary filter of the trunk orientation (w, x, y, z): gyro + measured quaternion.

    Per sample: rotate the estimate by the mean gyro rate of the interval (trunk
    frame), then move it a fraction ``alpha = 1 - exp(-h / tau)`` of the way to the
    measured orientation (along the error rotation). The measured quaternion's noise
    (white per sample) is averaged over about ``tau``; the gyro's noise enters only
    integrated; a gyro bias ``b`` gives an error of about ``b tau``. ``tau = 0`` passes
    the measurement through.

    Args:
        tau: time constant of the correction [s] (>= 0).
    """

    def __init__(self, tau: float) -> None:
        if not tau >= 0:
            raise ConfigError(f"attitude_tau: expected >= 0 [s]; got {tau!r}")
        self.tau = float(tau)
        self._alpha_cache: tuple[float, float] = (-1.0, 1.0)
        self.reset()

    def reset(self) -> None:
        """Forget the estimate (the next sample is taken as it is)."""
        self._q: tuple[float, float, float, float] | None = None
        self._gyro = (0.0, 0.0, 0.0)

    def step(self, quat_wxyz, gyro, h: float) -> tuple[float, float, float, float]:
        """One sample: ``quat_wxyz`` (4 floats, unit), ``gyro`` (3 floats) [rad/s], ``h`` [s].

        Returns:
            The filtered unit quaternion (w, x, y, z), world <- trunk.
        """
        mw, mx, my, mz = quat_wxyz
        gx, gy, gz = gyro
        prev = self._q
        if prev is None or self.tau == 0.0:
            self._q = (mw, mx, my, mz)
            self._gyro = (gx, gy, gz)
            return self._q
        pgx, pgy, pgz = self._gyro
        self._gyro = (gx, gy, gz)
        # Propagate by the mean gyro rate, then correct toward the measurement.
        rx, ry, rz = 0.5 * (gx + pgx) * h, 0.5 * (gy + pgy) * h, 0.5 * (gz + pgz) * h
        if self._alpha_cache[0] != h:
            self._alpha_cache = (h, compiled_observer.lowpass_coefficient(h, self.tau))
        self._q = compiled_observer.attitude_update(
            *prev, mw, mx, my, mz, rx, ry, rz, self._alpha_cache[1]
        )
        return self._q


_Q = slice(compiled_observer.B_Q, compiled_observer.B_Q + compiled_observer.NJ)
_TAU = slice(compiled_observer.B_TAU, compiled_observer.B_TAU + compiled_observer.NJ)
_GYRO = slice(compiled_observer.B_GYRO, compiled_observer.B_GYRO + 3)
_ACC = slice(compiled_observer.B_ACC, compiled_observer.B_ACC + 3)
_QUAT = slice(compiled_observer.B_QUAT, compiled_observer.B_QUAT + 4)
"""Parts of the packed sample buffer (its layout: :mod:`compiled_observer`'s ``B_*``)."""

_NO_LEG_AT_LIMIT = (False, False, False, False)


@dataclass(frozen=True)
class ObserverConfig:
    """Settings of the :class:`ExternalForceObserver` (one place for their defaults).

    ``ExternalForceObserver(robot, dt, config)`` takes one, and keyword overrides of
    its fields (``ExternalForceObserver(robot, dt, gain=20.0)``); an unknown name is a
    :class:`ConfigError` naming it.

    Attributes:
        gain: momentum-observer gain [1/s] (time constant ``1 / gain``; any value > 0).
        mu: upper bound of the ground friction coefficient of the contact QP (a value
            below the real friction biases the estimate when a foot slides).
        strict: raise :class:`InputError` on a bad sample (True) or return an
            unhealthy estimate and leave the state untouched (False).
        friction_model: subtract the joint friction model in the observer.
        friction_eps: velocity scale of the model's smooth Coulomb sign [rad/s].
        friction_velocity: ``"sample"`` (default) or ``"interval"``: the friction
            model at each sample's joint velocity or at the interval's mean
            ``(q_k - q_{k-1}) / h`` (:class:`MomentumObserver`; exact for viscous
            damping and MuJoCo's implicit step: on the plant-mismatch benchmark's
            damped Go1 it removes most of the force read, standing and walking).
        force_filter_tau: time constant of the low-pass on the trunk force and
            torque [s] (0: none); with ``force_band``, the force's fast one.
        force_slow_tau: time constant [s] with which the force follows changes
            smaller than ``force_band`` (a two-speed filter,
            :func:`~hybrid_hac.estimation.compiled_observer.output_filter`).
        force_band: [N] radius of the band (0: one first-order low-pass at
            ``force_filter_tau``). The stance joints' dry friction is not a function
            of their velocity (stuck or turning over, it takes any value up to the
            Coulomb torque; MuJoCo's soft friction constraint builds up over ~20 ms),
            so no friction model removes it: on a Go1 with 0.5 N m of friction per
            joint it makes the split's force wobble by 1-2 N at the gait's
            frequency (1.5 N RMS standing with the plant's own parameters; 0.13 N
            with its true friction torques). A push or knock moves the force by more
            than the band and passes at the fast rate; the wobble passes at the slow
            one.
        contact_force_on: vertical foot force above which a foot enters stance [N].
        contact_force_off: vertical foot force below which it leaves stance [N].
        confidence_force: vertical foot force at which a stance foot's velocity
            measurement gets its full weight [N] (default ``None``: the robot's
            weight); below it the weight ramps linearly from zero at
            ``contact_force_off``. A foot about to lift off (or just touched down)
            carries little load and already moves: on the shipped policy's 1 m/s trot
            the legs below 30 N read the trunk 0.5-2 m/s slow. Weighted by load, the
            velocity filter's x RMSE fell from 0.35 to 0.11 m/s and the trunk force's
            from 1.95 to 0.79 N (8 robots, x steps; a full weight from 6 N before).
        settle_time: how long after a reset the estimate is unhealthy [s] (default
            ``3 / gain``).
        max_force: a larger trunk force marks the estimate unhealthy [N] (default 5
            times the robot's weight).
        trunk_wrench: ``"wrench"`` (default: a force at the trunk's centre of mass and
            a torque, both reported, :attr:`ForceEstimate.torque_body`) or ``"force"``
            (the force alone; see :class:`ContactWrenchQP`). A push off the centre of
            mass is a force and a torque: split as a force alone, the torque is read
            as newtons that are not there (a 20 N push 0.15 m ahead of the centre:
            3.8 N RMSE against 1.0 N with the wrench; a 2 kg payload's offset weight:
            1.4 against 1.3 N standing; ``benchmarks/bench_plant_mismatch.py``). The
            force alone fits the force to the torque rows as well, which halves the
            vertical error of a standing robot whose joints stick in dry friction
            (0.5 against 1.0 N).
        kf_options: keyword arguments of :class:`BaseVelocityKF`.
        quat_tol: tolerance on the quaternion's unit norm.
        attitude_tau: time constant of the complementary attitude filter [s]
            (:class:`AttitudeFilter`; 0: use the measured quaternion as it is).
        max_gap: a gap between two good samples longer than this restarts the
            observer [s].
        joint_limit_margin: a joint closer than this to a position limit (URDF
            range) is taken as pressed against its stop [rad]: its residual row is
            not trusted (the stop's torque is not sensed) and its leg may carry
            load whatever its own rows say (see :class:`ContactWrenchQP`).
        split: ``"interval"`` (default) or ``"residual"``: what the contact QP
            splits (see the module docstring).
        contact_filter_tau: time constant [s] of the low-pass on the per-leg vertical
            forces, from the unfiltered interval means, that decide the contact state
            (``None``: the residual's own, ``1 / gain``). The velocity filter trusts
            the stance legs, and a leg counted in stance 10 ms after its lift-off
            (the residual's lag) reports the swing velocity: on a trotting Go1 the
            residual's contacts agreed with the touch sensors 84 % of the time and
            the velocity estimate was 0.55 m/s slow.
        quadrature: how the momentum observer and the velocity filter integrate over
            a sample interval: ``"left"`` (exact when each sample's torque and
            accelerometer hold over the interval: samples at the simulator's
            physics rate), ``"trapezoid"`` (signals sampled more slowly than they
            change, such as 50 Hz samples of a 200 Hz PD loop), or ``"auto"``
            (default): left when ``dt <= hold_period``, else trapezoid. See
            :class:`MomentumObserver`. On a trotting Go1 sampled at 50 Hz the
            trapezoid gave 6.3/3.1/11.7 N RMS against 9.5/3.5/13.4 N for the left rule.
        hold_period: the period over which the robot holds its torques (its PD loop,
            the simulator's physics step) [s], for ``quadrature="auto"``.
        limit_hold_time: in the interval split, how long a joint may stay at its limit
            while the split holds its value [s]; after that the split leaves the
            joint's row out (as the residual split does).
        engine: ``"auto"`` (default: compiled when the configuration allows it),
            ``"compiled"`` (:mod:`~hybrid_hac.estimation.compiled_observer`, numba;
            a :class:`ConfigError` says why when it cannot) or ``"numpy"`` (the
            reference implementation of the parts: :attr:`kf`, :attr:`observer`,
            :attr:`qp`, :attr:`attitude` hold its state). Both give the same
            estimates to rounding.
        momentum_velocity_tau: time constant [s] with which the trunk velocity that
            the momentum observer uses follows the KF's (0: the KF's as it is). In
            between it integrates the accelerometer alone. The residual responds to
            the RATE of change of the velocity error (``r ~ low-pass(m d(dv)/dt)``),
            and the KF's stance-leg corrections (55 ms time constant; foot slip,
            touch-down) change its error fast: on a trotting Go1 the KF velocity
            made an 81 N RMS error in x where the true velocity gave 10 N. A slow
            follower turns a 0.1 m/s KF error into ``m 0.1 / tau`` N at most.
    """

    gain: float = OBSERVER_GAIN
    mu: float = OBSERVER_MU
    strict: bool = True
    friction_model: bool = True
    friction_eps: float = COULOMB_EPS
    friction_velocity: str = "sample"
    force_filter_tau: float = 0.02
    force_slow_tau: float = 0.15
    force_band: float = 0.0
    contact_force_on: float = 6.0
    contact_force_off: float = 2.0
    confidence_force: float | None = None
    settle_time: float | None = None
    max_force: float | None = None
    trunk_wrench: str = "wrench"
    kf_options: dict | None = None
    quat_tol: float = 1e-3
    attitude_tau: float = 0.5
    max_gap: float = 0.1
    joint_limit_margin: float = 0.01
    momentum_velocity_tau: float = 1.0
    split: str = "interval"
    contact_filter_tau: float | None = 0.005
    quadrature: str = "auto"
    hold_period: float = 0.005
    limit_hold_time: float = 0.3
    engine: str = "auto"


class ExternalForceObserver:
    """Model-based estimate of the external force on the trunk (an :class:`Estimator`).

    Args:
        robot: the robot description.
        dt: nominal sample period [s] (0.005 at the 200 Hz physics rate, 0.02 at the
            50 Hz policy rate). The same settings give the same response at any rate.
        config: the observer's settings (:class:`ObserverConfig`; default its
            defaults).
        **overrides: fields of :class:`ObserverConfig` to set (``gain=20.0``).
    """

    def __init__(
        self,
        robot: RobotModel,
        dt: float,
        config: ObserverConfig | None = None,
        **overrides,
    ) -> None:
        unknown = sorted(set(overrides) - {f.name for f in dataclasses.fields(ObserverConfig)})
        if unknown:
            raise ConfigError(
                f"ExternalForceObserver: unknown settings {unknown}; ObserverConfig has "
                f"{[f.name for f in dataclasses.fields(ObserverConfig)]}"
            )
        cfg = dataclasses.replace(config or ObserverConfig(), **overrides)
        self.config = cfg
        """The :class:`ObserverConfig` this observer runs with."""
        gain = cfg.gain
        mu = cfg.mu
        strict = cfg.strict
        friction_model = cfg.friction_model
        friction_eps = cfg.friction_eps
        force_filter_tau = cfg.force_filter_tau
        contact_force_on = cfg.contact_force_on
        contact_force_off = cfg.contact_force_off
        confidence_force = cfg.confidence_force
        settle_time = cfg.settle_time
        max_force = cfg.max_force
        trunk_wrench = cfg.trunk_wrench
        kf_options = cfg.kf_options
        quat_tol = cfg.quat_tol
        attitude_tau = cfg.attitude_tau
        max_gap = cfg.max_gap
        joint_limit_margin = cfg.joint_limit_margin
        momentum_velocity_tau = cfg.momentum_velocity_tau
        split = cfg.split
        contact_filter_tau = cfg.contact_filter_tau
        quadrature = cfg.quadrature
        hold_period = cfg.hold_period
        limit_hold_time = cfg.limit_hold_time
        engine = cfg.engine
        if not dt > 0:
            raise ConfigError(f"dt: expected a positive sample period [s]; got {dt!r}")
        if not contact_force_on > contact_force_off >= 0:
            raise ConfigError(
                "contact_force_on > contact_force_off >= 0 required; got "
                f"{contact_force_on!r}, {contact_force_off!r}"
            )
        for name, value, unit in (
            ("force_filter_tau", force_filter_tau, "s"),
            ("force_slow_tau", cfg.force_slow_tau, "s"),
            ("force_band", cfg.force_band, "N"),
        ):
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not value >= 0:
                raise ConfigError(f"{name}: expected a number >= 0 [{unit}]; got {value!r}")
        if split not in ("interval", "residual"):
            raise ConfigError(f"split: expected 'interval' or 'residual'; got {split!r}")
        if not momentum_velocity_tau >= 0:
            raise ConfigError(
                f"momentum_velocity_tau: expected >= 0 [s]; got {momentum_velocity_tau!r}"
            )
        if not max_gap > 0:
            raise ConfigError(f"max_gap: expected > 0 [s]; got {max_gap!r}")
        if not joint_limit_margin >= 0:
            raise ConfigError(
                f"joint_limit_margin: expected >= 0 [rad]; got {joint_limit_margin!r}"
            )
        if quadrature == "auto":
            quadrature = "left" if dt <= hold_period * (1 + 1e-9) else "trapezoid"
        self.quadrature = quadrature
        self.robot = robot
        self.dt = float(dt)
        self.strict = bool(strict)
        self.observer = MomentumObserver(
            robot,
            gain,
            dt,
            friction_model=friction_model,
            friction_eps=friction_eps,
            quadrature=quadrature,
            friction_velocity=cfg.friction_velocity,
        )
        self.qp = ContactWrenchQP(robot, mu=mu, trunk_wrench=trunk_wrench)
        self.kf = BaseVelocityKF(robot, dt, **{"quadrature": quadrature, **(kf_options or {})})
        self.kinematics = ContactKinematics(robot)
        self.attitude = AttitudeFilter(attitude_tau)
        self.gain = float(np.max(self.observer.gain))
        self.force_filter_tau = float(force_filter_tau)
        self.force_slow_tau = float(cfg.force_slow_tau)
        self.force_band = float(cfg.force_band)
        self.contact_force_on = float(contact_force_on)
        if confidence_force is None:
            confidence_force = robot.total_mass * 9.81
        if not confidence_force > contact_force_off:
            raise ConfigError(
                f"confidence_force: expected > contact_force_off [N]; got {confidence_force!r}"
            )
        self.confidence_force = float(confidence_force)
        self.contact_force_off = float(contact_force_off)
        self.settle_time = 3.0 / self.gain if settle_time is None else float(settle_time)
        self.max_force = 5.0 * robot.total_mass * 9.81 if max_force is None else float(max_force)
        self.quat_tol = float(quat_tol)
        self.max_gap = float(max_gap)
        self.momentum_velocity_tau = float(momentum_velocity_tau)
        self.split = split
        self._split_x = np.zeros(self.qp.n)  # low-passed interval split (interval mode)
        self._all_feet = np.ones(4, dtype=bool)
        self._split_a = math.exp(-self.gain * self.dt)
        if contact_filter_tau is not None and not contact_filter_tau >= 0:
            raise ConfigError(
                f"contact_filter_tau: expected None or >= 0 [s]; got {contact_filter_tau!r}"
            )
        self.contact_filter_tau = contact_filter_tau
        if not limit_hold_time >= 0:
            raise ConfigError(f"limit_hold_time: expected >= 0 [s]; got {limit_hold_time!r}")
        self.limit_hold_time = float(limit_hold_time)
        self._v_mom = np.zeros(3)
        nq, nv = robot.pin_model.nq, robot.pin_model.nv
        self._idx_q = robot.pin_joint_q_index
        self._idx_v = robot.pin_joint_v_index
        # Joints within joint_limit_margin of a position limit (canonical order bounds).
        pm = robot.pin_model
        self._q_low = pm.lowerPositionLimit[self._idx_q] + joint_limit_margin
        self._q_high = pm.upperPositionLimit[self._idx_q] - joint_limit_margin
        # Per-leg joint columns (Pinocchio v indices) in canonical leg order.
        self._leg_cols = self._idx_v.reshape(4, 3)
        # Scratch.
        self._q = np.zeros(nq)
        self._v = np.zeros(nv)
        self._dq_pin = np.zeros(compiled_observer.NJ)
        self._R = np.eye(3)
        # The interval's contact geometry (see _interval_geometry): the previous
        # sample's Jacobians and orientation, and the interval's own.
        self._J_prev = np.zeros((4, 3, nv))
        self._R_prev = np.eye(3)
        self._J_int = np.zeros((4, 3, nv))
        self._R_int = np.eye(3)
        self._have_prev = False
        self._buf = np.zeros(compiled_observer.BUF_SIZE)
        # J (4, 3, nv) flat index of M[i, b, a] = J[i, a, leg_cols[i, b]] (M_i = J_leg,i^T).
        leg = np.arange(4)[:, None, None]
        a = np.arange(3)[None, None, :]
        self._leg_JT_index = (leg * 3 * nv + a * nv + self._leg_cols[:, :, None]).astype(np.intp)
        self._leg_JT = np.zeros((4, 3, 3))
        # dq in Pinocchio's joint order from the sample buffer (its joint_vel part).
        self._dq_pin_from_buf = compiled_observer.B_DQ + np.argsort(self._idx_v)
        self._f_filter_a = self._filter_coefficient(self.dt)
        self._slow_filter_a = self._filter_coefficient(self.dt, self.force_slow_tau)
        if engine not in ("auto", "compiled", "numpy"):
            raise ConfigError(f"engine: expected 'auto', 'compiled' or 'numpy'; got {engine!r}")
        why = compiled_observer.supports(self) if engine != "numpy" else "engine='numpy'"
        if engine == "compiled" and why is not None:
            raise ConfigError(f"engine='compiled' is not available: {why}")
        self.engine = "numpy" if why is not None else "compiled"
        """The engine in use: ``"compiled"`` or ``"numpy"``."""
        self._core = compiled_observer.CompiledObserverState(self) if why is None else None
        if self._core is not None:
            self._pin_data = self.kinematics.data
            self._pin_data_dyn = self.observer.data
            self._frame_ids = tuple(self.kinematics.frame_ids)
        self.reset()

    def _filter_coefficient(self, h: float, tau: float | None = None) -> float:
        """Exact discretization over ``h`` [s] of a first-order low-pass of time
        constant ``tau`` [s] (default: ``force_filter_tau``)."""
        tau = self.force_filter_tau if tau is None else tau
        return compiled_observer.lowpass_coefficient(h, tau)

    # ---------------------------------------------------------------- state
    def reset(self) -> None:
        """Forget the history (start of an episode)."""
        self._last: ForceEstimate | None = None
        self._pending: tuple[float, bool, float] | None = None  # (fmax, solved, time)
        self._contacts = np.zeros(4, dtype=bool)
        self._confidence = [0.0] * 4
        self._fz_filtered = [0.0] * 4
        self._restart()
        self.qp.reset()
        self.kf.reset()
        self._force_world = np.zeros(6)  # filtered trunk force [N], torque [N m]; world
        self._missed = 0
        self._was_at_limit = False
        self._limit_time = 0.0
        self._split_x[:] = 0.0
        self._last_timestamp: float | None = None
        if self._core is not None:
            self._core.reset()

    def _restart(self) -> None:
        """Restart the filters that integrate over time (after a reset, a long gap in
        the samples, or a diverged estimate): the momentum observer, the attitude
        filter, the momentum velocity, the interval split, and the settling clock. The
        contact state starts over as unknown (no leg in stance until the first interval
        says so: the legs that stood before a gap may swing after it), and the velocity
        filter keeps its velocity as the prior (:meth:`BaseVelocityKF.restart`)."""
        if self._pending is not None:
            self._last_estimate()  # from the state the restart is about to clear
        self.observer.reset()
        self.attitude.reset()
        self.kf.restart()
        self._contacts[:] = False
        for i in range(4):
            self._confidence[i] = 0.0
            self._fz_filtered[i] = 0.0
        self._v_mom_started = False
        self._split_started = False
        self._have_prev = False
        self._time = 0.0
        self._started = False
        if self._core is not None:
            self._core.restart()

    # ---------------------------------------------------------- validation
    def _problems(self, sample: ProprioSample) -> list[str]:
        """Fast check; the slow :meth:`ProprioSample.problems` only names what failed."""
        buf = self._buf
        try:
            jp, jv, jt = sample.joint_pos, sample.joint_vel, sample.joint_torque
            gy, ac, qu = sample.gyro, sample.accel, sample.quat_wxyz
            nj = (compiled_observer.NJ,)
            ok = (
                jp.shape == nj
                and jv.shape == nj
                and jt.shape == nj
                and gy.shape == (3,)
                and ac.shape == (3,)
                and qu.shape == (4,)
            )
            if ok:
                np.concatenate((jp, jv, jt, gy, ac, qu), out=buf)
                w, x, y, z = buf[_QUAT].tolist()
                qn = w * w + x * x + y * y + z * z
                ok = (
                    math.isfinite(float(buf.sum()))
                    and abs(math.sqrt(qn) - 1.0) <= self.quat_tol
                    and (sample.timestamp is None or math.isfinite(sample.timestamp))
                    and (sample.contacts is None or np.shape(sample.contacts) == (4,))
                )
        except (AttributeError, TypeError, ValueError):
            ok = False
        if ok:
            return []
        try:
            bad = sample.problems(self.quat_tol)
        except Exception as exc:  # a field that is not an array at all
            bad = [f"sample: cannot be read ({exc})"]
        return bad or ["sample: unreadable field"]

    def _last_estimate(self) -> ForceEstimate | None:
        """The estimate of the last good sample (built now if its update left it)."""
        pending, self._pending = self._pending, None
        if pending is not None:
            core = self._core
            fmax, solved, time = pending
            self._estimate(
                core.fw, core.R, fmax, solved, time, core.split_x, core.contacts != 0.0,
                core.kf_x.copy(), core.r,
            )  # fmt: skip
        return self._last

    def _unhealthy(self, problems: list[str]) -> ForceEstimate:
        last = self._last_estimate()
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
            torque_world=last.torque_world.copy(),
            torque_body=last.torque_body.copy(),
            foot_forces_world=last.foot_forces_world.copy(),
            contacts=last.contacts.copy(),
            base_velocity_world=last.base_velocity_world.copy(),
            residual=last.residual.copy(),
            source="observer",
            problems=tuple(problems),
        )

    # -------------------------------------------------------------- update
    def set_velocity(self, velocity_world) -> None:
        """Take ``velocity_world`` (3,) [m/s] (the trunk's, world frame) as the velocity
        filter's estimate, its covariance kept: a prior from elsewhere for the samples
        after a gap (the model bridge's prediction; otherwise the velocity of before
        the gap is the prior, :meth:`BaseVelocityKF.restart`). NaN or inf: ignored.

        Raises:
            InputError: not three numbers.
        """
        v = np.asarray(velocity_world, dtype=np.float64)
        if v.shape != (3,):
            raise InputError(f"velocity_world: expected shape (3,) [m/s], got {v.shape}")
        if not np.isfinite(v).all():
            return
        self.kf.kf.x[:, 0] = v
        if self._core is not None:
            self._core.kf_x[:] = v

    def skip(self, count: int = 1) -> None:
        """Note ``count`` samples that never arrived: the next good sample's interval
        spans them (and a gap longer than ``max_gap`` restarts the observer), as after
        bad samples."""
        if count < 0:
            raise InputError(f"count: expected >= 0 missing samples, got {count}")
        self._missed += int(count)

    def consume(self, sample: ProprioSample) -> None:
        """:meth:`update` for a sample whose estimate nobody reads (the samples between
        two control steps): the same filtering, without building the
        :class:`ForceEstimate` (about a fifth of an update). The next :meth:`update`
        returns what it would have returned after :meth:`update` of this sample.

        Raises:
            InputError: as :meth:`update`.
        """
        self._update(sample, False)

    def update(self, sample: ProprioSample) -> ForceEstimate:
        """Consume one sample and return the current estimate.

        Args:
            sample: one :class:`ProprioSample` (canonical joint order); all its values
                are taken at one instant (as :func:`samples_from_env_proprio` gives).

        Returns:
            :class:`ForceEstimate` with ``force_world`` / ``force_body`` (3,) [N] at the
            trunk COM, ``foot_forces_world`` (4, 3) [N], ``contacts`` (4,),
            ``base_velocity_world`` (3,) [m/s], ``residual`` (18,) Pinocchio's
            convention, ``source="observer"``. On a bad sample with ``strict=False``:
            the previous values with ``healthy=False`` and ``problems``. A sample whose
            ``timestamp`` does not advance past the last good one's (a stale stream
            re-sending its last samples) is a bad sample that counts as missed
            (:meth:`skip`); one more than ``max_gap`` before it (a clock that started
            over) restarts the observer.

        Raises:
            InputError: a bad sample with ``strict=True`` (the message names the field).
        """
        return self._update(sample, True)

    def _update(self, sample: ProprioSample, build: bool) -> ForceEstimate | None:
        """:meth:`update`; with ``build=False`` the estimate is left to be built when
        it is read (:meth:`_last_estimate`), unless this sample diverged it."""
        problems = self._problems(sample)
        stamp = sample.timestamp if not problems else None
        if stamp is not None and self._last_timestamp is not None:
            if self._last_timestamp - self.max_gap <= stamp <= self._last_timestamp:
                # A stale stream re-sends its last samples: integrating them again would
                # read the repeated torques as force; each stands for a sample missed.
                problems = [f"timestamp did not advance ({stamp!r} s after "
                            f"{self._last_timestamp!r} s)"]  # fmt: skip
            elif stamp < self._last_timestamp:  # a clock that started over
                logger.warning(
                    "observer restarted: timestamp %r s after %r s", stamp, self._last_timestamp
                )
                self._restart()
                self._missed = 0
        if problems:
            if self.strict:
                raise InputError("bad proprioception sample: " + "; ".join(problems))
            logger.debug("skipping a bad sample: %s", problems)
            self._missed += 1
            return self._unhealthy(problems) if build else None
        if stamp is not None:
            self._last_timestamp = float(stamp)
        buf = self._buf
        h = self.dt * (self._missed + 1)
        if h > self.max_gap + 1e-12:
            # A gap too long for the interval means: restart (and stay unhealthy while
            # the observer settles).
            logger.warning("observer restarted after %d missed samples", self._missed)
            self._restart()
            h = self.dt
        step_dt = None if self._missed == 0 else h
        self._missed = 0
        if self._core is not None:
            return self._update_compiled(sample, h, step_dt is None, build)

        # --- orientation (filtered) and configuration (Pinocchio's convention)
        w, x, y, z = self.attitude.step(buf[_QUAT].tolist(), buf[_GYRO].tolist(), h)
        q = self._q
        q[3:7] = (x, y, z, w)
        q[self._idx_q] = buf[_Q]
        R = self._R
        R[:] = (
            (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
            (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
            (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
        )
        gyro = buf[_GYRO]
        dq_pin = self._dq_pin
        np.take(buf, self._dq_pin_from_buf, out=dq_pin)

        # --- kinematics and base velocity
        J = self.kinematics.compute(q)
        J_int, R_int = self._interval_geometry(J, R)
        kf = self.kf
        kf.predict(R, buf[_ACC], step_dt, gyro)
        legs = kf.leg_measurements(J, gyro, dq_pin)
        kf.correct(legs, self._confidence)
        v_world = kf.kf.x[:, 0]
        v_mom = self._momentum_velocity(v_world, h)

        # --- momentum observer
        v = self._v
        np.dot(v_mom, R, out=v[0:3])  # R^T v_world
        v[3:6] = gyro
        v[6:] = dq_pin
        has_interval = self.observer.initialized  # tau_ext_k exists from the 2nd sample
        r = self.observer.step(q, v, buf[_TAU], step_dt)

        # --- joints at a position limit: their rows hold the stop's unsensed torque
        qj = buf[_Q]
        at_limit = (qj > self._q_high) | (qj < self._q_low)
        if at_limit.any():
            untrusted = self._idx_v[at_limit]
            leg_at_limit = at_limit.reshape(4, 3).any(axis=1).tolist()
        else:
            untrusted = None
            leg_at_limit = _NO_LEG_AT_LIMIT

        # --- contact state from the legs' own rows (or the given flags)
        contacts = self._contacts
        confidence = self._confidence
        if sample.contacts is not None:
            for i in range(4):
                c = bool(sample.contacts[i])
                contacts[i] = c
                confidence[i] = 1.0 if c else 0.0
        else:
            fz = self._contact_forces(J_int, r, h, has_interval)
            f_on, f_off = self.contact_force_on, self.contact_force_off
            span = self.confidence_force - f_off
            was_down = contacts.copy()
            for i in range(4):
                if leg_at_limit[i]:
                    # Its own rows cannot say; the QP may load it (f_z >= 0) and the
                    # velocity filter does not trust it.
                    contacts[i] = True
                    confidence[i] = 0.0
                    continue
                f = fz[i]
                c = f > f_off if contacts[i] else f > f_on
                contacts[i] = c
                confidence[i] = min((f - f_off) / span, 1.0) if c else 0.0

        # --- contact QP
        if self.split == "interval":
            sol, solved = self._interval_split(
                J_int, R_int, untrusted, sample.contacts, h, step_dt, has_interval
            )
        else:
            sol = self.qp.solve_unchecked(r, J, R, contacts, untrusted)
            solved = self.qp.last_solved
        if self.split == "residual" and untrusted is not None and sample.contacts is None:
            # What the QP loaded, with the usual hysteresis (an unsolved QP: as before).
            for i in range(4):
                if leg_at_limit[i]:
                    if solved:
                        f = sol[3 * i + 2]
                        contacts[i] = f > (f_off if was_down[i] else f_on)
                    else:
                        contacts[i] = was_down[i]
        # the trunk force (3,) [and torque (3,)], world frame
        wrench_qp = sol[compiled_observer.NF :]

        # --- output filter (exact discretization of the first-order low-pass)
        self._time += h
        fw = self._force_world[: len(wrench_qp)]
        if self._started:
            if step_dt is None:
                a, a_slow = self._f_filter_a, self._slow_filter_a
            else:
                a = self._filter_coefficient(h)
                a_slow = self._filter_coefficient(h, self.force_slow_tau)
            compiled_observer.output_filter(
                fw, wrench_qp, len(wrench_qp), a, a_slow, self.force_band
            )
        else:
            fw[:] = wrench_qp
            self._started = self.observer.initialized and self._time > 1.5 * self.dt

        fw = self._force_world
        return self._estimate(
            fw, R, float(np.abs(fw[0:3]).max()), solved, self._time, sol, contacts,
            v_world.copy(), r,
        )  # fmt: skip

    def _estimate(self, fw, R, fmax, solved, time, split, contacts, v_world, r) -> ForceEstimate:
        """The :class:`ForceEstimate` of this sample, with its health (both engines).

        ``fw`` (6,) the filtered trunk force and torque, world frame (zeroed here, with
        a restart, when not finite; the torque stays zero with ``trunk_wrench="force"``),
        ``fmax`` the force's largest magnitude, ``time`` [s] since the (re)start,
        ``split`` the split's (n,) solution, ``v_world`` a copy of the velocity.
        """
        problems_out: list[str] = []
        if time < self.settle_time:
            problems_out.append("observer settling after a reset")
        if not solved:
            problems_out.append("contact QP not solved")
        if not fmax <= self.max_force:
            problems_out.append("force estimate diverged")
            if not math.isfinite(fmax):
                fw[:] = 0.0
                self._restart()
                self.kf.reset()
                if self._core is not None:
                    self._core.reset_kf()
        est = ForceEstimate(
            force_world=fw[0:3].copy(),
            force_body=fw[0:3] @ R,
            torque_world=fw[3:6].copy(),
            torque_body=fw[3:6] @ R,
            healthy=not problems_out,
            foot_forces_world=split[: compiled_observer.NF].reshape(4, 3).copy(),
            contacts=np.array(contacts, dtype=bool),
            base_velocity_world=v_world,
            residual=r.copy(),
            source="observer",
            problems=tuple(problems_out),
        )
        self._last = est
        return est

    def _update_compiled(
        self, sample: ProprioSample, h: float, nominal: bool, build: bool = True
    ) -> ForceEstimate | None:
        """The rest of :meth:`update` on the compiled engine (a checked sample in
        ``_buf``; ``h`` the time since the previous good sample). With ``build=False``
        and a finite, bounded force the estimate is left pending (its inputs stay in
        the engine's state until the next sample or restart)."""
        core, buf = self._core, self._buf
        core.pre(buf, h)
        q = core.q
        model, data = self.kinematics.model, self._pin_data
        pin.computeJointJacobians(model, data, q)
        f0, f1, f2, f3 = self._frame_ids
        lwa = pin.LOCAL_WORLD_ALIGNED
        core.mid(
            pin.getFrameJacobian(model, data, f0, lwa),
            pin.getFrameJacobian(model, data, f1, lwa),
            pin.getFrameJacobian(model, data, f2, lwa),
            pin.getFrameJacobian(model, data, f3, lwa),
            buf,
            h,
        )
        dyn = self._pin_data_dyn
        M = pin.crba(model, dyn, q)
        nle = pin.nonLinearEffects(model, dyn, q, core.v)
        flags = sample.contacts
        if flags is None:
            solved, fmax = core.post(M, nle, buf, core.no_flags, False, h, nominal)
        else:
            fl = np.asarray(flags, dtype=np.float64)
            solved, fmax = core.post(M, nle, buf, fl, True, h, nominal)
        if not build and fmax <= self.max_force:
            self._pending = (fmax, solved, float(core.s[compiled_observer.S_TIME]))
            return None
        self._pending = None
        return self._estimate(
            core.fw,
            core.R,
            fmax,
            solved,
            core.s[compiled_observer.S_TIME],
            core.split_x,
            core.contacts != 0.0,
            core.kf_x.copy(),
            core.r,
        )

    def _interval_geometry(self, J: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Contact Jacobians (4, 3, nv) and trunk orientation (3, 3) of the interval
        that ends with this sample, for splitting its ``tau_ext_k``: those of the
        interval's START, the previous sample (this sample's after a (re)start).

        The interval's generalized force is what the feet and the push applied over
        it, and a simulator's step applies its contact forces at the configuration it
        starts from. A trotting leg turns ~0.05 rad in a 5 ms step: split with this
        sample's Jacobians instead, the stance feet's load leaked into the trunk force
        along the walking direction (x bias -2.2 N at 1 m/s, RMSE 2.6 N; with the
        start's, -0.5 N and 1.35 N; ``benchmarks/bench_observer_walking.py --speed
        1.0``). At the policy rate (a 20 ms interval, trapezoid quadrature) the start
        measured better too than the mean of both ends (x RMSE 2.5 against 3.2-4.2 N).
        Returns internal buffers (overwritten by the next call).
        """
        # Two buffers swap roles: the previous sample's become the interval's, and the
        # other takes this sample's (one copy per call).
        self._J_int, self._J_prev = self._J_prev, self._J_int
        self._R_int, self._R_prev = self._R_prev, self._R_int
        self._J_prev[:] = J
        self._R_prev[:] = R
        if not self._have_prev:
            self._have_prev = True
            return self._J_prev, self._R_prev
        return self._J_int, self._R_int

    def _interval_split(self, J, R, untrusted, flags, h: float, step_dt, has_interval: bool):
        """Split this interval's unfiltered ``tau_ext_k`` and low-pass the split.

        Every foot may carry force (the feet in the air get what their own rows say,
        about zero), unless the sample has contact flags. A sample with a joint at
        its limit holds the previous split. Returns ``(x (n,), solved)``.
        """
        x = self._split_x
        # The interval [k-1, k] touched a stop if either end was at a limit. A short
        # touch (a stop hit in a stride) holds the split; a joint kept at its stop
        # for longer than limit_hold_time is split without its rows.
        at_limit = untrusted is not None
        touched = at_limit or self._was_at_limit
        self._was_at_limit = at_limit
        self._limit_time = self._limit_time + h if at_limit else 0.0
        if not has_interval:
            return x, True
        rows = None
        if touched:
            if self._limit_time <= self.limit_hold_time or not at_limit:
                return x, True
            rows = untrusted
        feet = self._all_feet if flags is None else np.asarray(flags, dtype=bool)
        sol = self.qp.solve_least_squares(self.observer._ext, J, R, feet, rows)
        if sol is None:
            return x, False
        if not self._split_started:
            x[:] = sol
            self._split_started = True
        else:
            a = self._split_a if step_dt is None else math.exp(-self.gain * h)
            # x <- a x + (1 - a) sol
            x -= sol
            x *= a
            x += sol
        return x, True

    def _momentum_velocity(self, v_kf: np.ndarray, h: float) -> np.ndarray:
        """(3,) the trunk velocity for the momentum observer, world frame [m/s]:
        the IMU's increment plus a first-order pull toward the KF's ``v_kf``."""
        tau = self.momentum_velocity_tau
        if tau == 0.0:
            return v_kf
        vm = self._v_mom
        if not self._v_mom_started:
            vm[:] = v_kf
            self._v_mom_started = True
            return vm
        vm += self.kf.last_increment
        # Right after a (re)start the KF's own error is large and shrinking: follow
        # it at the age of the estimate, up to tau.
        tau = min(tau, max(self._time, h))
        vm += (1.0 - math.exp(-h / tau)) * (v_kf - vm)
        return vm

    def _contact_forces(self, J, r, h: float, has_interval: bool) -> list[float]:
        """(4,) vertical foot forces [N] for the contact state: each leg's own rows of
        the interval's unfiltered ``tau_ext_k`` through a low-pass of
        ``contact_filter_tau`` (the residual ``r`` itself when that is None)."""
        tau = self.contact_filter_tau
        if tau is None:
            return self._leg_normal_forces(J, r)
        fzf = self._fz_filtered
        if not has_interval:
            return fzf
        raw = self._leg_normal_forces(J, self.observer._ext)
        a = 1.0 if tau == 0.0 else 1.0 - math.exp(-h / tau)
        for i in range(4):
            fzf[i] += a * (raw[i] - fzf[i])
        return fzf

    def _leg_normal_forces(self, J: np.ndarray, r: np.ndarray) -> list[float]:
        """(4,) vertical foot forces [N] from each leg's joint rows: ``J_leg^T f = r_leg``."""
        M = self._leg_JT
        np.take(J, self._leg_JT_index, out=M)  # (4, 3, 3): M[i] = J_leg,i^T
        out = []
        # Cramer's rule for f_z of M_i f = r_leg,i (plain floats: four 3x3 systems).
        for ((a, b, c), (d, e, f), (g, h, k)), (r0, r1, r2) in zip(
            M.tolist(), r[self._leg_cols].tolist()
        ):
            det = a * (e * k - f * h) - b * (d * k - f * g) + c * (d * h - e * g)
            num = a * (e * r2 - r1 * h) - b * (d * r2 - r1 * g) + r0 * (d * h - e * g)
            out.append(num / det if det != 0.0 and math.isfinite(det) else 0.0)
        return out
