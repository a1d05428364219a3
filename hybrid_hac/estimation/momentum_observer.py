"""Discrete generalized-momentum observer on the floating-base Pinocchio model.

The rigid-body dynamics of the robot, in Pinocchio's coordinates (``v`` (18,): trunk
linear and angular velocity in the trunk frame, then the joints in Pinocchio's
order), are

    M(q) dv/dt + C(q, v) v + g(q) = S^T tau + tau_ext

with ``S^T tau`` the joint torques placed on the joint rows and ``tau_ext`` every
generalized force that is not modelled: ground reactions and the push on the trunk.
With the generalized momentum ``p = M(q) v`` and ``dM/dt = C + C^T``,
``dp/dt = S^T tau + C^T v - g + tau_ext``. The observer (De Luca and Mattone, 2005)
is the continuous first-order filter

    dr/dt = K (tau_ext - r),   r = K (p - p_0 - int (S^T tau + C^T v - g + r) dt),

a low-pass of ``tau_ext`` with time constant ``1 / K``.

Discretization (rate independent). Over one sample interval ``[t_{k-1}, t_k]`` of
length ``h`` the momentum balance gives the interval mean of ``tau_ext``:

    tau_ext_k = (p_k - p_{k-1}) / h - mean(S^T tau + C^T v - g).

``C^T v`` needs the Coriolis matrix; it is not computed. Since ``C^T v - g =
dM/dt v - (C v + g) = dM/dt v - nle``, and the trapezoidal rule applied to both
``dM/dt v`` (``int dM/dt v dt ~ (M_k - M_{k-1}) (v_k + v_{k-1}) / 2``) and ``nle``
and ``S^T tau`` gives

    tau_ext_k = (M_k + M_{k-1}) / 2 (v_k - v_{k-1}) / h + (b_k + b_{k-1}) / 2,
    b = nle(q, v) - S^T tau,

second-order accurate in ``h`` for smooth signals, with one ``crba`` and one
``nonLinearEffects`` per sample (``quadrature="trapezoid"``). The default
``quadrature="left"`` takes the interval's start instead,

    tau_ext_k = M_{k-1} (v_k - v_{k-1}) / h + b_{k-1},

which is EXACT for a simulator that holds each sample's torque and forces over the
step that follows it (MuJoCo's semi-implicit Euler, and a motor torque command held
until the next one): on a trotting Go1 in MuJoCo the trapezoid's average of the
start and end Coriolis terms (legs swinging at 20 rad/s change ``nle`` by tens of N
within one 5 ms step at touch-down) put errors of up to 70 N on single samples of the
trunk rows. (The momentum form and this one are the same sum, rearranged:
``M_k v_k - M_{k-1} v_{k-1} - (M_k - M_{k-1}) (v_k + v_{k-1}) / 2 = (M_k + M_{k-1})
(v_k - v_{k-1}) / 2``; a test checks it against the Coriolis-matrix form.) The filter
is then discretized exactly for a piecewise-constant input:

    r_k = a r_{k-1} + (1 - a) tau_ext_k,   a = exp(-K h),

so that ``r_k = tau_ext (1 - exp(-K t_k))`` for a constant ``tau_ext`` at ANY sample
rate (the textbook rectangle-rule form has ``a = 1 - K h`` and needs ``K h < 1``;
its response depends on the rate). Any ``K > 0`` is allowed.

Optionally a joint friction model (Coulomb ``tau_c tanh(dq / eps)`` plus viscous
``b dq``, with ``tau_c = robot.joint_friction`` and ``b = robot.joint_damping``) is
subtracted from the measured joint torque, so that friction is not reported as an
external force. By default (``friction_velocity="sample"``) it is evaluated at each
sample's ``dq`` and held over the interval after it, as the torque. With
``friction_velocity="interval"`` it is a property of the INTERVAL, evaluated at the
interval's mean velocity ``dq = (q_k - q_{k-1}) / h``: the viscous impulse
``int b dq dt`` is exactly ``b (q_k - q_{k-1})`` for any joint motion, and it is
MuJoCo's as well (its implicit step applies the damping at the step's end velocity,
and integrates the position with it). On a Go1 plant with 1-2 N m s/rad of damping
(the observer given the plant's own parameters, ``go1_low_v2`` walking it), the
sample's velocity read 1.1 N of force standing and 2.3 N walking at 1 m/s, the
interval's mean 0.3 and 0.1 N. Static friction (``dq = 0``) is not observable and
stays in ``r``.
The rotors' armature (``robot.pin_model.armature`` [kg m^2], the reflected rotor
inertia on each joint, :attr:`RobotParams.armature`) is part of ``M(q)``: Pinocchio's
``crba`` adds it to the joint diagonal, so ``M`` above is the rigid bodies' mass
matrix plus ``diag(0_6, armature)``. With all three, for each joint ``j`` (N m, rad/s,
rad/s^2) the row of ``S^T tau`` is ``tau_j - b_j dq_j - tau_c,j tanh(dq_j / eps)``
(``dq_j`` the sample's or the interval's mean) and ``armature_j ddq_j`` sits on the left-hand side.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from hybrid_hac.errors import ConfigError, InputError
from hybrid_hac.robot import RobotModel
from hybrid_hac.robot_params import COULOMB_EPS

__all__ = ["MomentumObserver", "joint_friction_torque"]


def joint_friction_torque(
    joint_vel: np.ndarray, coulomb: np.ndarray, viscous: np.ndarray, eps: float
) -> np.ndarray:
    """Smooth joint friction model ``coulomb tanh(dq / eps) + viscous dq``.

    Args:
        joint_vel: (..., n) joint velocities [rad/s].
        coulomb: (n,) Coulomb friction torque [N m].
        viscous: (n,) viscous coefficient [N m s / rad].
        eps: velocity scale of the smooth sign [rad/s].

    Returns:
        (..., n) friction torque [N m], opposing the motion (it is subtracted from the
        motor torque to get the torque that drives the rigid-body dynamics).
    """
    joint_vel = np.asarray(joint_vel, dtype=np.float64)
    return coulomb * np.tanh(joint_vel / eps) + viscous * joint_vel


class MomentumObserver:
    """Generalized-momentum observer of the external generalized force (18,).

    Example::

        obs = MomentumObserver(robot, gain=40.0, dt=0.005)
        r = obs.update(q, v, tau)   # r (18,) converges to J^T f of all contacts

    Args:
        robot: the robot description (its ``pin_model`` is shared, not modified). Any
            object with ``pin_model``, ``pin_joint_v_index`` (the ``v`` index of each
            actuated joint, in the order of ``tau``), ``joint_friction`` and
            ``joint_damping`` will do (the tests use a 1-DoF pendulum).
        gain: observer gain ``K`` [1/s] (time constant ``1 / K``): a scalar, or (nv,)
            per Pinocchio velocity coordinate.
        dt: nominal sample period [s] (the time between two calls of :meth:`update`).
        friction_model: subtract the joint friction model from ``tau``.
        friction_eps: velocity scale of the smooth Coulomb sign [rad/s].
        quadrature: ``"left"`` (default) or ``"trapezoid"`` (see the module docstring).
        friction_velocity: the velocity of the friction model: ``"sample"`` (default,
            the sample's ``dq``, held over the interval after it) or ``"interval"``
            (the interval's mean, ``(q_k - q_{k-1}) / h``; see the module docstring).

    Raises:
        ConfigError: ``dt <= 0`` or ``gain <= 0``.
    """

    def __init__(
        self,
        robot: RobotModel,
        gain: float | np.ndarray,
        dt: float,
        friction_model: bool = False,
        friction_eps: float = COULOMB_EPS,
        quadrature: str = "left",
        friction_velocity: str = "sample",
    ) -> None:
        model = robot.pin_model
        if friction_velocity not in ("sample", "interval"):
            raise ConfigError(
                f"friction_velocity: expected 'sample' or 'interval'; got {friction_velocity!r}"
            )
        self.friction_velocity = friction_velocity
        self._interval_friction = friction_velocity == "interval"
        if quadrature not in ("left", "trapezoid"):
            raise ConfigError(f"quadrature: expected 'left' or 'trapezoid'; got {quadrature!r}")
        self.quadrature = quadrature
        if not dt > 0:
            raise ConfigError(f"dt: expected a positive sample period [s]; got {dt!r}")
        gain_v = np.broadcast_to(np.asarray(gain, dtype=np.float64), (model.nv,)).copy()
        if not np.all(gain_v > 0):
            raise ConfigError(f"gain: expected positive values [1/s]; got {gain!r}")
        if not friction_eps > 0:
            raise ConfigError(
                f"friction_eps: expected a positive velocity [rad/s]; got {friction_eps!r}"
            )
        self.robot = robot
        self.model = model
        self.data = model.createData()
        self.gain = gain_v
        self.dt = float(dt)
        self.friction_model = bool(friction_model)
        self.friction_eps = float(friction_eps)
        self._idx_v = robot.pin_joint_v_index
        self._idx_q = np.asarray(robot.pin_joint_q_index, dtype=np.intp)
        self._coulomb = robot.joint_friction.astype(np.float64)
        self._viscous = robot.joint_damping.astype(np.float64)
        self._n_tau = len(self._idx_v)
        self._inv_eps = 1.0 / self.friction_eps
        nv = model.nv
        # Filter coefficients for the nominal period (others are computed on demand).
        self._a_nom = np.exp(-gain_v * self.dt)
        self._scalar_gain = bool(np.all(gain_v == gain_v[0]))
        # Scratch and state, allocated once.
        self._tmp = np.zeros(self._n_tau)
        self._M_prev = np.zeros((nv, nv))
        self._M_sum = np.zeros((nv, nv))
        self._v_prev = np.zeros(nv)
        self._qj_prev = np.zeros(len(self._idx_v))
        self._dv = np.zeros(nv)
        self._b = np.zeros(nv)
        self._b_prev = np.zeros(nv)
        self._ext = np.zeros(nv)
        self._r = np.zeros(nv)
        self._initialized = False
        # Some Pinocchio versions fill only the upper triangle of M in crba.
        q0 = pin.neutral(model)
        M0 = pin.crba(model, self.data, q0)
        self._crba_full = bool(np.allclose(M0, M0.T))

    # ---------------------------------------------------------------- state
    @property
    def residual(self) -> np.ndarray:
        """(nv,) the latest residual ``r`` (a copy), Pinocchio's convention."""
        return self._r.copy()

    @property
    def external_force_mean(self) -> np.ndarray:
        """(nv,) the unfiltered interval mean ``tau_ext_k`` of the last step (a copy)."""
        return self._ext.copy()

    @property
    def initialized(self) -> bool:
        """Whether the first sample after a reset has been taken."""
        return self._initialized

    def reset(self) -> None:
        """Forget the history: the next :meth:`update` starts the filter and returns zeros."""
        self._initialized = False
        self._r[:] = 0.0
        self._ext[:] = 0.0

    # --------------------------------------------------------------- update
    def update(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Consume one sample and return the residual.

        Args:
            q: (19,) Pinocchio configuration (position [m], quaternion x,y,z,w, joints
                in Pinocchio's order [rad]).
            v: (18,) Pinocchio velocity (trunk linear velocity in the TRUNK frame
                [m/s], angular velocity in the trunk frame [rad/s], joints [rad/s]).
            tau: (12,) measured joint torques, CANONICAL order (FR, FL, RR, RL) [N m]
                (generally: the order of ``robot.pin_joint_v_index``).

        Returns:
            r: (18,) estimate of the external generalized force ``tau_ext`` in
            Pinocchio's convention (a copy): rows 0:3 a force [N] and 3:6 a torque
            [N m] on the trunk in the trunk frame, then joint torques [N m].

        Raises:
            InputError: wrong shape or a non-finite value (the state is not changed).
        """
        q = np.asarray(q, dtype=np.float64)
        v = np.asarray(v, dtype=np.float64)
        tau = np.asarray(tau, dtype=np.float64)
        for name, arr, n in (
            ("q", q, self.model.nq),
            ("v", v, self.model.nv),
            ("tau", tau, self._n_tau),
        ):
            if arr.shape != (n,):
                raise InputError(f"{name}: expected shape ({n},), got {arr.shape}")
            if not np.isfinite(arr).all():
                raise InputError(f"{name}: holds NaN or inf")
        return self.step(q, v, tau).copy()

    def step(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, dt: float | None = None):
        """:meth:`update` without input checks; returns the internal buffer (no copy).

        Args:
            q, v, tau: as in :meth:`update` (float64 arrays of the right shapes).
            dt: the time since the previous sample [s] when it differs from the
                nominal ``dt`` (a dropped sample); ``None`` for the nominal period.

        Returns:
            (nv,) residual; the array is overwritten by the next call.
        """
        model, data = self.model, self.data
        M = pin.crba(model, data, q)
        if not self._crba_full:
            M = np.triu(M) + np.triu(M, 1).T
        b = self._b
        np.negative(pin.nonLinearEffects(model, data, q, v), out=b)  # b = -nle for now
        if self.friction_model and not self._interval_friction:
            tmp = self._tmp
            dq = v[self._idx_v]  # canonical order (a copy)
            np.multiply(dq, self._inv_eps, out=tmp)
            np.tanh(tmp, out=tmp)
            tmp *= self._coulomb
            dq *= self._viscous
            tmp += dq
            np.subtract(tau, tmp, out=tmp)
            b[self._idx_v] += tmp  # S^T (tau - friction), canonical -> Pinocchio
        else:
            b[self._idx_v] += tau  # S^T tau, canonical -> Pinocchio
        np.negative(b, out=b)  # b = nle - S^T tau_eff
        interval_friction = self.friction_model and self._interval_friction
        if interval_friction:
            qj = q[self._idx_q]  # canonical order (a copy)
        if self._initialized:
            h = self.dt if dt is None else float(dt)
            ext = self._ext
            np.subtract(v, self._v_prev, out=self._dv)
            if self.quadrature == "left":
                np.dot(self._M_prev, self._dv, out=ext)
                ext *= 1.0 / h
                ext += self._b_prev
            else:
                np.add(M, self._M_prev, out=self._M_sum)
                np.dot(self._M_sum, self._dv, out=ext)
                ext *= 0.5 / h
                ext += 0.5 * b
                ext += 0.5 * self._b_prev
            if interval_friction:
                # the friction of the interval, at its mean velocity (q_k - q_{k-1}) / h
                dq = (qj - self._qj_prev) / h
                fric = joint_friction_torque(dq, self._coulomb, self._viscous, self.friction_eps)
                ext[self._idx_v] += fric  # + S^T friction, canonical -> Pinocchio
            r = self._r
            if dt is None:
                a = self._a_nom
            elif self._scalar_gain:
                a = math.exp(-self.gain[0] * h)
            else:
                a = np.exp(-self.gain * h)
            # r <- a r + (1 - a) ext = ext + a (r - ext)
            r -= ext
            r *= a
            r += ext
        else:
            self._initialized = True
        self._M_prev[:] = M
        self._v_prev[:] = v
        if interval_friction:
            self._qj_prev[:] = qj
        self._b, self._b_prev = self._b_prev, b
        return self._r
