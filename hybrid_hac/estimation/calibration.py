"""Calibration: the joints' damping, Coulomb friction and armature from a short log.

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
the joint's foot is in the air (its height above the lowest foot > ``swing_height``).

Conventions: ``tau`` is what the motors deliver over the interval after a sample
(:mod:`hybrid_hac.sim.sensors`), ``a`` the velocity change over it divided by its
length, and the damping acts at the interval's end velocity (MuJoCo's implicit step;
a real joint's within the sample period). The trunk's linear velocity is not measured:
it is taken as zero in ``ID``, which leaves out its Coriolis coupling with the trunk's
rate (a few tenths of a N m on a walking Go1).

Not identified here (reported in :attr:`Calibration.unidentified`): the trunk's mass
and centre of mass, a payload, the IMU position and the feet (they need the stance
phases' ground forces).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
import proxsuite

from hybrid_hac.errors import InputError
from hybrid_hac.estimation.types import ProprioSample
from hybrid_hac.robot import RobotModel, quat_to_rotmat_wxyz, quat_wxyz_to_xyzw
from hybrid_hac.robot_params import RobotParams

__all__ = ["BOUNDS", "Calibration", "calibrate", "load_log", "save_log"]

_LOG_FIELDS = ("joint_pos", "joint_vel", "joint_torque", "gyro", "accel", "quat_wxyz")

GRAVITY = 9.81
BOUNDS = {"joint_damping": 10.0, "joint_friction": 5.0, "armature": 0.1}
"""Upper bounds of the identified parameters (physical sizes for a Go1-class joint)."""
_FELL_TILT = math.cos(math.radians(60.0))


@dataclass(frozen=True)
class Calibration:
    """What :func:`calibrate` found.

    Attributes:
        params: the identified :class:`~hybrid_hac.robot_params.RobotParams` (the
            joints' damping, friction and armature; a joint the log could not
            identify keeps the URDF's damping and friction and no armature).
        residual_rms_before: (12,) RMS of ``tau - ID`` over each joint's swing
            samples with the URDF's joints [N m].
        residual_rms_after: (12,) the same with the identified parameters [N m].
        swing_samples: (12,) swing samples each joint's fit used.
        unidentified: the parameters the log could not identify, with the reason.
        duration: [s] of log used.
    """

    params: RobotParams
    residual_rms_before: tuple[float, ...]
    residual_rms_after: tuple[float, ...]
    swing_samples: tuple[int, ...]
    unidentified: tuple[str, ...]
    duration: float

    def to_dict(self) -> dict:
        return {
            "params": self.params.to_dict(),
            "residual_rms_before": list(self.residual_rms_before),
            "residual_rms_after": list(self.residual_rms_after),
            "swing_samples": list(self.swing_samples),
            "unidentified": list(self.unidentified),
            "duration": self.duration,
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


def _check_log(samples: Sequence[ProprioSample], min_duration: float) -> np.ndarray:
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
    for k, s in enumerate(samples):
        up = quat_to_rotmat_wxyz(np.asarray(s.quat_wxyz))[2, 2]  # trunk z against world z
        if up < _FELL_TILT:
            raise InputError(
                f"calibrate: the robot is tilted {math.degrees(math.acos(max(-1.0, up))):.0f} "
                f"deg at sample {k} (t = {t[k]:.2f} s): it fell; record a log without a fall"
            )
    return t


def _box_least_squares(A: np.ndarray, b: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """argmin |A x - b|^2 subject to 0 <= x <= upper (ProxSuite, dense)."""
    n = A.shape[1]
    qp = proxsuite.proxqp.dense.QP(n, 0, n)
    qp.settings.eps_abs = 1e-10
    H = A.T @ A
    g = -A.T @ b
    qp.init(H, g, None, None, np.eye(n), np.zeros(n), upper)
    qp.solve()
    return np.clip(qp.results.x, 0.0, upper)


def calibrate(
    samples: Sequence[ProprioSample],
    robot: RobotModel,
    min_duration: float = 10.0,
    swing_height: float = 0.02,
    friction_eps: float = 0.02,
    min_swing_samples: int = 100,
) -> Calibration:
    """Identify each joint's damping, Coulomb friction and armature from a log.

    Args:
        samples: the log, oldest first, at a fixed rate (200 Hz), of a robot stepping
            or walking on flat ground with no external force.
        robot: the model the parameters complete (its URDF's joints are replaced).
        min_duration: shortest log accepted [s].
        swing_height: a foot this much above the lowest one is in the air [m].
        friction_eps: velocity scale of the Coulomb term's smooth sign [rad/s].
        min_swing_samples: a joint with fewer swing samples is not identified.

    Returns:
        the :class:`Calibration`.

    Raises:
        InputError: a log too short, with a bad sample (NaN, a missing timestamp), with
            time going back, or of a robot that fell (the message names the sample);
            nothing is identified then.
    """
    t = _check_log(samples, min_duration)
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
    for k in range(n):
        s0, s1 = samples[k], samples[k + 1]
        h = t[k + 1] - t[k]
        R = quat_to_rotmat_wxyz(np.asarray(s0.quat_wxyz))
        w0, w1 = np.asarray(s0.gyro), np.asarray(s1.gyro)
        alpha = (w1 - w0) / h
        a_imu = np.asarray(s0.accel) - R.T @ np.array([0.0, 0.0, GRAVITY])  # trunk frame
        a_origin = a_imu - np.cross(alpha, r_imu) - np.cross(w0, np.cross(w0, r_imu))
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
        dq_end[k] = s1.joint_vel
        pin.framesForwardKinematics(pm, pd, q)
        z = np.array([pd.oMf[f].translation[2] for f in feet])
        swing[k] = z - z.min() > swing_height
    urdf_d, urdf_c = robot.joint_damping, robot.joint_friction
    damping, friction, armature = urdf_d.copy(), urdf_c.copy(), np.zeros(12)
    before, after, used, unidentified = [], [], [], []
    upper = np.array([BOUNDS["joint_damping"], BOUNDS["joint_friction"], BOUNDS["armature"]])
    for j in range(12):
        rows = swing[:, j // 3]
        used.append(int(rows.sum()))
        A = np.stack(
            [dq_end[rows, j], np.tanh(dq_end[rows, j] / friction_eps), ddq[rows, j]], axis=1
        )
        b = lhs[rows, j]
        urdf_model = A[:, :2] @ np.array([urdf_d[j], urdf_c[j]]) if len(b) else b
        before.append(float(np.sqrt(np.mean((b - urdf_model) ** 2))) if len(b) else math.nan)
        if rows.sum() < min_swing_samples:
            unidentified.append(
                f"{robot.joint_names[j]}: {int(rows.sum())} swing samples (expected >= "
                f"{min_swing_samples}): the log must step or walk"
            )
            after.append(before[-1])
            continue
        x = _box_least_squares(A, b, upper)
        damping[j], friction[j], armature[j] = x
        after.append(float(np.sqrt(np.mean((b - A @ x) ** 2))))
    unidentified += [
        "trunk_mass_offset, trunk_com_offset, payload: need the stance phases' ground forces",
        "imu_position, foot_radius, motor_strength: not in this fit",
    ]
    params = RobotParams(
        joint_damping=tuple(damping), joint_friction=tuple(friction), armature=tuple(armature)
    )
    return Calibration(
        params=params,
        residual_rms_before=tuple(before),
        residual_rms_after=tuple(after),
        swing_samples=tuple(used),
        unidentified=tuple(unidentified),
        duration=float(t[-1] - t[0]),
    )
