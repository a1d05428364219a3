"""Calibration: the joints' damping, friction and armature and the trunk's mass and
centre of mass from a short log.

A log of a robot stepping or walking with nobody pushing it (10-30 s of 200 Hz
:class:`~hybrid_hac.estimation.ProprioSample`s, e.g. :attr:`hybrid_hac.sim.driver.
MujocoDriver.log`) holds, in every leg's swing phase, the joint torques the leg needs
to move itself. There no ground force acts on the leg, so for each joint ``j``

    tau_j - ID_j(q, v, a) = d_j dq_j + c_j tanh(dq_j / eps) + a_j ddq_j

where ``ID`` is the rigid-body inverse dynamics of the URDF's model (Pinocchio's RNEA,
without joint damping, friction or armature), ``q, v, a`` the configuration,
velocity and acceleration (the trunk's rate from the gyro, its acceleration from the
accelerometer and the gyro's change, the joints' from the log), and ``d_j, c_j, a_j``
the joint's viscous damping [N m s/rad], Coulomb friction [N m] and armature [kg m^2].
The three are found per joint as a bounded linear least-squares problem (ProxSuite,
box constraints: each one >= 0 and below a physical bound), on the samples in which
the joint's foot is in the air (its height above the lowest foot > ``swing_height``)
and the joint turns at ``min_speed`` or faster (below it dry friction is still building
up to the Coulomb torque, and the model's sharp sign would take the difference as
damping).

Conventions: ``tau`` is what the motors deliver over the interval after a sample
(:mod:`hybrid_hac.sim.sensors`), ``a`` the velocity change over it divided by its
length, and the damping and friction act at the interval's mean velocity
``(q_{k+1} - q_k) / h`` (exact for the viscous impulse of any motion; MuJoCo's
implicit step applies the damping at the end velocity, which is the same number), as
in the observer with ``friction_velocity="interval"``
(:class:`~hybrid_hac.estimation.MomentumObserver`). The trunk's linear velocity is not measured:
it is taken as zero in ``ID``, which leaves out its Coriolis coupling with the trunk's
rate (a few tenths of a N m on a walking Go1).

The trunk (second fit, every sample, the joints as identified): each leg's three joint
rows give its ground force ``f_i`` (world frame [N], at the foot's contact point),

    J_leg,i^T f_i = ID_leg,i(q, v, a) + d dq + c tanh(dq / eps) + a ddq - tau_leg,i

(zero for a foot in the air, to the log's noise), and the six trunk rows of the same
dynamics are linear in the trunk's inertial parameters:

    Y_trunk(q, v, a) dpi = sum_i J_i,trunk^T f_i - ID_trunk(q, v, a)

with ``Y_trunk`` (6, 4) the trunk's columns of Pinocchio's joint-torque regressor
(``computeJointTorqueRegressor``: mass and first moment ``m c`` in the trunk frame)
and ``dpi = (dm, d(m c))`` [kg, kg m] what the plant's trunk adds to the URDF's: its
own mass and centre-of-mass error and any payload, as one equivalent trunk
(:attr:`RobotParams.trunk_mass_offset`, :attr:`RobotParams.trunk_com_offset`). The
rotational inertia is the URDF's. ``dpi`` is found by bounded least squares
(ProxSuite) over the whole log; its standard errors (from the fit's residual) decide
which parameters the log identified. A log whose trunk rows keep a mean horizontal
force above ``max_external_force`` over any second after the fit holds an external
force (someone held or pulled the robot): it is refused.

Not identified here (reported in :attr:`Calibration.unidentified`): the trunk's
rotational inertia, the IMU position, the feet and the motor strength.

The observer's settings (:attr:`Calibration.observer`, applied by
``HybridController.from_pretrained(calibration=...)``): the friction model at the
interval's velocity (``friction_velocity="interval"``, the rule the parameters were
identified under) and the radius of its two-speed output filter (``force_band``) from
the log itself. The observer with the identified parameters runs over the log (no
external force acts there: every newton it reads is the plant's wobble, chiefly the
stance joints' dry friction turning over at the gait's frequency, which no friction
model removes); the band is the :data:`WOBBLE_QUANTILE` percentile of the 3-D
distance of its trunk force from the force's :data:`WOBBLE_WINDOW` moving mean. On the
plant-mismatch benchmark's plants (15 s walking logs of ``go1_low``) it came to
1.9-2.2 N on the URDF's joints, damped ones, a payload or a lighter trunk, 3.7 N on a
plant with every difference at once, and 5.1 N on one with 0.5 N m of dry friction
per joint.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin
import proxsuite

from hybrid_hac.errors import InputError
from hybrid_hac.estimation.types import ProprioSample
from hybrid_hac.robot import RobotModel, quat_to_rotmat_wxyz, quat_wxyz_to_xyzw
from hybrid_hac.robot_params import COULOMB_EPS, RobotParams

__all__ = ["BOUNDS", "Calibration", "calibrate", "load_log", "save_log"]

_LOG_FIELDS = ("joint_pos", "joint_vel", "joint_torque", "gyro", "accel", "quat_wxyz")

GRAVITY = 9.81
BOUNDS = {"joint_damping": 10.0, "joint_friction": 5.0, "armature": 0.1}
"""Upper bounds of the identified joint parameters (physical sizes for a Go1-class joint)."""
TRUNK_MASS_RANGE = (-0.5, 1.0)
"""Bounds of the trunk's mass offset as fractions of the URDF trunk's mass."""
TRUNK_COM_RANGE = 0.15
"""Bound of the equivalent trunk's centre-of-mass shift along each axis [m]."""
IMU_RANGE = 0.1
"""Bound of the IMU's offset from the URDF's position along each axis [m]."""
TRUNK_STD = {"mass": 0.05, "first_moment": 0.01, "imu": 0.005}
"""Largest standard error [kg], [kg m], [m] at which a parameter counts as identified."""
_FELL_TILT = math.cos(math.radians(60.0))
WOBBLE_WINDOW = 1.0
"""[s] window of the moving mean about which the observer's force wobble is measured."""
WOBBLE_QUANTILE = 95.0
"""Percentile of the wobble taken as the observer's ``force_band`` [%]."""
WOBBLE_SKIP = 2.0
"""[s] at the log's start left out of the wobble (the observer settling)."""
INTERVAL_RULE = {"friction_velocity": "interval"}
"""The observer setting every calibration's joint parameters hold under."""


@dataclass(frozen=True)
class Calibration:
    """What :func:`calibrate` found.

    Attributes:
        params: the identified :class:`~hybrid_hac.robot_params.RobotParams` (the
            joints' damping, friction and armature; a joint the log could not
            identify keeps the URDF's damping and friction and no armature).
        residual_rms_before: (12,) RMS of ``tau - ID`` over the samples of each
            joint's fit (swing, at ``min_speed`` or faster) with the URDF's joints
            [N m].
        residual_rms_after: (12,) the same with the identified parameters [N m].
        swing_samples: (12,) swing samples each joint's fit used.
        unidentified: the parameters the log could not identify, with the reason.
        duration: [s] of log used.
        trunk_residual_rms_before: (6,) RMS of the trunk rows' residual (force [N],
            torque [N m], trunk frame) with the URDF's trunk and the identified joints.
        trunk_residual_rms_after: (6,) the same with the identified trunk.
        trunk_std: (4,) standard errors of the trunk's ``(dm, d(m c))`` [kg, kg m].
        observer: :class:`~hybrid_hac.estimation.ObserverConfig` fields the parameters
            are meant to run with (``friction_velocity``, and ``force_band`` [N] when
            the log was long enough to measure the wobble; see the module docstring).
        force_wobble_rms: [N] RMS of the calibrated observer's 3-D force deviation
            from its moving mean over the log (``None``: not measured).
        force_wobble_p95: [N] its :data:`WOBBLE_QUANTILE` percentile (``None``: not
            measured).
    """

    params: RobotParams
    residual_rms_before: tuple[float, ...]
    residual_rms_after: tuple[float, ...]
    swing_samples: tuple[int, ...]
    unidentified: tuple[str, ...]
    duration: float
    trunk_residual_rms_before: tuple[float, ...] = ()
    trunk_residual_rms_after: tuple[float, ...] = ()
    trunk_std: tuple[float, ...] = ()
    observer: dict = field(default_factory=lambda: dict(INTERVAL_RULE))
    force_wobble_rms: float | None = None
    force_wobble_p95: float | None = None

    def to_dict(self) -> dict:
        return {
            "params": self.params.to_dict(),
            "residual_rms_before": list(self.residual_rms_before),
            "residual_rms_after": list(self.residual_rms_after),
            "swing_samples": list(self.swing_samples),
            "unidentified": list(self.unidentified),
            "duration": self.duration,
            "trunk_residual_rms_before": list(self.trunk_residual_rms_before),
            "trunk_residual_rms_after": list(self.trunk_residual_rms_after),
            "trunk_std": list(self.trunk_std),
            "observer": dict(self.observer),
            "force_wobble_rms": self.force_wobble_rms,
            "force_wobble_p95": self.force_wobble_p95,
        }

    def save(self, path: str | Path) -> Path:
        """Write it as JSON (written to a temporary file, then renamed into place)."""
        path = Path(path)
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=2))
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: str | Path) -> Calibration:
        d = json.loads(Path(path).read_text())
        return cls(
            params=RobotParams.from_dict(d["params"]),
            residual_rms_before=tuple(d["residual_rms_before"]),
            residual_rms_after=tuple(d["residual_rms_after"]),
            swing_samples=tuple(d["swing_samples"]),
            unidentified=tuple(d["unidentified"]),
            duration=float(d["duration"]),
            trunk_residual_rms_before=tuple(d.get("trunk_residual_rms_before", ())),
            trunk_residual_rms_after=tuple(d.get("trunk_residual_rms_after", ())),
            trunk_std=tuple(d.get("trunk_std", ())),
            # files without it were identified under the same rule (no band measured)
            observer=dict(d.get("observer", INTERVAL_RULE)),
            force_wobble_rms=d.get("force_wobble_rms"),
            force_wobble_p95=d.get("force_wobble_p95"),
        )


def save_log(samples: Sequence[ProprioSample], path: str | Path) -> Path:
    """Write samples as a compressed ``.npz`` of ``[T, ...]`` arrays (the sample
    fields, ``timestamp`` [T]); :func:`load_log` reads it back."""
    path = Path(path)
    arrays = {f: np.stack([np.asarray(getattr(s, f)) for s in samples]) for f in _LOG_FIELDS}
    ts = [math.nan if s.timestamp is None else s.timestamp for s in samples]
    np.savez_compressed(path, timestamp=np.array(ts, dtype=np.float64), **arrays)
    return path


def load_log(path: str | Path) -> list[ProprioSample]:
    """The samples of a :func:`save_log` file.

    Raises:
        InputError: not such a file (a missing field is named).
    """
    try:
        data = np.load(Path(path))
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: not a sample log (.npz of save_log): {exc}") from exc
    missing = [f for f in (*_LOG_FIELDS, "timestamp") if f not in data.files]
    if missing:
        raise InputError(f"{path}: a sample log needs the arrays {missing}")
    ts = data["timestamp"]
    return [
        ProprioSample(
            **{f: data[f][k] for f in _LOG_FIELDS},
            timestamp=None if math.isnan(ts[k]) else float(ts[k]),
        )
        for k in range(len(ts))
    ]


def _check_log(
    samples: Sequence[ProprioSample], min_duration: float
) -> tuple[np.ndarray, np.ndarray]:
    """Refuse a log that cannot calibrate; its times ``[N]`` [s] and trunk rotations
    ``[N, 3, 3]`` (world <- trunk)."""
    if len(samples) < 3:
        raise InputError(f"calibrate: the log has {len(samples)} samples; expected thousands")
    for k, s in enumerate(samples):
        bad = s.problems()
        if bad:
            raise InputError(f"calibrate: sample {k} is not usable: {'; '.join(bad)}")
        if s.timestamp is None:
            raise InputError(f"calibrate: sample {k} has no timestamp (the log needs its times)")
    t = np.array([s.timestamp for s in samples], dtype=np.float64)
    dt = np.diff(t)
    if not (dt > 0).all():
        k = int(np.argmin(dt > 0))
        raise InputError(f"calibrate: time does not advance at sample {k + 1} ({t[k + 1]} s)")
    if t[-1] - t[0] < min_duration:
        raise InputError(
            f"calibrate: the log covers {t[-1] - t[0]:.2f} s; expected at least "
            f"{min_duration:g} s of a robot stepping or walking"
        )
    Rs = quat_to_rotmat_wxyz(np.stack([np.asarray(s.quat_wxyz, float) for s in samples]))
    ups = Rs[:, 2, 2]  # trunk z against world z
    fell = np.flatnonzero(ups < _FELL_TILT)
    if len(fell):
        k, up = int(fell[0]), float(ups[fell[0]])
        raise InputError(
            f"calibrate: the robot is tilted {math.degrees(math.acos(max(-1.0, up))):.0f} "
            f"deg at sample {k} (t = {t[k]:.2f} s): it fell; record a log without a fall"
        )
    return t, Rs


def _box_least_squares(
    A: np.ndarray, b: np.ndarray, upper: np.ndarray, lower: np.ndarray | None = None
) -> np.ndarray:
    """argmin |A x - b|^2 subject to lower <= x <= upper (default lower 0; ProxSuite,
    dense)."""
    n = A.shape[1]
    lower = np.zeros(n) if lower is None else lower
    qp = proxsuite.proxqp.dense.QP(n, 0, n)
    qp.settings.eps_abs = 1e-10
    H = A.T @ A
    g = -A.T @ b
    qp.init(H, g, None, None, np.eye(n), lower, upper)
    qp.solve()
    return np.clip(qp.results.x, lower, upper)


def calibrate(
    samples: Sequence[ProprioSample],
    robot: RobotModel,
    min_duration: float = 10.0,
    swing_height: float = 0.02,
    friction_eps: float = COULOMB_EPS,
    min_swing_samples: int = 100,
    max_external_force: float = 8.0,
    min_speed: float = 1.0,
) -> Calibration:
    """Identify each joint's damping, Coulomb friction and armature, and the trunk's
    mass and centre of mass, from a log.

    Args:
        samples: the log, oldest first, at a fixed rate (200 Hz), of a robot stepping
            or walking on flat ground with no external force.
        robot: the model the parameters complete (its URDF's joints are replaced).
        min_duration: shortest log accepted [s].
        swing_height: a foot this much above the lowest one is in the air [m].
        friction_eps: velocity scale of the Coulomb term's smooth sign [rad/s] (the
            observer's, :data:`~hybrid_hac.robot_params.COULOMB_EPS`, so that the
            friction found is the one it subtracts).
        min_swing_samples: a joint with fewer swing samples is not identified.
        max_external_force: a mean horizontal force on the trunk above this over any
            second of the log, after the fit, is an external force [N].
        min_speed: a joint's swing samples slower than this are left out of its fit
            [rad/s]. Below it dry friction is not yet the Coulomb torque (MuJoCo's
            friction loss is a soft constraint that builds up over 0.05-3 rad/s; a
            real joint has its Stribeck region), and the sharp sign of the model
            would take the difference as damping. On the plant-mismatch benchmark's
            six plants (15 s logs of ``go1_low``) the friction found on every joint
            was 30-92 % of the true value with all swing samples and 50-110 % with
            1 rad/s, and the damped plants' largest damping error 4.7 and 9.0 %
            against 0.1 and 3.4 %.

    Returns:
        the :class:`Calibration`.

    Raises:
        InputError: a log too short, with a bad sample (NaN, a missing timestamp), with
            time going back, of a robot that fell (the message names the sample), or
            with an external force on the robot (the message names when); nothing is
            identified then.
    """
    if isinstance(min_speed, bool) or not isinstance(min_speed, int | float) or not min_speed >= 0:
        raise InputError(f"min_speed: expected a speed >= 0 [rad/s], got {min_speed!r}")
    t, Rs_all = _check_log(samples, min_duration)
    pm = robot.pin_model.copy()
    pm.armature = np.zeros(pm.nv)  # the URDF's rigid bodies alone
    pd = pm.createData()
    n = len(samples) - 1
    idx_v = robot.pin_joint_v_index
    feet = [pm.getFrameId(f) for f in robot.foot_names]
    r_imu = robot.imu_position
    lhs = np.zeros((n, 12))  # tau - ID, canonical order
    dq_end = np.zeros((n, 12))
    ddq = np.zeros((n, 12))
    swing = np.zeros((n, 4), dtype=bool)
    id_trunk = np.zeros((n, 6))  # ID's trunk rows (Pinocchio's local frame)
    y_trunk = np.zeros((n, 6, 4))  # the trunk's (m, m c) columns of the regressor
    g_imu = np.zeros((n, pm.nv, 3))  # d ID / d r_imu (through the trunk's acceleration)
    jac = np.zeros((n, 4, 3, pm.nv))  # contact-point Jacobians, world-aligned
    radius_m = robot.foot_radius
    lwa = pin.LOCAL_WORLD_ALIGNED
    # The trunk origin's classical acceleration from the IMU (trunk frame), vectorized.
    gyro = np.stack([np.asarray(x.gyro) for x in samples])
    accel = np.stack([np.asarray(x.accel) for x in samples])
    Rs = Rs_all[:-1]
    w0s = gyro[:-1]
    alphas = (gyro[1:] - gyro[:-1]) / np.diff(t)[:, None]
    a_imu = accel[:-1] - GRAVITY * Rs[:, 2, :]  # minus R^T (0, 0, g)
    a_origins = a_imu - np.cross(alphas, r_imu) - np.cross(w0s, np.cross(w0s, r_imu[None, :]))
    for k in range(n):
        s0, s1 = samples[k], samples[k + 1]
        h = t[k + 1] - t[k]
        w0, alpha, a_origin = w0s[k], alphas[k], a_origins[k]
        q = np.zeros(pm.nq)
        q[3:7] = quat_wxyz_to_xyzw(np.asarray(s0.quat_wxyz))
        q[robot.pin_joint_q_index] = s0.joint_pos
        v = np.zeros(pm.nv)
        v[3:6] = w0
        v[idx_v] = s0.joint_vel
        a = np.zeros(pm.nv)
        a[0:3] = a_origin  # spatial = classical with the trunk's linear velocity zero
        a[3:6] = alpha
        ddq[k] = (np.asarray(s1.joint_vel) - np.asarray(s0.joint_vel)) / h
        a[idx_v] = ddq[k]
        tau_id = pin.rnea(pm, pd, q, v, a)
        lhs[k] = np.asarray(s0.joint_torque) - tau_id[idx_v]
        id_trunk[k] = tau_id[0:6]
        # a_origin = a_imu - ([alpha]x + [w]x^2) r: ID changes by -M[:, 0:3] K dr
        M = pin.crba(pm, pd, q)
        M = np.triu(M) + np.triu(M, 1).T
        K = _skew(alpha) + _skew(w0) @ _skew(w0)
        g_imu[k] = M[:, 0:3] @ K
        y_trunk[k] = pin.computeJointTorqueRegressor(pm, pd, q, v, a)[0:6, 0:4]
        # the interval's mean joint velocity, as the observer's friction model takes it
        dq_end[k] = (np.asarray(s1.joint_pos) - np.asarray(s0.joint_pos)) / h
        pin.computeJointJacobians(pm, pd, q)
        pin.updateFramePlacements(pm, pd)
        z = np.array([pd.oMf[f].translation[2] for f in feet])
        swing[k] = z - z.min() > swing_height
        for i, f in enumerate(feet):
            J6 = pin.getFrameJacobian(pm, pd, f, lwa)
            # the contact point, foot_radius below the foot frame: v_p = v_f + w x (-r z)
            jk = jac[k, i]
            jk[:] = J6[0:3]
            jk[0] -= radius_m * J6[4]
            jk[1] += radius_m * J6[3]
    urdf_d, urdf_c = robot.joint_damping, robot.joint_friction
    damping, friction, armature = urdf_d.copy(), urdf_c.copy(), np.zeros(robot.num_joints)
    before, after, used, unidentified = [], [], [], []
    upper = np.array([BOUNDS["joint_damping"], BOUNDS["joint_friction"], BOUNDS["armature"]])
    for j in range(robot.num_joints):
        rows = swing[:, j // 3] & (np.abs(dq_end[:, j]) >= min_speed)
        used.append(int(rows.sum()))
        A = np.stack(
            [dq_end[rows, j], np.tanh(dq_end[rows, j] / friction_eps), ddq[rows, j]], axis=1
        )
        b = lhs[rows, j]
        urdf_model = A[:, :2] @ np.array([urdf_d[j], urdf_c[j]]) if len(b) else b
        before.append(float(np.sqrt(np.mean((b - urdf_model) ** 2))) if len(b) else math.nan)
        if rows.sum() < min_swing_samples:
            unidentified.append(
                f"{robot.joint_names[j]}: {int(rows.sum())} swing samples faster than "
                f"{min_speed:g} rad/s (expected >= {min_swing_samples}): the log must step "
                "or walk"
            )
            after.append(before[-1])
            continue
        x = _box_least_squares(A, b, upper)
        damping[j], friction[j], armature[j] = x
        after.append(float(np.sqrt(np.mean((b - A @ x) ** 2))))
    # --- the trunk: ground forces from the legs' rows, then the trunk rows
    model_terms = damping * dq_end + friction * np.tanh(dq_end / friction_eps) + armature * ddq
    rhs_legs = model_terms - lhs  # (n, 12) = J_leg^T f, canonical order
    cols = idx_v.reshape(4, 3)
    wrench = np.zeros((n, 6))  # sum_i J_i,trunk^T f_i
    # ... and how it and ID's trunk rows change with the IMU position: (n, 6, 3)
    c_imu = g_imu[:, 0:6].copy()
    for i in range(4):
        JT_leg = np.transpose(jac[:, i][:, :, cols[i]], (0, 2, 1))  # (n, 3, 3)
        f = np.linalg.solve(JT_leg, rhs_legs[:, 3 * i : 3 * i + 3, None])[..., 0]
        wrench += np.einsum("nkc,nk->nc", jac[:, i, :, 0:6], f)
        df = np.linalg.solve(JT_leg, g_imu[:, cols[i], :])  # f = f0 - df dr
        c_imu -= np.einsum("nkc,nkd->ncd", jac[:, i, :, 0:6], df)
    b_trunk = wrench - id_trunk  # (n, 6) what the URDF's trunk leaves unexplained
    m0 = float(pm.inertias[1].mass)
    h0 = m0 * np.asarray(pm.inertias[1].lever, dtype=np.float64)
    # Y dpi - C dr = b: the trunk's parameters and the IMU's offset together
    # (the IMU's height is not separable from the trunk's centre-of-mass height here)
    Y = np.concatenate([y_trunk, -c_imu[:, :, 0:2]], axis=2)
    dpi, std, trunk_after = _fit_trunk(Y, b_trunk, m0, h0)
    _check_no_external_force(trunk_after, t[:-1], max_external_force)
    trunk_before = np.sqrt(np.mean(b_trunk**2, axis=0))
    trunk_rms = np.sqrt(np.mean(trunk_after**2, axis=0))
    names = (
        "trunk mass", "trunk first moment x", "trunk first moment y", "trunk first moment z",
        "imu_position x", "imu_position y",
    )  # fmt: skip
    limits = (TRUNK_STD["mass"],) + (TRUNK_STD["first_moment"],) * 3 + (TRUNK_STD["imu"],) * 2
    for j in range(6):
        if std[j] > limits[j]:
            dpi[j] = 0.0
            unidentified.append(
                f"{names[j]}: standard error {std[j]:.3g} (expected <= {limits[j]:g}); the "
                "log must step or walk with turns"
            )
    m1 = m0 + dpi[0]
    com_offset = (h0 + dpi[1:4]) / m1 - h0 / m0
    unidentified.append(
        "imu_position z: not separable from the trunk's centre-of-mass height in this fit"
    )
    unidentified.append("trunk rotational inertia, foot_radius, motor_strength: not in this fit")
    params = RobotParams(
        imu_position=(float(r_imu[0] + dpi[4]), float(r_imu[1] + dpi[5]), float(r_imu[2])),
        trunk_mass_offset=float(dpi[0]),
        trunk_com_offset=tuple(float(c) for c in com_offset),
        joint_damping=tuple(damping),
        joint_friction=tuple(friction),
        armature=tuple(armature),
    )
    wobble = _observer_wobble(samples, t, robot.name, params)
    observer = dict(INTERVAL_RULE)
    if wobble is not None:
        observer["force_band"] = round(wobble[1], 3)
    else:
        unidentified.append(
            f"force_band: the log holds under {WOBBLE_SKIP + 2 * WOBBLE_WINDOW:g} s to "
            "measure the observer's wobble (no band)"
        )
    return Calibration(
        params=params,
        residual_rms_before=tuple(before),
        residual_rms_after=tuple(after),
        swing_samples=tuple(used),
        unidentified=tuple(unidentified),
        duration=float(t[-1] - t[0]),
        trunk_residual_rms_before=tuple(float(x) for x in trunk_before),
        trunk_residual_rms_after=tuple(float(x) for x in trunk_rms),
        trunk_std=tuple(float(x) for x in std),
        observer=observer,
        force_wobble_rms=None if wobble is None else wobble[0],
        force_wobble_p95=None if wobble is None else wobble[1],
    )


def _observer_wobble(
    samples: Sequence[ProprioSample], t: np.ndarray, robot_name: str, params: RobotParams
) -> tuple[float, float] | None:
    """The observer with the identified ``params`` (its default settings, the interval
    friction rule, no band) over the log: ``(RMS, WOBBLE_QUANTILE percentile)`` of its
    world-frame 3-D trunk force's distance from the force's :data:`WOBBLE_WINDOW`
    moving mean [N], from :data:`WOBBLE_SKIP` on, over the healthy estimates; ``None``
    when fewer than two windows remain."""
    from hybrid_hac.estimation.external_force_observer import ExternalForceObserver
    from hybrid_hac.robot import load_robot

    h = float(np.median(np.diff(t)))
    win = max(round(WOBBLE_WINDOW / h), 1)
    keep = t - t[0] >= WOBBLE_SKIP
    if keep.sum() < 2 * win:
        return None
    obs = ExternalForceObserver(
        load_robot(robot_name, params), h, strict=False, **INTERVAL_RULE, force_band=0.0
    )
    f = np.full((len(samples), 3), np.nan)
    for k, s in enumerate(samples):
        e = obs.update(s)
        if e.healthy:
            f[k] = e.force_world
    f = f[keep]
    f = f[np.isfinite(f).all(axis=1)]
    if len(f) < 2 * win:
        return None
    c = np.cumsum(np.vstack([np.zeros((1, 3)), f]), axis=0)
    mean = (c[win:] - c[:-win]) / win  # mean of f[i : i + win]
    dev = np.linalg.norm(f[win // 2 : win // 2 + len(mean)] - mean, axis=1)
    return float(np.sqrt(np.mean(dev**2))), float(np.percentile(dev, WOBBLE_QUANTILE))


def _skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _fit_trunk(
    Y: np.ndarray, b: np.ndarray, m0: float, h0: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``x = (dm, d(m c), dr_imu,xy)`` from ``Y x = b`` over every sample.

    ``Y`` (n, 6, 6), ``b`` (n, 6); the torque rows are weighted by 1 / 0.1 m so that a
    newton and a newton at a 10 cm lever count alike. Bounds: the mass within
    :data:`TRUNK_MASS_RANGE` of ``m0``, the centre of mass within
    :data:`TRUNK_COM_RANGE` of the URDF's (as bounds on ``d(m c)`` at the largest
    mass), the IMU within :data:`IMU_RANGE` of the URDF's position.
    Returns ``(x (6,), standard errors (6,), residual (n, 6))``.
    """
    nx = Y.shape[2]
    w = np.array([1.0, 1.0, 1.0, 10.0, 10.0, 10.0])
    A = (Y * w[None, :, None]).reshape(-1, nx)
    rhs = (b * w[None, :]).reshape(-1)
    m_max = m0 * (1.0 + TRUNK_MASS_RANGE[1])
    span = TRUNK_COM_RANGE * m_max + np.abs(h0) * TRUNK_MASS_RANGE[1]
    imu = np.full(nx - 4, IMU_RANGE)
    lower = np.concatenate([[m0 * TRUNK_MASS_RANGE[0]], -span, -imu])
    upper = np.concatenate([[m0 * TRUNK_MASS_RANGE[1]], span, imu])
    dpi = _box_least_squares(A, rhs, upper, lower)
    res = rhs - A @ dpi
    dof = max(len(rhs) - nx, 1)
    sigma2 = float(res @ res) / dof
    try:
        cov = sigma2 * np.linalg.inv(A.T @ A)
        std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except np.linalg.LinAlgError:
        std = np.full(nx, np.inf)
    residual = b - np.einsum("nck,k->nc", Y, dpi)
    return dpi, std, residual


def _check_no_external_force(residual: np.ndarray, t: np.ndarray, limit: float) -> None:
    """Refuse a log whose trunk force residual (n, 6; rows 0:3 trunk frame) has a mean
    horizontal part above ``limit`` [N] over any 1 s window."""
    if len(t) < 2:
        return
    rate = (len(t) - 1) / (t[-1] - t[0])
    win = max(round(rate), 1)
    if len(t) < win:
        return
    c = np.cumsum(np.vstack([np.zeros((1, 2)), residual[:, 0:2]]), axis=0)
    mean = (c[win:] - c[:-win]) / win
    mag = np.linalg.norm(mean, axis=1)
    k = int(np.argmax(mag))
    if mag[k] > limit:
        raise InputError(
            f"calibrate: an external force of {mag[k]:.1f} N on the trunk over "
            f"t = {t[k]:.1f}-{t[k + win - 1]:.1f} s (expected <= {limit:g} N with nobody "
            "touching the robot): record a log in which nothing pushes or holds it"
        )
