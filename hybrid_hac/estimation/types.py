"""The records that every estimator and the controller exchange.

``ProprioSample`` is one proprioception record, what a robot driver (or the simulator)
hands over each control step. ``ForceEstimate`` is what an estimator returns; the
learned estimator and the model-based observer return the same type so that the
supervisor can compare them field by field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from hybrid_hac.errors import InputError

__all__ = ["SAMPLE_SHAPES", "Estimator", "ForceEstimate", "ProprioSample"]

SAMPLE_SHAPES: dict[str, tuple[int, ...]] = {
    "joint_pos": (12,),
    "joint_vel": (12,),
    "joint_torque": (12,),
    "gyro": (3,),
    "accel": (3,),
    "quat_wxyz": (4,),
}
"""Shape of every array field of :class:`ProprioSample`."""


@dataclass(frozen=True)
class ProprioSample:
    """One proprioception record; joint arrays in the canonical order (FR, FL, RR, RL).

    Attributes:
        joint_pos: (12,) joint positions [rad].
        joint_vel: (12,) joint velocities [rad/s].
        joint_torque: (12,) joint torques [N m] (measured, or the PD law's output).
        gyro: (3,) trunk angular velocity in the trunk frame [rad/s].
        accel: (3,) accelerometer, specific force in the trunk frame [m/s^2]
            (reads +9.81 along z when standing still and level).
        quat_wxyz: (4,) trunk orientation, world <- trunk, (w, x, y, z).
        timestamp: sample time [s]; a sample whose timestamp does not advance is stale.
            ``None`` (the default): the driver has no clock, and staleness is judged
            by the contents alone (:class:`~hybrid_hac.compliance.StreamMonitor`).
        contacts: optional (4,) foot contact flags from foot sensors, leg order.

    Array fields given as lists or tuples are stored as float arrays; a field given as
    ``None`` (a reading that did not arrive) as NaN, which :meth:`problems` reports.

    Raises:
        InputError: a field that is not numbers (text, objects: a programming error in
            the driver, not a sensor fault), naming it.
    """

    joint_pos: np.ndarray
    joint_vel: np.ndarray
    joint_torque: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    quat_wxyz: np.ndarray
    timestamp: float | None = None
    contacts: np.ndarray | None = None

    def __post_init__(self) -> None:
        for name in SAMPLE_SHAPES:
            value = getattr(self, name)
            if value is None:  # a reading that did not arrive: a fault (problems() names it)
                object.__setattr__(self, name, np.full(SAMPLE_SHAPES[name], np.nan))
                continue
            arr = value if isinstance(value, np.ndarray) else np.asarray(value, dtype=object)
            if arr.dtype.kind in "biuf":
                if not isinstance(value, np.ndarray):
                    object.__setattr__(self, name, arr.astype(np.float64))
                continue
            try:
                converted = np.asarray(value, dtype=np.float64)
            except (TypeError, ValueError):
                converted = None
            numeric = converted is not None and all(
                isinstance(v, int | float | np.number) for v in np.ravel(arr)
            )
            if not numeric:
                raise InputError(
                    f"ProprioSample.{name}: expected numbers (shape {SAMPLE_SHAPES[name]}), got "
                    f"{type(value).__name__} {value!r:.80}"
                )
            object.__setattr__(self, name, converted)

    def problems(self, quat_tol: float = 1e-3) -> list[str]:
        """What is wrong with this record (empty when it is usable).

        Checks every field's shape, finiteness, and the quaternion's unit norm.
        """
        if self._plainly_usable(quat_tol):
            return []
        out: list[str] = []
        for name, shape in SAMPLE_SHAPES.items():
            arr = np.asarray(getattr(self, name))
            if arr.shape != shape:
                out.append(f"{name}: expected shape {shape}, got {arr.shape}")
            elif not np.isfinite(arr).all():
                out.append(f"{name}: holds NaN or inf")
        if self.timestamp is not None:
            try:
                finite = bool(np.isfinite(self.timestamp))
            except TypeError:
                finite = False
            if not finite:
                out.append(f"timestamp: expected a finite time [s] or None, got {self.timestamp!r}")
        quat = np.asarray(self.quat_wxyz)
        if quat.shape == (4,) and np.isfinite(quat).all():
            norm = float(np.linalg.norm(quat))
            if abs(norm - 1.0) > quat_tol:
                out.append(f"quat_wxyz: expected unit norm, got {norm:.6f}")
        if self.contacts is not None and np.asarray(self.contacts).shape != (4,):
            out.append(f"contacts: expected shape (4,), got {np.asarray(self.contacts).shape}")
        return out

    def _plainly_usable(self, quat_tol: float) -> bool:
        """A quick sufficient test for :meth:`problems` being empty (the common case):
        one concatenation and one finiteness test instead of a check per field. False
        sends the sample to the field-by-field check, which names what is wrong (or
        finds nothing: a norm at the tolerance's edge)."""
        try:
            arrays = [getattr(self, name) for name in SAMPLE_SHAPES]
            if any(a.shape != shape for a, shape in zip(arrays, SAMPLE_SHAPES.values())):
                return False
            if not np.isfinite(np.concatenate(arrays)).all():
                return False
            w, x, y, z = self.quat_wxyz.tolist()
            if not abs(math.sqrt(w * w + x * x + y * y + z * z) - 1.0) < quat_tol * (1 - 1e-9):
                return False
            if self.timestamp is not None and not math.isfinite(self.timestamp):
                return False
        except (AttributeError, TypeError, ValueError):
            return False
        return self.contacts is None or np.shape(self.contacts) == (4,)

    def check(self) -> ProprioSample:
        """Raise :class:`InputError` naming every bad field; return ``self`` otherwise."""
        bad = self.problems()
        if bad:
            raise InputError("bad proprioception sample: " + "; ".join(bad))
        return self


@dataclass(frozen=True)
class ForceEstimate:
    """An estimate of the external force on the trunk, and what it rests on.

    Attributes:
        force_world: (3,) external force on the trunk, world frame [N].
        force_body: (3,) the same force in the trunk frame [N].
        healthy: False when the estimate must not be used (bad input, diverged).
        foot_forces_world: (4, 3) ground reaction forces, leg order [N] (model-based
            observer only; zeros otherwise).
        contacts: (4,) contact flags used for the estimate.
        base_velocity_world: (3,) trunk linear velocity, world frame [m/s].
        residual: raw momentum-observer residual (18,) in Pinocchio's convention, or
            an empty array.
        source: ``"observer"`` or ``"learned"``.
        problems: why ``healthy`` is False.
        torque_world: (3,) external torque on the trunk about its centre of mass,
            world frame [N m] (the model-based observer with
            ``trunk_wrench="wrench"``, its default; zeros otherwise).
        torque_body: (3,) the same torque in the trunk frame [N m].
    """

    force_world: np.ndarray
    force_body: np.ndarray
    healthy: bool = True
    foot_forces_world: np.ndarray = field(default_factory=lambda: np.zeros((4, 3)))
    contacts: np.ndarray = field(default_factory=lambda: np.zeros(4, dtype=bool))
    base_velocity_world: np.ndarray = field(default_factory=lambda: np.zeros(3))
    residual: np.ndarray = field(default_factory=lambda: np.zeros(0))
    source: str = ""
    problems: tuple[str, ...] = ()
    torque_world: np.ndarray = field(default_factory=lambda: np.zeros(3))
    torque_body: np.ndarray = field(default_factory=lambda: np.zeros(3))


class Estimator(Protocol):
    """What every external-force estimator offers."""

    def reset(self) -> None:
        """Forget the history (start of an episode)."""

    def update(self, sample: ProprioSample) -> ForceEstimate:
        """Consume one sample, return the current estimate."""
