"""The compiled hot path of :meth:`ExternalForceObserver.update` (numba).

The NumPy implementation in :mod:`~hybrid_hac.estimation.external_force_observer`
(the attitude filter, :class:`BaseVelocityKF`, :class:`MomentumObserver`,
:class:`ContactWrenchQP`) is the reference: readable, one class per part, ~110 us per
sample of which ~8 us are Pinocchio's and the rest is the interpreter's cost of about
150 small NumPy calls. This module runs the same arithmetic for the default
configuration as three compiled kernels around the five Pinocchio calls:

1. :func:`_pre`: the attitude filter, the configuration ``q`` and ``R``;
2. (Pinocchio: ``computeJointJacobians``, four ``getFrameJacobian``, ``crba``)
3. :func:`_mid`: contact-point Jacobians, the interval's geometry, the velocity
   filter's prediction and correction, the momentum observer's trunk velocity ``v``;
4. (Pinocchio: ``nonLinearEffects(q, v)``)
5. :func:`_post`: the momentum observer's step, joints at a limit, the contact state,
   the interval split (a Cholesky solve of the 15 x 15 normal equations with the
   swing feet fixed) and its low-pass, the output low-pass.

What it covers (:func:`supports`): ``split="interval"`` with ``contact_filter_tau``
set, either ``trunk_wrench``, unit residual weights, a scalar observer gain and the
velocity filter's closed form (``fast=True``), i.e. the observer's defaults; any other
configuration runs the reference. The two agree to rounding on every path (dropped
samples, restarts, joints at a limit, contact flags, both quadratures):
``tests/estimation/test_compiled_observer.py`` compares them sample by sample.

State lives in plain float64 arrays (:class:`CompiledObserverState`), all of them
views of one vector, the arena (:data:`ARENA`, offsets ``L`` indexed by the ``K_*``
names), so that each kernel takes the arena instead of its arrays one by one; the
scalar state and the constants are two of its fields, indexed by the ``S_*`` and
``P_*`` names below. The kernels are cached on disk by numba (``cache=True``): the first
process compiles them (about 10 s), later ones load them.
"""

from __future__ import annotations

import math

import numpy as np

from hybrid_hac.estimation.base_velocity_kf import GRAVITY_WORLD
from hybrid_hac.estimation.contact_qp import FOOT_FORCES, UNTRUSTED_ROW_WEIGHT
from hybrid_hac.robot_params import NUM_JOINTS

try:
    import numba

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - numba is a dependency; the reference runs without it
    numba = None
    HAVE_NUMBA = False

__all__ = ["HAVE_NUMBA", "CompiledObserverState", "attitude_update", "quat_mul_exp", "supports"]


def _njit(fn):
    if not HAVE_NUMBA:  # pragma: no cover
        return fn
    return numba.njit(cache=True, nogil=True)(fn)


# Scalar state (vector ``s``): flags are 0.0 / 1.0.
# The sample buffer (BUF_SIZE,): one ProprioSample packed once per sample, canonical
# joint order; the slices below are the only place its layout is written.
NJ = NUM_JOINTS  # actuated joints (4 legs x hip, thigh, calf)
B_Q = 0  # joint_pos [rad], B_Q : B_Q + NJ
B_DQ = B_Q + NJ  # joint_vel [rad/s]
B_TAU = B_DQ + NJ  # joint_torque [N m]
B_GYRO = B_TAU + NJ  # gyro (3,) [rad/s], trunk frame
B_ACC = B_GYRO + 3  # accel (3,) [m/s^2], trunk frame
B_QUAT = B_ACC + 3  # quat_wxyz (4,)
BUF_SIZE = B_QUAT + 4
NF = FOOT_FORCES  # the split's foot forces (4 feet x 3, world frame) [N], first unknowns

S_ATT_HAS = 0  # attitude filter has an estimate
S_KF_HAVE_ACC = 1  # the velocity filter holds the previous world acceleration
S_KF_HAVE_LEVER = 2  # ... and the previous lever-arm velocity
S_KF_P = 3  # the velocity filter's covariance, P = p I [m^2/s^2]
S_HAVE_PREV = 4  # the previous sample's contact geometry exists
S_MOM_INIT = 5  # the momentum observer took its first sample
S_VMOM_STARTED = 6  # the momentum velocity follower started
S_SPLIT_STARTED = 7  # the interval split's low-pass started
S_TIME = 8  # time since the (re)start [s]
S_STARTED = 9  # the output low-pass started
S_WAS_AT_LIMIT = 10  # the previous sample had a joint at its limit
S_LIMIT_TIME = 11  # how long joints have been at a limit [s]
N_STATE = 12

# Constants (vector ``p``).
P_DT = 0  # nominal sample period [s]
P_ATT_TAU = 1  # attitude filter time constant [s]
P_RADIUS = 2  # foot sphere radius [m]
P_ACC_Q = 3  # accel_noise_density^2
P_LEG_VAR = 4  # leg_velocity_noise^2
P_TRANS_TIME = 5  # transition_time [s]
P_TRANS_SCALE = 6  # transition_noise_scale
P_GATE = 7  # outlier gate (< 0: none)
P_LEFT = 8  # 1: left-rule quadrature, 0: trapezoid
P_VMOM_TAU = 9  # momentum_velocity_tau [s]
P_GAIN = 10  # observer gain [1/s]
P_FRICTION = 11  # 1: subtract the joint friction model
P_INV_EPS = 12  # 1 / friction_eps [s/rad]
P_CONTACT_TAU = 13  # contact_filter_tau [s]
P_F_ON = 14  # contact_force_on [N]
P_F_OFF = 15  # contact_force_off [N]
P_HOLD = 16  # limit_hold_time [s]
P_SPLIT_A = 17  # exp(-gain dt)
P_FORCE_TAU = 18  # force_filter_tau [s]
P_F_FILTER_A = 19  # output filter coefficient at the nominal period
P_REG = 20  # the split's Tikhonov regularization
P_UNTRUSTED_W = 21  # weight of an untrusted residual row
P_CRBA_FULL = 22  # 1: crba returns the full symmetric matrix
P_GRAVITY = 23  # gravity acceleration [m/s^2] (world -z)
P_CONF_FORCE = 24  # confidence_force [N]
P_SLOW_TAU = 25  # force_slow_tau [s]
P_SLOW_A = 26  # slow filter coefficient at the nominal period
P_BAND = 27  # force_band [N]
P_FRICTION_INTERVAL = 28  # 1: the friction model at the interval's mean velocity
P_N = 29  # the split's unknowns (15 or 18)
N_PARAM = 30

# The arena: every float64 array of the state and its constants, one after another in
# one vector, each a view of it (``CompiledObserverState``'s attributes), so that a
# kernel call passes that vector and the offsets instead of some 70 arrays (numba's
# dispatch checks and unboxes each argument: about 0.25 us apiece). A field's shape
# names the sizes ``nq``, ``nv`` (Pinocchio's) and ``n`` (the split's unknowns).
ARENA = (
    ("s", (N_STATE,)),
    ("p", (N_PARAM,)),
    ("q_low", (NJ,)),
    ("q_high", (NJ,)),
    ("coulomb", (NJ,)),
    ("viscous", (NJ,)),
    ("imu", (3,)),
    ("skew_c", (3, 3)),
    ("att_q", (4,)),
    ("att_g", (3,)),
    ("kf_x", (3,)),
    ("acc_prev", (3,)),
    ("lever", (3,)),
    ("since_td", (4,)),
    ("was_stance", (4,)),
    ("leg_std", (4,)),
    ("contacts", (4,)),
    ("confidence", (4,)),
    ("fzf", (4,)),
    ("v_mom", (3,)),
    ("M_prev", ("nv", "nv")),
    ("v_prev", ("nv",)),
    ("b_prev", ("nv",)),
    ("qj_prev", (NJ,)),
    ("ext", ("nv",)),
    ("r", ("nv",)),
    ("J_prev", (4, 3, "nv")),
    ("R_prev", (3, 3)),
    ("split_x", ("n",)),
    ("fw", (6,)),  # the filtered trunk force [N] and torque [N m], world frame
    ("q", ("nq",)),
    ("R", (3, 3)),
    ("dq_pin", (NJ,)),
    ("v", ("nv",)),
    ("J", (4, 3, "nv")),
    ("J_int", (4, 3, "nv")),
    ("R_int", (3, 3)),
    ("last_inc", (3,)),
    ("w", (4,)),
    ("no_flags", (4,)),
    ("work", ("nv", "n")),  # the split's A
    ("H", ("n", "n")),
    ("g", ("n",)),
)
# A field's row in the offsets vector ``L`` (its start in the arena), in ARENA's order
# (K_RESIDUAL is ``r``; ``tests/estimation/test_compiled_observer.py`` checks the order).
K_S = 0
K_P = 1
K_Q_LOW = 2
K_Q_HIGH = 3
K_COULOMB = 4
K_VISCOUS = 5
K_IMU = 6
K_SKEW_C = 7
K_ATT_Q = 8
K_ATT_G = 9
K_KF_X = 10
K_ACC_PREV = 11
K_LEVER = 12
K_SINCE_TD = 13
K_WAS_STANCE = 14
K_LEG_STD = 15
K_CONTACTS = 16
K_CONFIDENCE = 17
K_FZF = 18
K_V_MOM = 19
K_M_PREV = 20
K_V_PREV = 21
K_B_PREV = 22
K_QJ_PREV = 23
K_EXT = 24
K_RESIDUAL = 25
K_J_PREV = 26
K_R_PREV = 27
K_SPLIT_X = 28
K_FW = 29
K_Q = 30
K_R = 31
K_DQ_PIN = 32
K_V = 33
K_J = 34
K_J_INT = 35
K_R_INT = 36
K_LAST_INC = 37
K_W = 38
K_NO_FLAGS = 39
K_WORK = 40
K_H = 41
K_G = 42
# The integer index vectors, rows of one (3, NJ) array ``I``.
I_Q, I_V, I_DQ_SRC = 0, 1, 2


def arena_shapes(nq: int, nv: int, n: int) -> list[tuple[int, ...]]:
    """Every :data:`ARENA` field's shape for these sizes, in order."""
    sizes = {"nq": nq, "nv": nv, "n": n}
    return [tuple(sizes.get(d, d) for d in shape) for _, shape in ARENA]


def supports(observer) -> str | None:
    """Why ``observer`` (an :class:`ExternalForceObserver`) cannot run compiled, or None."""
    if not HAVE_NUMBA:
        return "numba is not installed"
    if observer.split != "interval":
        return "split='residual'"
    if observer.contact_filter_tau is None:
        return "contact_filter_tau=None"
    qp = observer.qp
    if not qp._unit_weights:
        return "residual_weights other than 1"
    if not observer.observer._scalar_gain:
        return "a per-coordinate observer gain"
    if not observer.kf.fast:
        return "kf_options fast=False"
    return None


class CompiledObserverState:
    """Every array the compiled kernels read and write, for one observer.

    Built from an :class:`ExternalForceObserver` (its constants are copied); the
    observer calls :meth:`reset` / :meth:`restart` where its reference parts would
    reset.
    """

    def __init__(self, observer) -> None:
        robot = observer.robot
        kf, mom, qp = observer.kf, observer.observer, observer.qp
        nq, nv = robot.pin_model.nq, robot.pin_model.nv
        shapes = arena_shapes(nq, nv, qp.n)
        sizes = [math.prod(shape) for shape in shapes]
        self.L = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        self.arena = np.zeros(sum(sizes))
        for (name, _), shape, start, size in zip(ARENA, shapes, self.L, sizes, strict=True):
            setattr(self, name, self.arena[start : start + size].reshape(shape))
        p = self.p
        p[P_DT] = observer.dt
        p[P_ATT_TAU] = observer.attitude.tau
        p[P_RADIUS] = observer.kinematics.radius
        p[P_ACC_Q] = kf.accel_noise_density**2
        p[P_LEG_VAR] = kf.leg_velocity_noise**2
        p[P_TRANS_TIME] = kf.transition_time
        p[P_TRANS_SCALE] = kf.transition_noise_scale
        p[P_GATE] = -1.0 if kf.outlier_gate is None else kf.outlier_gate
        p[P_LEFT] = 1.0 if observer.quadrature == "left" else 0.0
        p[P_VMOM_TAU] = observer.momentum_velocity_tau
        p[P_GAIN] = float(mom.gain[0])
        p[P_FRICTION] = 1.0 if mom.friction_model else 0.0
        p[P_FRICTION_INTERVAL] = 1.0 if mom.friction_velocity == "interval" else 0.0
        p[P_INV_EPS] = mom._inv_eps
        p[P_CONTACT_TAU] = observer.contact_filter_tau
        p[P_F_ON] = observer.contact_force_on
        p[P_F_OFF] = observer.contact_force_off
        p[P_CONF_FORCE] = observer.confidence_force
        p[P_HOLD] = observer.limit_hold_time
        p[P_SPLIT_A] = observer._split_a
        p[P_FORCE_TAU] = observer.force_filter_tau
        p[P_F_FILTER_A] = observer._f_filter_a
        p[P_SLOW_TAU] = observer.force_slow_tau
        p[P_SLOW_A] = observer._slow_filter_a
        p[P_BAND] = observer.force_band
        p[P_REG] = qp.regularization
        p[P_UNTRUSTED_W] = UNTRUSTED_ROW_WEIGHT
        p[P_CRBA_FULL] = 1.0 if mom._crba_full else 0.0
        p[P_GRAVITY] = -float(GRAVITY_WORLD[2])
        p[P_N] = qp.n
        self.kf_p0 = kf.initial_velocity_std**2
        # Index vectors (joints in Pinocchio's q and v; dq's source in the sample buffer).
        self.I = np.ascontiguousarray(
            np.stack([observer._idx_q, observer._idx_v, observer._dq_pin_from_buf]),
            dtype=np.int64,
        )
        # Constants.
        self.q_low[:] = observer._q_low
        self.q_high[:] = observer._q_high
        self.coulomb[:] = mom._coulomb
        self.viscous[:] = mom._viscous
        self.imu[:] = kf.imu_position
        self.skew_c[:] = qp._skew_c
        # State that does not start at zero.
        self.since_td[:] = np.inf
        self.leg_std[:] = np.inf
        self.R[:] = np.eye(3)
        self.R_prev[:] = np.eye(3)
        self.R_int[:] = np.eye(3)
        self.reset()

    def restart(self) -> None:
        """As :meth:`ExternalForceObserver._restart`: the filters that integrate restart."""
        s = self.s
        for k in (
            S_ATT_HAS,
            S_MOM_INIT,
            S_VMOM_STARTED,
            S_SPLIT_STARTED,
            S_HAVE_PREV,
            S_TIME,
            S_STARTED,
        ):
            s[k] = 0.0
        self.r[:] = 0.0
        self.ext[:] = 0.0
        # the contact state unknown, the velocity filter as BaseVelocityKF.restart
        self.contacts[:] = 0.0
        self.confidence[:] = 0.0
        self.fzf[:] = 0.0
        s[S_KF_HAVE_ACC] = 0.0
        s[S_KF_HAVE_LEVER] = 0.0
        self.since_td[:] = np.inf
        self.was_stance[:] = 0.0
        self.leg_std[:] = np.inf

    def reset_kf(self) -> None:
        """As :meth:`BaseVelocityKF.reset` (zero velocity, the initial covariance)."""
        self.kf_x[:] = 0.0
        self.s[S_KF_P] = self.kf_p0
        self.since_td[:] = np.inf
        self.was_stance[:] = 0.0
        self.leg_std[:] = np.inf
        self.s[S_KF_HAVE_ACC] = 0.0
        self.s[S_KF_HAVE_LEVER] = 0.0

    def reset(self) -> None:
        """As :meth:`ExternalForceObserver.reset`."""
        self.restart()
        self.reset_kf()
        self.contacts[:] = 0.0
        self.confidence[:] = 0.0
        self.fw[:] = 0.0
        self.fzf[:] = 0.0
        self.split_x[:] = 0.0
        self.s[S_WAS_AT_LIMIT] = 0.0
        self.s[S_LIMIT_TIME] = 0.0

    # The three kernels, on this state's arena.
    def pre(self, buf: np.ndarray, h: float) -> None:
        """Attitude filter and configuration: fills :attr:`q`, :attr:`R`, :attr:`dq_pin`."""
        _pre(buf, h, self.arena, self.L, self.I)

    def mid(self, J6_0, J6_1, J6_2, J6_3, buf: np.ndarray, h: float) -> None:
        """Kinematics and velocity: fills :attr:`J`, :attr:`J_int`, :attr:`kf_x`, :attr:`v`."""
        _mid(J6_0, J6_1, J6_2, J6_3, buf, h, self.arena, self.L)

    def post(self, M, nle, buf, flags, has_flags: bool, h: float, nominal: bool):
        """Momentum step, contacts, split, output filter. Returns ``(solved, fmax)``."""
        return _post(M, nle, buf, flags, has_flags, h, nominal, self.arena, self.L, self.I)


# --------------------------------------------------------------------------------------
# Kernels (each mirrors the reference method named in its docstring)
# --------------------------------------------------------------------------------------


@_njit
def _v1(F, L, k, n0):
    """Field ``k`` of the arena ``F`` as a vector of ``n0``."""
    o = L[k]
    return F[o : o + n0]


@_njit
def _v2(F, L, k, n0, n1):
    """Field ``k`` of the arena ``F`` as an ``(n0, n1)`` matrix."""
    o = L[k]
    return F[o : o + n0 * n1].reshape((n0, n1))


@_njit
def _v3(F, L, k, n0, n1, n2):
    """Field ``k`` of the arena ``F`` as an ``(n0, n1, n2)`` array."""
    o = L[k]
    return F[o : o + n0 * n1 * n2].reshape((n0, n1, n2))


@_njit
def quat_mul_exp(w, x, y, z, rx, ry, rz):
    """``q * exp(r)`` for a unit quaternion ``q = (w, x, y, z)`` and a rotation vector
    ``r`` in its body frame [rad]; returns (w, x, y, z)."""
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    if angle > 1e-12:
        s = math.sin(0.5 * angle) / angle
        dw = math.cos(0.5 * angle)
    else:
        s, dw = 0.5, 1.0
    dx, dy, dz = rx * s, ry * s, rz * s
    return (
        w * dw - x * dx - y * dy - z * dz,
        w * dx + x * dw + y * dz - z * dy,
        w * dy - x * dz + y * dw + z * dx,
        w * dz + x * dy - y * dx + z * dw,
    )


@_njit
def attitude_update(w, x, y, z, mw, mx, my, mz, rx, ry, rz, alpha):
    """One step of :class:`AttitudeFilter` (the math of both engines).

    Rotate the estimate ``(w, x, y, z)`` by the rotation vector ``(rx, ry, rz)`` (the
    interval's mean gyro rate times its length, trunk frame), then move it a fraction
    ``alpha`` of the way to the measured ``(mw, mx, my, mz)`` along the error rotation.
    Returns the unit quaternion (w, x, y, z).
    """
    w, x, y, z = quat_mul_exp(w, x, y, z, rx, ry, rz)
    # Error rotation e = conj(q) * q_meas (trunk frame), as a rotation vector.
    ew = w * mw + x * mx + y * my + z * mz
    ex = w * mx - x * mw - y * mz + z * my
    ey = w * my + x * mz - y * mw - z * mx
    ez = w * mz - x * my + y * mx - z * mw
    if ew < 0.0:
        ew, ex, ey, ez = -ew, -ex, -ey, -ez
    sn = math.sqrt(ex * ex + ey * ey + ez * ez)
    scale = 2.0 * math.atan2(sn, ew) / sn if sn > 1e-12 else 2.0
    scale *= alpha
    w, x, y, z = quat_mul_exp(w, x, y, z, ex * scale, ey * scale, ez * scale)
    n = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    return w * n, x * n, y * n, z * n


@_njit
def lowpass_coefficient(h, tau):
    """``1 - exp(-h / tau)``: the exact step over ``h`` [s] of a first-order low-pass
    of time constant ``tau`` [s] (1: ``tau = 0`` passes the input through)."""
    return 1.0 if tau == 0.0 else 1.0 - math.exp(-h / tau)


@_njit
def output_filter(fw, x, n_out, a_fast, a_slow, band):
    """One step of the observer's output filter on ``fw`` (in place; both engines).

    ``fw[:n_out]`` follows ``x[:n_out]`` (the split's trunk force, and torque), world
    frame. With ``band > 0`` the force ``fw[0:3]`` is a two-speed filter of its
    error ``e = x - fw`` [N]: the part of ``e`` beyond a ball of radius ``band``
    around ``fw`` is followed with ``a_fast``, the rest with ``a_slow``::

        fw += a_slow e + (a_fast - a_slow) max(0, 1 - band / |e|) e

    so a step of ``F`` newtons comes within ``band`` at the fast rate, and changes
    smaller than ``band`` (the stance joints' dry friction turning over: 1-2 N of
    force at the gait's frequency) pass at the slow rate. The torque ``fw[3:6]``
    and, with ``band = 0``, the force follow ``a_fast`` (a first-order low-pass).
    ``a_fast``, ``a_slow``: ``1 - exp(-h / tau)`` of the two time constants.
    """
    start = 0
    if band > 0.0:
        e0 = x[0] - fw[0]
        e1 = x[1] - fw[1]
        e2 = x[2] - fw[2]
        norm = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        a = a_slow
        if norm > band:
            a += (a_fast - a_slow) * (1.0 - band / norm)
        fw[0] += a * e0
        fw[1] += a * e1
        fw[2] += a * e2
        start = 3
    for k in range(start, n_out):
        fw[k] += a_fast * (x[k] - fw[k])


@_njit
def _pre(buf, h, F, L, I):
    """:meth:`AttitudeFilter.step`, then ``q``, ``R`` and ``dq`` in Pinocchio's order."""
    s, p = _v1(F, L, K_S, N_STATE), _v1(F, L, K_P, N_PARAM)
    att_q, att_g = _v1(F, L, K_ATT_Q, 4), _v1(F, L, K_ATT_G, 3)
    q = _v1(F, L, K_Q, L[K_Q + 1] - L[K_Q])  # nq: q is not the arena's last field
    R, dq_pin = _v2(F, L, K_R, 3, 3), _v1(F, L, K_DQ_PIN, NJ)
    idx_q, dq_src = I[I_Q], I[I_DQ_SRC]
    mw, mx, my, mz = buf[B_QUAT], buf[B_QUAT + 1], buf[B_QUAT + 2], buf[B_QUAT + 3]
    gx, gy, gz = buf[B_GYRO], buf[B_GYRO + 1], buf[B_GYRO + 2]
    tau = p[P_ATT_TAU]
    if s[S_ATT_HAS] == 0.0 or tau == 0.0:
        w, x, y, z = mw, mx, my, mz
        s[S_ATT_HAS] = 1.0
    else:
        rx = 0.5 * (gx + att_g[0]) * h
        ry = 0.5 * (gy + att_g[1]) * h
        rz = 0.5 * (gz + att_g[2]) * h
        alpha = 1.0 - math.exp(-h / tau)
        w, x, y, z = attitude_update(
            att_q[0], att_q[1], att_q[2], att_q[3], mw, mx, my, mz, rx, ry, rz, alpha
        )
    att_q[0], att_q[1], att_q[2], att_q[3] = w, x, y, z
    att_g[0], att_g[1], att_g[2] = gx, gy, gz
    q[3], q[4], q[5], q[6] = x, y, z, w
    for i in range(NJ):
        q[idx_q[i]] = buf[B_Q + i]
        dq_pin[i] = buf[dq_src[i]]
    R[0, 0] = 1 - 2 * (y * y + z * z)
    R[0, 1] = 2 * (x * y - w * z)
    R[0, 2] = 2 * (x * z + w * y)
    R[1, 0] = 2 * (x * y + w * z)
    R[1, 1] = 1 - 2 * (x * x + z * z)
    R[1, 2] = 2 * (y * z - w * x)
    R[2, 0] = 2 * (x * z - w * y)
    R[2, 1] = 2 * (y * z + w * x)
    R[2, 2] = 1 - 2 * (x * x + y * y)


@_njit
def _contact_jacobian(J6, radius, J, i):
    """Row block ``i`` of :meth:`ContactKinematics.compute` from a frame's (6, nv) Jacobian."""
    nv = J.shape[2]
    for c in range(nv):
        J[i, 0, c] = J6[0, c] + (-radius) * J6[4, c]
        J[i, 1, c] = J6[1, c] + radius * J6[3, c]
        J[i, 2, c] = J6[2, c]


@_njit
def _mid(J6_0, J6_1, J6_2, J6_3, buf, h, F, L):
    """Contact Jacobians, :meth:`ExternalForceObserver._interval_geometry`,
    :meth:`BaseVelocityKF.predict` / ``leg_measurements`` / ``correct`` (closed form),
    :meth:`ExternalForceObserver._momentum_velocity` and the observer's ``v``."""
    nv = J6_0.shape[1]
    s, p = _v1(F, L, K_S, N_STATE), _v1(F, L, K_P, N_PARAM)
    R, dq_pin = _v2(F, L, K_R, 3, 3), _v1(F, L, K_DQ_PIN, NJ)
    J, J_prev = _v3(F, L, K_J, 4, 3, nv), _v3(F, L, K_J_PREV, 4, 3, nv)
    J_int = _v3(F, L, K_J_INT, 4, 3, nv)
    R_prev, R_int = _v2(F, L, K_R_PREV, 3, 3), _v2(F, L, K_R_INT, 3, 3)
    kf_x, acc_prev, lever = _v1(F, L, K_KF_X, 3), _v1(F, L, K_ACC_PREV, 3), _v1(F, L, K_LEVER, 3)
    since_td, was_stance = _v1(F, L, K_SINCE_TD, 4), _v1(F, L, K_WAS_STANCE, 4)
    leg_std, w, confidence = _v1(F, L, K_LEG_STD, 4), _v1(F, L, K_W, 4), _v1(F, L, K_CONFIDENCE, 4)
    imu, v_mom = _v1(F, L, K_IMU, 3), _v1(F, L, K_V_MOM, 3)
    v, last_inc = _v1(F, L, K_V, nv), _v1(F, L, K_LAST_INC, 3)
    radius = p[P_RADIUS]
    _contact_jacobian(J6_0, radius, J, 0)
    _contact_jacobian(J6_1, radius, J, 1)
    _contact_jacobian(J6_2, radius, J, 2)
    _contact_jacobian(J6_3, radius, J, 3)
    # --- the interval's geometry: the previous sample's (this one's after a restart)
    if s[S_HAVE_PREV] != 0.0:
        J_int[:] = J_prev
        R_int[:] = R_prev
    else:
        J_int[:] = J
        R_int[:] = R
        s[S_HAVE_PREV] = 1.0
    J_prev[:] = J
    R_prev[:] = R
    # --- velocity filter: predict with the accelerometer
    ax, ay, az = buf[B_ACC], buf[B_ACC + 1], buf[B_ACC + 2]
    a0 = R[0, 0] * ax + R[0, 1] * ay + R[0, 2] * az
    a1 = R[1, 0] * ax + R[1, 1] * ay + R[1, 2] * az
    a2 = R[2, 0] * ax + R[2, 1] * ay + R[2, 2] * az - p[P_GRAVITY]
    if s[S_KF_HAVE_ACC] != 0.0:
        if p[P_LEFT] != 0.0:
            m0, m1, m2 = acc_prev[0], acc_prev[1], acc_prev[2]
        else:
            m0 = (a0 + acc_prev[0]) * 0.5
            m1 = (a1 + acc_prev[1]) * 0.5
            m2 = (a2 + acc_prev[2]) * 0.5
    else:
        m0, m1, m2 = a0, a1, a2
        s[S_KF_HAVE_ACC] = 1.0
    acc_prev[0], acc_prev[1], acc_prev[2] = a0, a1, a2
    i0, i1, i2 = m0 * h, m1 * h, m2 * h
    wx, wy, wz = buf[B_GYRO], buf[B_GYRO + 1], buf[B_GYRO + 2]
    c0 = wy * imu[2] - wz * imu[1]
    c1 = wz * imu[0] - wx * imu[2]
    c2 = wx * imu[1] - wy * imu[0]
    l0 = R[0, 0] * c0 + R[0, 1] * c1 + R[0, 2] * c2
    l1 = R[1, 0] * c0 + R[1, 1] * c1 + R[1, 2] * c2
    l2 = R[2, 0] * c0 + R[2, 1] * c1 + R[2, 2] * c2
    if s[S_KF_HAVE_LEVER] != 0.0:
        i0 = i0 - l0 + lever[0]
        i1 = i1 - l1 + lever[1]
        i2 = i2 - l2 + lever[2]
    lever[0], lever[1], lever[2] = l0, l1, l2
    s[S_KF_HAVE_LEVER] = 1.0
    last_inc[0], last_inc[1], last_inc[2] = i0, i1, i2
    kf_x[0] += i0
    kf_x[1] += i1
    kf_x[2] += i2
    s[S_KF_P] += p[P_ACC_Q] * h
    for i in range(4):
        since_td[i] += h
    # --- per-leg velocity measurements: -J_c[:, 3:] (gyro, dq)
    nv = J.shape[2]
    legs = np.empty((4, 3))
    for i in range(4):
        for ax_ in range(3):
            acc = 0.0
            for cc in range(3):
                acc += J[i, ax_, 3 + cc] * buf[B_GYRO + cc]
            for cc in range(nv - 6):
                acc += J[i, ax_, 6 + cc] * dq_pin[cc]
            legs[i, ax_] = -acc
    # --- correct with the stance legs (confidence of the previous sample's contacts)
    sigma2 = p[P_LEG_VAR]
    wsum = 0.0
    for i in range(4):
        c = min(confidence[i], 1.0)
        if c > 0.0:
            if was_stance[i] == 0.0:
                since_td[i] = 0.0
                was_stance[i] = 1.0
            var = sigma2 / c
            if since_td[i] < p[P_TRANS_TIME]:
                var *= p[P_TRANS_SCALE]
            w[i] = 1.0 / var
            wsum += w[i]
            leg_std[i] = math.sqrt(var)
        else:
            was_stance[i] = 0.0
            w[i] = 0.0
            leg_std[i] = np.inf
    if wsum != 0.0:
        gate = p[P_GATE]
        pk = s[S_KF_P]
        if gate > 0.0:
            bound = gate * gate * 3.0
            n_out = 0
            n_in = 0
            out = np.zeros(4, dtype=np.bool_)
            for i in range(4):
                if w[i] > 0.0:
                    n_in += 1
                    d2 = (
                        (legs[i, 0] - kf_x[0]) ** 2
                        + (legs[i, 1] - kf_x[1]) ** 2
                        + (legs[i, 2] - kf_x[2]) ** 2
                    )
                    if d2 > bound * (pk + 1.0 / w[i]):
                        out[i] = True
                        n_out += 1
            if n_out > 0 and n_out < n_in:
                for i in range(4):
                    if out[i]:
                        w[i] = 0.0
                        leg_std[i] = np.inf
                wsum = w[0] + w[1] + w[2] + w[3]
        r_var = 1.0 / wsum
        k = pk / (pk + r_var)
        for j in range(3):
            z = w[0] * legs[0, j] + w[1] * legs[1, j] + w[2] * legs[2, j] + w[3] * legs[3, j]
            z /= wsum
            kf_x[j] += (z - kf_x[j]) * k
        s[S_KF_P] = (1.0 - k) * pk
    # --- the momentum observer's trunk velocity
    tau = p[P_VMOM_TAU]
    if tau == 0.0:
        v_mom[:] = kf_x
    elif s[S_VMOM_STARTED] == 0.0:
        v_mom[:] = kf_x
        s[S_VMOM_STARTED] = 1.0
    else:
        tau = min(tau, max(s[S_TIME], h))
        a = 1.0 - math.exp(-h / tau)
        for j in range(3):
            v_mom[j] += last_inc[j]
            v_mom[j] += a * (kf_x[j] - v_mom[j])
    for j in range(3):
        v[j] = R[0, j] * v_mom[0] + R[1, j] * v_mom[1] + R[2, j] * v_mom[2]
        v[3 + j] = buf[B_GYRO + j]
    for cc in range(nv - 6):
        v[6 + cc] = dq_pin[cc]


@_njit
def _cholesky_solve(H, g):
    """Solve ``H x = g`` for a symmetric positive-definite ``H`` (in place: ``H`` holds
    its Cholesky factor afterwards). Returns ``(x, ok)``; ``ok`` False when ``H`` is
    not positive definite (LAPACK's ``dposv`` ``info > 0``)."""
    n = H.shape[0]
    x = g.copy()
    for j in range(n):
        d = H[j, j]
        for k in range(j):
            d -= H[j, k] * H[j, k]
        if not d > 0.0:
            return x, False
        d = math.sqrt(d)
        H[j, j] = d
        for i in range(j + 1, n):
            acc = H[i, j]
            for k in range(j):
                acc -= H[i, k] * H[j, k]
            H[i, j] = acc / d
    for i in range(n):
        acc = x[i]
        for k in range(i):
            acc -= H[i, k] * x[k]
        x[i] = acc / H[i, i]
    for i in range(n - 1, -1, -1):
        acc = x[i]
        for k in range(i + 1, n):
            acc -= H[k, i] * x[k]
        x[i] = acc / H[i, i]
    return x, True


@_njit
def _post(M, nle, buf, flags, has_flags, h, nominal, F, L, I):
    """:meth:`MomentumObserver.step`, the limit check, the contact state
    (:meth:`ExternalForceObserver._contact_forces` and the hysteresis),
    :meth:`ExternalForceObserver._interval_split` with
    :meth:`ContactWrenchQP.solve_least_squares`, and the output low-pass of the trunk
    force ``fw[0:3]`` (and torque ``fw[3:6]`` when the split has the 18 unknowns of
    ``trunk_wrench="wrench"``; :func:`output_filter`). Returns ``(solved, max |force_world|)``."""
    nv = M.shape[0]
    s, p = _v1(F, L, K_S, N_STATE), _v1(F, L, K_P, N_PARAM)
    n = int(p[P_N])
    v, v_prev, b_prev = _v1(F, L, K_V, nv), _v1(F, L, K_V_PREV, nv), _v1(F, L, K_B_PREV, nv)
    M_prev, qj_prev = _v2(F, L, K_M_PREV, nv, nv), _v1(F, L, K_QJ_PREV, NJ)
    ext, r = _v1(F, L, K_EXT, nv), _v1(F, L, K_RESIDUAL, nv)
    idx_v = I[I_V]
    coulomb, viscous = _v1(F, L, K_COULOMB, NJ), _v1(F, L, K_VISCOUS, NJ)
    q_low, q_high = _v1(F, L, K_Q_LOW, NJ), _v1(F, L, K_Q_HIGH, NJ)
    J_int, R_int = _v3(F, L, K_J_INT, 4, 3, nv), _v2(F, L, K_R_INT, 3, 3)
    contacts, confidence = _v1(F, L, K_CONTACTS, 4), _v1(F, L, K_CONFIDENCE, 4)
    fzf, split_x, fw = _v1(F, L, K_FZF, 4), _v1(F, L, K_SPLIT_X, n), _v1(F, L, K_FW, 6)
    skew_c = _v2(F, L, K_SKEW_C, 3, 3)
    A, H, g = _v2(F, L, K_WORK, nv, n), _v2(F, L, K_H, n, n), _v1(F, L, K_G, n)
    # --- momentum observer
    if p[P_CRBA_FULL] == 0.0:
        for i in range(nv):
            for j in range(i):
                M[i, j] = M[j, i]
    b = np.empty(nv)
    for i in range(nv):
        b[i] = nle[i]
    interval_friction = p[P_FRICTION] != 0.0 and p[P_FRICTION_INTERVAL] != 0.0
    for j in range(NJ):
        tj = buf[B_TAU + j]
        if p[P_FRICTION] != 0.0 and not interval_friction:
            dq = v[idx_v[j]]
            tj = tj - (math.tanh(dq * p[P_INV_EPS]) * coulomb[j] + dq * viscous[j])
        b[idx_v[j]] -= tj
    has_interval = s[S_MOM_INIT] != 0.0
    if has_interval:
        dv = np.empty(nv)
        for i in range(nv):
            dv[i] = v[i] - v_prev[i]
        left = p[P_LEFT] != 0.0
        for i in range(nv):
            acc = 0.0
            if left:
                for j in range(nv):
                    acc += M_prev[i, j] * dv[j]
                ext[i] = acc * (1.0 / h) + b_prev[i]
            else:
                for j in range(nv):
                    acc += (M[i, j] + M_prev[i, j]) * dv[j]
                ext[i] = acc * (0.5 / h) + 0.5 * b[i] + 0.5 * b_prev[i]
        if interval_friction:
            # the interval's friction, at its mean velocity (MomentumObserver.step)
            for j in range(NJ):
                dq = (buf[B_Q + j] - qj_prev[j]) / h
                ext[idx_v[j]] += math.tanh(dq * p[P_INV_EPS]) * coulomb[j] + dq * viscous[j]
        a = p[P_SPLIT_A] if nominal else math.exp(-p[P_GAIN] * h)
        for i in range(nv):
            r[i] = ext[i] + a * (r[i] - ext[i])
    else:
        s[S_MOM_INIT] = 1.0
    M_prev[:] = M
    v_prev[:] = v
    b_prev[:] = b
    for j in range(NJ):
        qj_prev[j] = buf[B_Q + j]
    # --- joints at a position limit
    at_limit = np.zeros(NJ, dtype=np.bool_)
    leg_at_limit = np.zeros(4, dtype=np.bool_)
    any_limit = False
    for j in range(NJ):
        if buf[B_Q + j] > q_high[j] or buf[B_Q + j] < q_low[j]:
            at_limit[j] = True
            leg_at_limit[j // 3] = True
            any_limit = True
    # --- contact state
    if has_flags:
        for i in range(4):
            c = flags[i] != 0.0
            contacts[i] = 1.0 if c else 0.0
            confidence[i] = 1.0 if c else 0.0
    else:
        if has_interval:
            a = lowpass_coefficient(h, p[P_CONTACT_TAU])
            for i in range(4):
                # M_i = J_leg,i^T (3 x 3), f_z by Cramer's rule from M_i f = ext_leg,i.
                c0, c1, c2 = idx_v[3 * i], idx_v[3 * i + 1], idx_v[3 * i + 2]
                m00, m01, m02 = J_int[i, 0, c0], J_int[i, 1, c0], J_int[i, 2, c0]
                m10, m11, m12 = J_int[i, 0, c1], J_int[i, 1, c1], J_int[i, 2, c1]
                m20, m21, m22 = J_int[i, 0, c2], J_int[i, 1, c2], J_int[i, 2, c2]
                r0, r1, r2 = ext[c0], ext[c1], ext[c2]
                det = (
                    m00 * (m11 * m22 - m12 * m21)
                    - m01 * (m10 * m22 - m12 * m20)
                    + m02 * (m10 * m21 - m11 * m20)
                )
                num = (
                    m00 * (m11 * r2 - r1 * m21)
                    - m01 * (m10 * r2 - r1 * m20)
                    + r0 * (m10 * m21 - m11 * m20)
                )
                raw = num / det if det != 0.0 and math.isfinite(det) else 0.0
                fzf[i] += a * (raw - fzf[i])
        f_on, f_off = p[P_F_ON], p[P_F_OFF]
        span = p[P_CONF_FORCE] - f_off
        for i in range(4):
            if leg_at_limit[i]:
                contacts[i] = 1.0
                confidence[i] = 0.0
                continue
            f = fzf[i]
            c = f > f_off if contacts[i] != 0.0 else f > f_on
            contacts[i] = 1.0 if c else 0.0
            confidence[i] = min((f - f_off) / span, 1.0) if c else 0.0
    # --- the interval split
    solved = True
    touched = any_limit or s[S_WAS_AT_LIMIT] != 0.0
    s[S_WAS_AT_LIMIT] = 1.0 if any_limit else 0.0
    s[S_LIMIT_TIME] = s[S_LIMIT_TIME] + h if any_limit else 0.0
    hold = not has_interval or (touched and (s[S_LIMIT_TIME] <= p[P_HOLD] or not any_limit))
    if not hold:
        n = split_x.shape[0]
        # A = [J_1^T .. J_4^T, J_trunk^T]; J_trunk^T: R^T on the force rows, [c]x R^T
        # on the torque rows, zero on the joint rows.
        for col in range(nv):
            for i in range(4):
                for k in range(3):
                    A[col, 3 * i + k] = J_int[i, k, col]
            for k in range(NF, n):
                A[col, k] = 0.0
        for a_ in range(3):
            for k in range(3):
                A[a_, NF + k] = R_int[k, a_]
                A[3 + a_, NF + k] = (
                    skew_c[a_, 0] * R_int[k, 0]
                    + skew_c[a_, 1] * R_int[k, 1]
                    + skew_c[a_, 2] * R_int[k, 2]
                )
                if n == NF + 6 and not touched:  # a torque: generalized force [0; R^T tau; 0]
                    A[3 + a_, NF + 3 + k] = R_int[k, a_]  # (left out with untrusted rows)
        wrow = np.ones(nv)
        if touched:  # held past limit_hold_time: the limit rows are not trusted
            for j in range(NJ):
                if at_limit[j]:
                    wrow[idx_v[j]] = p[P_UNTRUSTED_W]
        for i in range(n):
            acc = 0.0
            for row in range(nv):
                acc += A[row, i] * wrow[row] * ext[row]
            g[i] = acc
            for j in range(i + 1):
                acc = 0.0
                for row in range(nv):
                    acc += A[row, i] * wrow[row] * A[row, j]
                H[i, j] = acc
                H[j, i] = acc
            H[i, i] += p[P_REG]
        # Swing feet (contact flags) are fixed at zero.
        if has_flags:
            for i in range(4):
                if flags[i] == 0.0:
                    for k in range(3):
                        jj = 3 * i + k
                        for m in range(n):
                            H[jj, m] = 0.0
                            H[m, jj] = 0.0
                        H[jj, jj] = 1.0
                        g[jj] = 0.0
        sol, ok = _cholesky_solve(H, g)
        if not ok:
            solved = False
        elif s[S_SPLIT_STARTED] == 0.0:
            split_x[:] = sol
            s[S_SPLIT_STARTED] = 1.0
        else:
            a = p[P_SPLIT_A] if nominal else math.exp(-p[P_GAIN] * h)
            for i in range(n):
                split_x[i] = sol[i] + a * (split_x[i] - sol[i])
    # --- output low-pass
    s[S_TIME] += h
    n_out = split_x.shape[0] - NF
    if s[S_STARTED] != 0.0:
        if nominal:
            a = p[P_F_FILTER_A]
            a_slow = p[P_SLOW_A]
        else:
            a = lowpass_coefficient(h, p[P_FORCE_TAU])
            a_slow = lowpass_coefficient(h, p[P_SLOW_TAU])
        output_filter(fw, split_x[NF:], n_out, a, a_slow, p[P_BAND])
    else:
        for k in range(n_out):
            fw[k] = split_x[NF + k]
        s[S_STARTED] = 1.0 if (s[S_MOM_INIT] != 0.0 and s[S_TIME] > 1.5 * p[P_DT]) else 0.0
    fmax = 0.0
    for k in range(3):
        av = abs(fw[k])
        if math.isnan(av):
            return solved, av
        fmax = max(fmax, av)
    return solved, fmax
