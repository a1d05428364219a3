"""Robot parameters as data: what a real robot has that its URDF does not say.

:class:`RobotParams` holds the physical parameters a robot of one model can differ in
(the trunk's mass and centre of mass, a payload, each joint's viscous damping, Coulomb
friction and rotor armature, the motors' strength, the IMU's position, the feet's
radius). ``load_robot("go1", params=...)`` writes them into the cleaned URDF that both
engines load (:func:`apply_to_urdf`), and sets the armature, which URDF cannot carry,
in each engine (Pinocchio's ``model.armature``, MuJoCo's ``dof_armature``): the
Pinocchio model and the MuJoCo model of one ``RobotModel`` always describe the same
robot. A plant and an observer's model can then differ on purpose (a simulated robot
built with one set, the observer with another), and a calibration
(``hybrid_hac.estimation.calibrate``) writes a set identified from a log.

Units SI; per-joint arrays in the canonical joint order (FR, FL, RR, RL x hip, thigh,
calf); positions in the trunk frame. ``None`` keeps the URDF's value.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import asdict, dataclass, fields

import numpy as np

from hybrid_hac.errors import ConfigError

NUM_JOINTS = 12
"""Actuated joints of the quadrupeds the project models: 4 legs x (hip, thigh, calf),
in the canonical order (FR, FL, RR, RL)."""

COULOMB_EPS = 0.05
"""[rad/s] velocity scale of the smooth Coulomb sign in the joint friction model the
estimators share, ``tau_f = friction tanh(dq / COULOMB_EPS)``: the momentum observer
subtracts it, and the calibration identifies ``friction`` under it."""

__all__ = ["COULOMB_EPS", "RobotParams", "apply_to_urdf"]


def _vec(name: str, value, size: int, nonneg: bool = False) -> tuple[float, ...] | None:
    if value is None:
        return None
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ConfigError(f"RobotParams.{name}: expected {size} numbers, got {value!r}") from None
    if arr.shape != (size,) or not np.isfinite(arr).all():
        raise ConfigError(f"RobotParams.{name}: expected {size} finite numbers, got {value!r}")
    if nonneg and (arr < 0).any():
        raise ConfigError(f"RobotParams.{name}: expected values >= 0, got {value!r}")
    return tuple(float(v) for v in arr)


def _num(name: str, value, lo: float, hi: float = math.inf, closed: bool = True) -> float:
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and (lo <= value if closed else lo < value) and value <= hi
    if not ok:
        bound = f">= {lo}" if closed else f"> {lo}"
        raise ConfigError(f"RobotParams.{name}: expected a finite number {bound}, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class RobotParams:
    """Physical parameters of one robot beyond its URDF (see the module docstring).

    Attributes:
        trunk_mass_offset: added to the trunk's mass [kg] (negative: lighter).
        trunk_com_offset: (3,) shift of the trunk's centre of mass [m].
        payload_mass: a point mass fixed to the trunk [kg] (a battery, a sensor box).
        payload_position: (3,) where it sits [m].
        joint_damping: (12,) viscous joint damping [N m s/rad], or ``None``.
        joint_friction: (12,) Coulomb joint friction [N m], or ``None``.
        armature: (12,) reflected rotor inertia [kg m^2], or ``None`` (none).
        motor_strength: the torque the motors deliver per torque commanded (the
            simulated plant's PD gains are scaled by it; a torque estimate from the
            motors' current reads what they deliver).
        imu_position: (3,) the IMU's position [m], or ``None`` (the URDF's
            ``imu_link``).
        foot_radius: the feet's contact-sphere radius [m], or ``None``.
    """

    trunk_mass_offset: float = 0.0
    trunk_com_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    payload_mass: float = 0.0
    payload_position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    joint_damping: tuple[float, ...] | None = None
    joint_friction: tuple[float, ...] | None = None
    armature: tuple[float, ...] | None = None
    motor_strength: float = 1.0
    imu_position: tuple[float, float, float] | None = None
    foot_radius: float | None = None

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "trunk_mass_offset", _num("trunk_mass_offset", self.trunk_mass_offset, -math.inf))
        s(self, "trunk_com_offset", _vec("trunk_com_offset", self.trunk_com_offset, 3))
        s(self, "payload_mass", _num("payload_mass", self.payload_mass, 0.0))
        s(self, "payload_position", _vec("payload_position", self.payload_position, 3))
        for name in ("joint_damping", "joint_friction", "armature"):
            s(self, name, _vec(name, getattr(self, name), NUM_JOINTS, nonneg=True))
        s(self, "motor_strength", _num("motor_strength", self.motor_strength, 0.0, closed=False))
        s(self, "imu_position", _vec("imu_position", self.imu_position, 3))
        if self.foot_radius is not None:
            s(self, "foot_radius", _num("foot_radius", self.foot_radius, 0.0, closed=False))

    @property
    def is_nominal(self) -> bool:
        """True when every field keeps the URDF's robot."""
        return self == RobotParams()

    def to_dict(self) -> dict:
        """Plain form (lists for arrays, ``None`` kept) for TOML or JSON files."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict) -> RobotParams:
        """The inverse of :meth:`to_dict`; an unknown key is an error naming it."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"RobotParams: unknown fields {unknown}; expected {sorted(known)}")
        return cls(**data)


def _xyz(text: str | None) -> np.ndarray:
    return np.array([float(v) for v in (text or "0 0 0").split()])


def _child(element: ET.Element, tag: str) -> ET.Element:
    """``element``'s ``<tag>`` child, added when it has none."""
    found = element.find(tag)
    return found if found is not None else ET.SubElement(element, tag)


def _fmt(v) -> str:
    return " ".join(f"{x:.10g}" for x in np.ravel(v))


def apply_to_urdf(
    xml: str,
    params: RobotParams,
    joint_names: tuple[str, ...],
    trunk_link: str,
    foot_links: tuple[str, ...],
    imu_joint: str = "imu_joint",
) -> str:
    """The URDF text with ``params`` written in: the trunk's ``<inertial>`` (mass,
    centre of mass and, for the payload, the inertia about the new centre), each
    joint's ``<dynamics damping friction>``, the IMU joint's origin, the feet's
    collision spheres. The armature and the motor strength are not URDF quantities:
    :func:`hybrid_hac.robot.load_robot` sets them in each engine.

    Raises:
        ConfigError: the URDF lacks a part the parameters need (named), or the trunk
            would have a mass <= 0.
    """
    root = ET.fromstring(xml)
    links = {link.get("name"): link for link in root.findall("link")}
    joints = {j.get("name"): j for j in root.findall("joint")}
    p = params
    trunk = links.get(trunk_link)
    inertial = trunk.find("inertial") if trunk is not None else None
    if inertial is None:
        raise ConfigError(f"RobotParams: the URDF's trunk {trunk_link!r} has no <inertial>")
    mass_el, origin, inertia_el = (
        inertial.find("mass"),
        inertial.find("origin"),
        inertial.find("inertia"),
    )
    m0 = float(mass_el.get("value"))
    c0 = _xyz(origin.get("xyz") if origin is not None else None)
    m1 = m0 + p.trunk_mass_offset
    c1 = c0 + np.asarray(p.trunk_com_offset)
    if m1 <= 0:
        raise ConfigError(
            f"RobotParams.trunk_mass_offset: {p.trunk_mass_offset} kg leaves the trunk "
            f"{m1:.3f} kg (expected > 0; the URDF's trunk is {m0:.3f} kg)"
        )
    keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    inertia = np.array([float(inertia_el.get(k)) for k in keys])
    if p.payload_mass > 0:
        mp, r = p.payload_mass, np.asarray(p.payload_position)
        c = (m1 * c1 + mp * r) / (m1 + mp)

        def shift(mass, d):  # parallel-axis terms of a mass displaced by d
            xx, yy, zz = d
            return mass * np.array(
                [yy**2 + zz**2, -xx * yy, -xx * zz, xx**2 + zz**2, -yy * zz, xx**2 + yy**2]
            )

        inertia = inertia + shift(m1, c1 - c) + shift(mp, r - c)
        m1, c1 = m1 + mp, c
    mass_el.set("value", f"{m1:.10g}")
    _child(inertial, "origin").set("xyz", _fmt(c1))
    for k, v in zip(keys, inertia, strict=True):
        inertia_el.set(k, f"{v:.10g}")
    for attr, values in (("damping", p.joint_damping), ("friction", p.joint_friction)):
        if values is None:
            continue
        for name, v in zip(joint_names, values, strict=True):
            j = joints.get(name)
            if j is None:
                raise ConfigError(f"RobotParams.joint_{attr}: the URDF has no joint {name!r}")
            _child(j, "dynamics").set(attr, f"{v:.10g}")
    if p.imu_position is not None:
        j = joints.get(imu_joint)
        if j is None:
            raise ConfigError(f"RobotParams.imu_position: the URDF has no joint {imu_joint!r}")
        _child(j, "origin").set("xyz", _fmt(p.imu_position))
    if p.foot_radius is not None:
        for f in foot_links:
            sphere = links[f].find("collision/geometry/sphere") if f in links else None
            if sphere is None:
                raise ConfigError(f"RobotParams.foot_radius: foot {f!r} has no collision sphere")
            sphere.set("radius", f"{p.foot_radius:.10g}")
    return ET.tostring(root, encoding="unicode")
