"""Robot description: ONE URDF from example-robot-data, turned into both engines' models.

The description of a robot is data (:data:`ROBOTS`, a table of :class:`RobotSpec`);
:func:`load_robot` turns an entry into an immutable :class:`RobotModel` that every
other module shares. It owns the only copies of these facts:

* the canonical joint order (Unitree's: FR, FL, RR, RL legs; hip, thigh, calf each);
* the index maps between the canonical order and Pinocchio's (FL, FR, RL, RR) and
  MuJoCo's orders, found by joint name, never assumed;
* the conversions between MuJoCo's free-joint state (quaternion w,x,y,z; linear
  velocity in the world frame) and Pinocchio's (quaternion x,y,z,w; linear velocity
  in the local trunk frame);
* the standing pose, PD gains, torque, position and velocity limits.

Example::

    >>> from hybrid_hac.robot import load_robot
    >>> robot = load_robot("go1")
    >>> robot.joint_names[:3]
    ('FR_hip_joint', 'FR_thigh_joint', 'FR_calf_joint')
"""

from __future__ import annotations

import functools
import importlib.metadata
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from hybrid_hac.errors import ConfigError, InputError, RobotModelError
from hybrid_hac.robot_params import RobotParams, apply_to_urdf

__all__ = [
    "DEFAULT_FRICTION_CONE",
    "FRICTION_CONES",
    "LEG_NAMES",
    "JOINT_KINDS",
    "ROBOTS",
    "RobotSpec",
    "RobotModel",
    "load_robot",
    "available_robots",
    "quat_wxyz_to_xyzw",
    "quat_xyzw_to_wxyz",
    "quat_multiply_wxyz",
    "quat_to_rotmat_wxyz",
]

JOINT_LIMIT_SOLREF = (0.01, 1.0)
"""MuJoCo ``solref`` of the joint stops (time constant [s], damping ratio)."""
JOINT_LIMIT_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
"""MuJoCo ``solimp`` of the joint stops."""
FRICTION_CONES: dict[str, int] = {
    "elliptic": int(mujoco.mjtCone.mjCONE_ELLIPTIC),
    "pyramidal": int(mujoco.mjtCone.mjCONE_PYRAMIDAL),
}
"""MuJoCo friction-cone models by name. ``"elliptic"`` is Coulomb's circular cone:
a contact holds any tangential force up to ``mu`` times the normal force, in every
direction. MuJoCo's default ``"pyramidal"`` cone (condim 3) has four edges along the
contact frame's tangent axes, ``|f_x| + |f_y| <= mu f_n``: it holds ``mu`` along those
axes but only ``mu / sqrt(2)`` diagonally (0.14 at Table III's lowest 0.2), so the
friction a foot gets depends on its heading in the world (``tests/test_robot.py``)."""
DEFAULT_FRICTION_CONE = "elliptic"
"""The cone of :meth:`RobotModel.mujoco_spec` and of the environment (0.1.0 before
2026-12-18 trained and evaluated on ``"pyramidal"``; ``EnvConfig.friction_cone`` selects it)."""

LEG_NAMES: tuple[str, ...] = ("FR", "FL", "RR", "RL")
"""Canonical (Unitree) leg order."""
JOINT_KINDS: tuple[str, ...] = ("hip", "thigh", "calf")
"""Joint order inside one leg."""

_ERD_DIST = "example-robot-data"
_ERD_ROBOTS_DIR = "cmeel.prefix/share/example-robot-data/robots"
_ERD_ENV = "EXAMPLE_ROBOT_DATA_ROBOTS_DIR"


@dataclass(frozen=True)
class RobotSpec:
    """One table entry: everything about a robot that is not in its URDF.

    Attributes:
        urdf: path of the URDF inside example-robot-data's ``robots`` folder.
        kp: joint PD stiffness [N m / rad], the same for all joints.
        kd: joint PD damping [N m s / rad].
        default_joint_pos: standing pose [rad] per (leg side, joint kind):
            ``hip_left``/``hip_right`` for hips, ``thigh_front``/``thigh_rear``,
            ``calf``. Left/right and front/rear follow the leg name.
        trunk_height: nominal standing trunk height above the ground [m].
        foot_radius: radius of the foot collision sphere [m] (read from the URDF
            and checked against this value at load time).
        trunk_link: URDF link that carries the free joint.
        dropped_root_link: massless URDF root link (with a fixed joint to the trunk)
            that is removed before either engine sees the model, or ``None``.
    """

    urdf: str
    kp: float
    kd: float
    default_joint_pos: dict[str, float]
    trunk_height: float
    foot_radius: float = 0.02
    trunk_link: str = "trunk"
    dropped_root_link: str | None = "base"


ROBOTS: dict[str, RobotSpec] = {
    # Unitree Go1; gains from the HAC-LOCO paper (Kp = 30, Kd = 0.75); pose as in
    # walk-these-ways / legged_gym.
    "go1": RobotSpec(
        urdf="go1_description/urdf/go1.urdf",
        kp=30.0,
        kd=0.75,
        default_joint_pos={
            "hip_left": 0.1,
            "hip_right": -0.1,
            "thigh_front": 0.8,
            "thigh_rear": 1.0,
            "calf": -1.5,
        },
        trunk_height=0.30,
    ),
    # Unitree A1; gains of legged_gym's A1 configuration (Kp = 20, Kd = 0.5).
    "a1": RobotSpec(
        urdf="a1_description/urdf/a1.urdf",
        kp=20.0,
        kd=0.5,
        default_joint_pos={
            "hip_left": 0.1,
            "hip_right": -0.1,
            "thigh_front": 0.8,
            "thigh_rear": 1.0,
            "calf": -1.5,
        },
        trunk_height=0.30,
    ),
}


def available_robots() -> tuple[str, ...]:
    """Names accepted by :func:`load_robot`."""
    return tuple(sorted(ROBOTS))


# --------------------------------------------------------------------------------------
# Quaternion helpers (one place for the w,x,y,z <-> x,y,z,w question)
# --------------------------------------------------------------------------------------


def quat_wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """MuJoCo (w, x, y, z) -> Pinocchio (x, y, z, w); works on ``[..., 4]``."""
    q = np.asarray(q)
    return np.concatenate([q[..., 1:4], q[..., 0:1]], axis=-1)


def quat_xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    """Pinocchio (x, y, z, w) -> MuJoCo (w, x, y, z); works on ``[..., 4]``."""
    q = np.asarray(q)
    return np.concatenate([q[..., 3:4], q[..., 0:3]], axis=-1)


def quat_multiply_wxyz(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a b`` of (w, x, y, z) quaternions ``[..., 4]`` (broadcast):
    the rotation ``b`` followed, in the outer frame, by ``a`` (``R(a b) = R(a) R(b)``)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    aw, ax, ay, az = (a[..., i] for i in range(4))
    bw, bx, by, bz = (b[..., i] for i in range(4))
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_to_rotmat_wxyz(q: np.ndarray) -> np.ndarray:
    """Rotation matrices ``R_world_body`` ``[..., 3, 3]`` from unit quaternions (w,x,y,z)."""
    q = np.asarray(q, dtype=np.float64)
    if q.shape == (4,):  # one orientation (the controller's): the same formulas on floats
        w, x, y, z = q.tolist()
        return np.array(
            (
                (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
                (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
                (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
            )
        )
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


# --------------------------------------------------------------------------------------
# URDF handling
# --------------------------------------------------------------------------------------


def robots_dir() -> Path:
    """Folder of example-robot-data's robots, found through the installed package.

    ``$EXAMPLE_ROBOT_DATA_ROBOTS_DIR`` overrides it (for a source checkout).
    """
    env = os.environ.get(_ERD_ENV)
    if env:
        path = Path(env)
        if not path.is_dir():
            raise RobotModelError(f"${_ERD_ENV}={env!r} is not a folder")
        return path
    try:
        dist = importlib.metadata.distribution(_ERD_DIST)
    except importlib.metadata.PackageNotFoundError as exc:
        raise RobotModelError(
            "example-robot-data is not installed: `pip install example-robot-data` "
            f"(or set ${_ERD_ENV} to its robots folder)"
        ) from exc
    path = Path(str(dist.locate_file(_ERD_ROBOTS_DIR)))
    if not path.is_dir():
        raise RobotModelError(
            f"example-robot-data {dist.version} is installed but has no folder {path}"
        )
    return path


def _clean_urdf(text: str, spec: RobotSpec) -> str:
    """The URDF both engines load: visuals dropped, massless root link removed.

    example-robot-data's quadrupeds have a root link ``base`` (mass 1e-6 and a
    singular inertia) fixed to ``trunk``; MuJoCo rejects it and Pinocchio folds it
    into the free-flyer body. Removing it makes ``trunk`` the root for both. The
    visuals reference ``.dae`` meshes that MuJoCo cannot read; they are dropped.
    """
    root = ET.fromstring(text)
    for link in root.findall("link"):
        for vis in link.findall("visual"):
            link.remove(vis)
    if spec.dropped_root_link is not None:
        links = [l for l in root.findall("link") if l.get("name") == spec.dropped_root_link]
        joints = [
            j
            for j in root.findall("joint")
            if j.find("parent") is not None
            and j.find("parent").get("link") == spec.dropped_root_link
        ]
        if len(links) != 1 or len(joints) != 1 or joints[0].get("type") != "fixed":
            raise RobotModelError(
                f"expected one massless root link {spec.dropped_root_link!r} with one "
                "fixed joint to the trunk in the URDF"
            )
        root.remove(links[0])
        root.remove(joints[0])
    for tag in ("transmission", "gazebo"):
        for el in root.findall(tag):
            root.remove(el)
    return ET.tostring(root, encoding="unicode")


def _canonical_joint_names() -> tuple[str, ...]:
    return tuple(f"{leg}_{kind}_joint" for leg in LEG_NAMES for kind in JOINT_KINDS)


# --------------------------------------------------------------------------------------
# RobotModel
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MujocoLayout:
    """Names -> indices of a compiled single-robot MuJoCo model (see ``RobotModel``).

    Attributes:
        qpos_joints: qpos addresses of the 12 joints in canonical order.
        qvel_joints: qvel addresses of the 12 joints in canonical order.
        actuators: actuator ids in canonical order.
        trunk_body: body id of the trunk.
        foot_geoms: geom ids of the foot spheres, canonical leg order, in the model the
            layout was made from (ids shift with the floor option; use
            :func:`mujoco_layout` on the model at hand, or the geom names
            ``<leg>_foot_sphere``).
        sensors: sensor name -> slice into ``data.sensordata``.
    """

    qpos_joints: np.ndarray
    qvel_joints: np.ndarray
    actuators: np.ndarray
    trunk_body: int
    foot_geoms: np.ndarray
    sensors: dict[str, slice]


@dataclass(frozen=True, eq=False)
class RobotModel:
    """Immutable description of one robot, shared by the simulator and the estimators.

    Arrays are in the canonical joint order (``joint_names``) unless said otherwise.

    Attributes:
        name: table key (``"go1"``).
        joint_names: the 12 actuated joints, canonical order (FR, FL, RR, RL x hip,
            thigh, calf).
        foot_names: URDF foot links, canonical leg order.
        trunk_name: URDF link with the free joint.
        default_joint_pos: (12,) standing pose [rad].
        kp, kd: PD gains [N m/rad], [N m s/rad].
        torque_limits: (12,) [N m], from the URDF ``effort``.
        joint_limits: (12, 2) [rad] lower, upper.
        velocity_limits: (12,) [rad/s].
        joint_damping: (12,) viscous joint friction [N m s/rad] from the URDF.
        joint_friction: (12,) Coulomb joint friction [N m] from the URDF.
        total_mass: [kg].
        trunk_height: nominal standing trunk height [m].
        foot_radius: foot sphere radius [m].
        urdf_path: the example-robot-data file both models were built from.
        urdf_xml: the cleaned URDF text both engines load.
        pin_model: Pinocchio model with a free-flyer root (nq = 19, nv = 18); its
            ``armature`` holds the joints' (``params.armature``).
        params: the :class:`~hybrid_hac.robot_params.RobotParams` this model was built
            with (all nominal: the URDF's robot).
    """

    name: str
    spec: RobotSpec
    joint_names: tuple[str, ...]
    foot_names: tuple[str, ...]
    trunk_name: str
    default_joint_pos: np.ndarray
    kp: float
    kd: float
    torque_limits: np.ndarray
    joint_limits: np.ndarray
    velocity_limits: np.ndarray
    joint_damping: np.ndarray
    joint_friction: np.ndarray
    total_mass: float
    trunk_height: float
    foot_radius: float
    urdf_path: Path
    urdf_xml: str
    pin_model: pin.Model
    params: RobotParams
    _pin_idx_q: np.ndarray = field(repr=False)
    _pin_idx_v: np.ndarray = field(repr=False)
    _pin_leg_perm: np.ndarray = field(repr=False)

    # ------------------------------------------------------------------ sizes
    @property
    def num_joints(self) -> int:
        """Number of actuated joints (12)."""
        return len(self.joint_names)

    # --------------------------------------------------------- joint ordering
    @property
    def imu_position(self) -> np.ndarray:
        """(3,) position of the IMU (URDF ``imu_link``, where the simulator's gyro and
        accelerometer sit) in the trunk frame [m]; zeros for a robot without one.

        The Go1's is 6.7 cm off the trunk origin sideways: the accelerometer there
        reads ``dw x r + w x (w x r)`` more than the origin's acceleration.
        """
        pm = self.pin_model
        if not pm.existFrame("imu_link"):
            return np.zeros(3)
        frame = pm.frames[pm.getFrameId("imu_link")]
        if frame.parentJoint != 1:  # pragma: no cover - the IMU is on the trunk
            raise ValueError("imu_link: expected a frame fixed to the trunk")
        return np.asarray(frame.placement.translation, dtype=np.float64).copy()

    @property
    def pin_joint_q_index(self) -> np.ndarray:
        """(12,) indices into Pinocchio's ``q`` (nq = 19) of the canonical joints."""
        return self._pin_idx_q.copy()

    @property
    def pin_joint_v_index(self) -> np.ndarray:
        """(12,) indices into Pinocchio's ``v`` (nv = 18) of the canonical joints."""
        return self._pin_idx_v.copy()

    @property
    def pin_leg_order(self) -> np.ndarray:
        """(4,) canonical leg index of each Pinocchio leg (Pinocchio's leg order)."""
        return self._pin_leg_perm.copy()

    def check_joint_vector(self, x: np.ndarray, name: str = "joint vector") -> np.ndarray:
        """Return ``x`` as a float (..., 12) array or raise naming the expected length."""
        x = np.asarray(x, dtype=np.float64)
        if x.ndim == 0 or x.shape[-1] != self.num_joints:
            raise InputError(
                f"{name}: expected {self.num_joints} values in the order "
                f"{', '.join(self.joint_names)}; got shape {x.shape}"
            )
        return x

    def canonical_to_pin_joints(self, x: np.ndarray) -> np.ndarray:
        """(..., 12) canonical order -> (..., 12) Pinocchio's joint order."""
        x = self.check_joint_vector(x)
        out = np.empty_like(x)
        out[..., self._pin_idx_v - 6] = x
        return out

    def pin_to_canonical_joints(self, x: np.ndarray) -> np.ndarray:
        """(..., 12) Pinocchio's joint order -> (..., 12) canonical order."""
        x = self.check_joint_vector(x)
        return x[..., self._pin_idx_v - 6]

    # ----------------------------------------------------- state conversions
    def mujoco_to_pin_state(
        self, qpos: np.ndarray, qvel: np.ndarray, layout: MujocoLayout | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """One robot's MuJoCo state -> Pinocchio's ``(q (19,), v (18,))``.

        Args:
            qpos: (19,) MuJoCo qpos: trunk position (world) [m], quaternion (w,x,y,z),
                joints in MuJoCo's order.
            qvel: (18,) MuJoCo qvel: trunk linear velocity in the WORLD frame [m/s],
                angular velocity in the trunk frame [rad/s], joint velocities.
            layout: the model's :class:`MujocoLayout` (default: that of
                :meth:`mujoco_model`).

        Returns:
            ``q``: position, quaternion (x,y,z,w), joints in Pinocchio's order;
            ``v``: linear velocity in the LOCAL trunk frame, angular velocity (local),
            joint velocities in Pinocchio's order.
        """
        layout = layout or self.mujoco_layout
        qpos = np.asarray(qpos, dtype=np.float64)
        qvel = np.asarray(qvel, dtype=np.float64)
        if qpos.shape != (19,) or qvel.shape != (18,):
            raise InputError(
                f"expected qpos (19,) and qvel (18,) of one robot; got {qpos.shape}, {qvel.shape}"
            )
        quat = qpos[3:7]
        R = quat_to_rotmat_wxyz(quat / np.linalg.norm(quat))
        q = np.empty(19)
        q[0:3] = qpos[0:3]
        q[3:7] = quat_wxyz_to_xyzw(quat)
        q[self._pin_idx_q] = qpos[layout.qpos_joints]
        v = np.empty(18)
        v[0:3] = R.T @ qvel[0:3]
        v[3:6] = qvel[3:6]
        v[self._pin_idx_v] = qvel[layout.qvel_joints]
        return q, v

    def pin_to_mujoco_state(
        self, q: np.ndarray, v: np.ndarray, layout: MujocoLayout | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Inverse of :meth:`mujoco_to_pin_state`."""
        layout = layout or self.mujoco_layout
        q = np.asarray(q, dtype=np.float64)
        v = np.asarray(v, dtype=np.float64)
        if q.shape != (19,) or v.shape != (18,):
            raise InputError(f"expected q (19,) and v (18,); got {q.shape}, {v.shape}")
        quat = quat_xyzw_to_wxyz(q[3:7])
        R = quat_to_rotmat_wxyz(quat / np.linalg.norm(quat))
        qpos = np.empty(19)
        qpos[0:3] = q[0:3]
        qpos[3:7] = quat
        qpos[layout.qpos_joints] = q[self._pin_idx_q]
        qvel = np.empty(18)
        qvel[0:3] = R @ v[0:3]
        qvel[3:6] = v[3:6]
        qvel[layout.qvel_joints] = v[self._pin_idx_v]
        return qpos, qvel

    def pin_state_from_canonical(
        self,
        base_pos_world: np.ndarray,
        quat_wxyz: np.ndarray,
        joint_pos: np.ndarray,
        base_lin_vel_body: np.ndarray,
        base_ang_vel_body: np.ndarray,
        joint_vel: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Pinocchio ``(q, v)`` from canonical-order parts (velocities in the trunk frame)."""
        q = np.empty(19)
        q[0:3] = base_pos_world
        q[3:7] = quat_wxyz_to_xyzw(np.asarray(quat_wxyz, dtype=np.float64))
        q[self._pin_idx_q] = self.check_joint_vector(joint_pos, "joint_pos")
        v = np.empty(18)
        v[0:3] = base_lin_vel_body
        v[3:6] = base_ang_vel_body
        v[self._pin_idx_v] = self.check_joint_vector(joint_vel, "joint_vel")
        return q, v

    # ------------------------------------------------------------- MuJoCo
    def mujoco_spec(
        self,
        floor: str = "plane",
        hfield_shape: tuple[int, int] | None = None,
        hfield_size: tuple[float, float, float, float] | None = None,
        timestep: float = 0.005,
        friction_cone: str = DEFAULT_FRICTION_CONE,
    ) -> mujoco.MjSpec:
        """A MuJoCo spec of the robot built from the same URDF as :attr:`pin_model`.

        The trunk gets a free joint; every actuated joint a position actuator with
        ``Kp``/``Kd`` (``tau = kp (q* - q) - kd dq``, clipped to the URDF effort);
        collisions keep the URDF's primitives of trunk, hips, thighs, calves and feet
        (rotor, IMU and camera boxes do not collide); sensors (see
        :attr:`MujocoLayout.sensors`): ``gyro``, ``accel`` (IMU site, trunk frame),
        ``trunk_quat`` (w,x,y,z), ``trunk_pos``, ``trunk_linvel_world``,
        ``joint_torque`` (12, canonical),
        ``foot_touch`` (4) [N], ``foot_pos`` (4x3, foot sphere centres, world),
        ``thigh_touch`` / ``calf_touch`` (4 each), ``trunk_touch``.

        Args:
            floor: ``"plane"`` (flat ground at z = 0), ``"hfield"`` (a height field
                named ``terrain`` of ``hfield_shape`` (nrow, ncol) and MuJoCo
                ``hfield_size`` (x half, y half, z top, z bottom); its data are set
                after compiling), or ``"none"``.
            timestep: physics step [s].
            friction_cone: a name of :data:`FRICTION_CONES`.
        """
        if friction_cone not in FRICTION_CONES:
            raise ConfigError(
                f"friction_cone: expected one of {list(FRICTION_CONES)}, got {friction_cone!r}"
            )
        spec = mujoco.MjSpec.from_string(self.urdf_xml)
        spec.modelname = self.name
        spec.option.timestep = timestep
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        spec.option.cone = FRICTION_CONES[friction_cone]
        spec.compiler.fusestatic = True
        trunk = spec.body(self.trunk_name)
        trunk.add_freejoint(name="root")

        keep_collision = {self.trunk_name, *self.foot_names}
        keep_collision |= {f"{leg}_{k}" for leg in LEG_NAMES for k in JOINT_KINDS}
        for geom in list(spec.geoms):
            if geom.parent.name not in keep_collision:
                spec.delete(geom)
        for geom in spec.geoms:
            geom.condim = 3
            geom.rgba = [0.6, 0.65, 0.75, 1.0]
        # Feet: the contact points; sites around them for touch and position sensors.
        for leg, foot in zip(LEG_NAMES, self.foot_names):
            fb = spec.body(foot)
            fb.add_site(name=f"{leg}_foot", size=[self.foot_radius * 1.25, 0, 0])
            for kind in ("thigh", "calf"):
                body = spec.body(f"{leg}_{kind}")
                box = [g for g in body.geoms if g.type == mujoco.mjtGeom.mjGEOM_BOX][0]
                size = np.asarray(box.size) + 0.005
                body.add_site(
                    name=f"{leg}_{kind}_touch",
                    type=mujoco.mjtGeom.mjGEOM_BOX,
                    size=size,
                    pos=box.pos,
                    quat=box.quat,
                )
        for g in spec.geoms:
            if g.parent.name in self.foot_names:
                g.rgba = [0.1, 0.1, 0.1, 1.0]
                g.name = f"{g.parent.name}_sphere"
        tbox = [g for g in trunk.geoms if g.type == mujoco.mjtGeom.mjGEOM_BOX][0]
        trunk.add_site(
            name="trunk_touch",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=np.asarray(tbox.size) + 0.01,
            pos=tbox.pos,
        )
        imu = spec.body("imu_link") if spec.body("imu_link") is not None else trunk
        imu.add_site(name="imu")

        for jname in self.joint_names:
            # Hard joint stops. MuJoCo's default soft limit (solref 0.02) let a calf
            # straighten 0.19-0.27 rad past its URDF range under 13-18 N m, and
            # training found a gait leaning on that spring; (0.01, 1) is the stiffest
            # time constant stable at dt 0.005 (2 dt) and with solimp (0.95, 0.99)
            # the overshoot at 18 N m is 0.013 rad.
            joint = spec.joint(jname)
            joint.solref_limit = JOINT_LIMIT_SOLREF
            joint.solimp_limit = JOINT_LIMIT_SOLIMP
            j = self.joint_names.index(jname)
            if self.params.armature is not None:
                joint.armature = self.params.armature[j]
            act = spec.add_actuator(
                name=jname.replace("_joint", ""),
                target=jname,
                trntype=mujoco.mjtTrn.mjTRN_JOINT,
            )
            s = self.params.motor_strength  # the motors deliver s x the PD law's torque
            act.set_to_position(kp=self.kp * s, kv=self.kd * s)
            limit = float(self.torque_limits[self.joint_names.index(jname)])
            act.forcelimited = True
            act.forcerange = [-limit, limit]

        S = mujoco.mjtSensor
        O = mujoco.mjtObj

        def add(name, stype, objtype, objname):
            spec.add_sensor(name=name, type=stype, objtype=objtype, objname=objname)

        add("gyro", S.mjSENS_GYRO, O.mjOBJ_SITE, "imu")
        add("accel", S.mjSENS_ACCELEROMETER, O.mjOBJ_SITE, "imu")
        # XBODY: the trunk's own frame (BODY would be its inertial frame).
        add("trunk_quat", S.mjSENS_FRAMEQUAT, O.mjOBJ_XBODY, self.trunk_name)
        add("trunk_pos", S.mjSENS_FRAMEPOS, O.mjOBJ_XBODY, self.trunk_name)
        add("trunk_linvel_world", S.mjSENS_FRAMELINVEL, O.mjOBJ_XBODY, self.trunk_name)
        for jname in self.joint_names:
            add(f"tau_{jname}", S.mjSENS_ACTUATORFRC, O.mjOBJ_ACTUATOR, jname.replace("_joint", ""))
        for leg in LEG_NAMES:
            add(f"touch_{leg}_foot", S.mjSENS_TOUCH, O.mjOBJ_SITE, f"{leg}_foot")
        for leg in LEG_NAMES:
            add(f"pos_{leg}_foot", S.mjSENS_FRAMEPOS, O.mjOBJ_SITE, f"{leg}_foot")
        for kind in ("thigh", "calf"):
            for leg in LEG_NAMES:
                add(f"touch_{leg}_{kind}", S.mjSENS_TOUCH, O.mjOBJ_SITE, f"{leg}_{kind}_touch")
        add("touch_trunk", S.mjSENS_TOUCH, O.mjOBJ_SITE, "trunk_touch")

        if floor == "plane":
            spec.worldbody.add_geom(
                name="floor",
                type=mujoco.mjtGeom.mjGEOM_PLANE,
                size=[0, 0, 0.05],
                rgba=[0.5, 0.55, 0.5, 1],
            )
        elif floor == "hfield":
            if hfield_shape is None or hfield_size is None:
                raise InputError("floor='hfield' needs hfield_shape and hfield_size")
            nrow, ncol = hfield_shape
            spec.add_hfield(
                name="terrain",
                nrow=nrow,
                ncol=ncol,
                size=list(hfield_size),
                userdata=[0.5] * (nrow * ncol),
            )
            spec.worldbody.add_geom(
                name="floor",
                type=mujoco.mjtGeom.mjGEOM_HFIELD,
                hfieldname="terrain",
                rgba=[0.5, 0.55, 0.5, 1],
            )
        elif floor != "none":
            raise InputError(f"floor: expected 'plane', 'hfield' or 'none'; got {floor!r}")
        spec.worldbody.add_light(pos=[0, 0, 3], dir=[0, 0, -1])
        return spec

    def mujoco_model(self, **kwargs) -> mujoco.MjModel:
        """Compile :meth:`mujoco_spec` (same keyword arguments)."""
        return self.mujoco_spec(**kwargs).compile()

    @functools.cached_property
    def mujoco_layout(self) -> MujocoLayout:
        """Index layout of :meth:`mujoco_model` (identical for every floor option)."""
        return mujoco_layout(self, self.mujoco_model(floor="none"))

    def default_mujoco_qpos(self, layout: MujocoLayout | None = None) -> np.ndarray:
        """(19,) standing qpos: trunk at ``trunk_height``, upright, default joints."""
        layout = layout or self.mujoco_layout
        qpos = np.zeros(19)
        qpos[2] = self.trunk_height + 0.02
        qpos[3] = 1.0
        qpos[layout.qpos_joints] = self.default_joint_pos
        return qpos

    # ------------------------------------------------------------- summary
    def summary(self) -> str:
        """Human-readable model summary (masses, joints, limits, engine versions)."""
        pm = self.pin_model
        lines = [
            f"robot {self.name}: {self.urdf_path}",
            f"  total mass {self.total_mass:.3f} kg, trunk height {self.trunk_height:.2f} m, "
            f"Kp {self.kp:g}, Kd {self.kd:g}",
            f"  pinocchio {pin.__version__}: nq={pm.nq} nv={pm.nv}; mujoco {mujoco.__version__}",
            "  joint                 default  lower    upper    torque  vel",
        ]
        for i, n in enumerate(self.joint_names):
            lo, hi = self.joint_limits[i]
            lines.append(
                f"  {n:20s} {self.default_joint_pos[i]:+7.3f} {lo:+7.3f} {hi:+7.3f} "
                f"{self.torque_limits[i]:7.2f} {self.velocity_limits[i]:6.2f}"
            )
        masses = [(pm.names[j], pm.inertias[j].mass) for j in range(1, pm.njoints)]
        lines.append("  body masses (Pinocchio joints' bodies, fixed links merged):")
        lines += [f"    {n:20s} {m:.4f} kg" for n, m in masses]
        return "\n".join(lines)


def mujoco_layout(robot: RobotModel, model: mujoco.MjModel) -> MujocoLayout:
    """Find the canonical-order indices of a compiled single-robot MuJoCo model."""
    qpos = np.array([model.jnt_qposadr[model.joint(n).id] for n in robot.joint_names])
    qvel = np.array([model.jnt_dofadr[model.joint(n).id] for n in robot.joint_names])
    acts = np.array([model.actuator(n.replace("_joint", "")).id for n in robot.joint_names])
    sensors: dict[str, slice] = {}
    for i in range(model.nsensor):
        s = model.sensor(i)
        adr, dim = int(model.sensor_adr[i]), int(model.sensor_dim[i])
        sensors[s.name] = slice(adr, adr + dim)

    def group(prefix_names: list[str]) -> slice:
        sl = [sensors[n] for n in prefix_names]
        start, stop = sl[0].start, sl[-1].stop
        if stop - start != sum(s.stop - s.start for s in sl):
            raise RobotModelError(f"sensors {prefix_names} are not contiguous")
        return slice(start, stop)

    sensors["joint_torque"] = group([f"tau_{n}" for n in robot.joint_names])
    sensors["foot_touch"] = group([f"touch_{leg}_foot" for leg in LEG_NAMES])
    sensors["foot_pos"] = group([f"pos_{leg}_foot" for leg in LEG_NAMES])
    sensors["thigh_touch"] = group([f"touch_{leg}_thigh" for leg in LEG_NAMES])
    sensors["calf_touch"] = group([f"touch_{leg}_calf" for leg in LEG_NAMES])
    feet = []
    for foot in robot.foot_names:
        try:
            feet.append(model.geom(f"{foot}_sphere").id)
        except KeyError as exc:
            raise RobotModelError(f"model has no foot sphere geom {foot}_sphere") from exc
    return MujocoLayout(
        qpos_joints=qpos,
        qvel_joints=qvel,
        actuators=acts,
        trunk_body=model.body(robot.trunk_name).id,
        foot_geoms=np.array(feet),
        sensors=sensors,
    )


def _default_pose(spec: RobotSpec, joint_names: tuple[str, ...]) -> np.ndarray:
    pose = np.empty(len(joint_names))
    for i, n in enumerate(joint_names):
        leg, kind = n.split("_")[0], n.split("_")[1]
        if kind == "hip":
            pose[i] = spec.default_joint_pos["hip_left" if leg[1] == "L" else "hip_right"]
        elif kind == "thigh":
            pose[i] = spec.default_joint_pos["thigh_front" if leg[0] == "F" else "thigh_rear"]
        else:
            pose[i] = spec.default_joint_pos["calf"]
    return pose


@functools.cache
def load_robot(name: str = "go1", params: RobotParams | None = None) -> RobotModel:
    """Load a robot of :data:`ROBOTS` (cached: the model is immutable and shared).

    Args:
        name: a key of :data:`ROBOTS`.
        params: the robot's physical parameters beyond its URDF
            (:class:`~hybrid_hac.robot_params.RobotParams`: trunk mass and centre of
            mass, payload, joint damping, friction and armature, motor strength, IMU
            position, foot radius), written into the model both engines load;
            ``None``: the URDF's robot.

    Raises:
        RobotModelError: unknown name (the message lists the available robots), or
            example-robot-data is missing.
        ConfigError: parameters the URDF cannot take (named).
    """
    if name not in ROBOTS:
        raise RobotModelError(
            f"unknown robot {name!r}; available robots: {', '.join(available_robots())}"
        )
    spec = ROBOTS[name]
    urdf_path = robots_dir() / spec.urdf
    if not urdf_path.is_file():
        raise RobotModelError(f"URDF of {name!r} not found at {urdf_path}")
    params = params or RobotParams()
    joint_names = _canonical_joint_names()
    foot_names = tuple(f"{leg}_foot" for leg in LEG_NAMES)
    xml = _clean_urdf(urdf_path.read_text(), spec)
    if not params.is_nominal:
        xml = apply_to_urdf(xml, params, joint_names, spec.trunk_link, foot_names)
    pm = pin.buildModelFromXML(xml, pin.JointModelFreeFlyer())
    missing = [n for n in joint_names if not pm.existJointName(n)]
    if missing:
        raise RobotModelError(f"URDF of {name!r} lacks joints {missing}")
    jids = [pm.getJointId(n) for n in joint_names]
    idx_q = np.array([pm.joints[j].idx_q for j in jids])
    idx_v = np.array([pm.joints[j].idx_v for j in jids])
    if params.armature is not None:  # not a URDF quantity: set in each engine
        armature = np.array(pm.armature)
        armature[idx_v] = params.armature
        pm.armature = armature
    # Pinocchio's leg order, as canonical leg indices.
    leg_first_v = [int(idx_v[3 * i]) for i in range(4)]
    pin_leg_perm = np.argsort(leg_first_v)

    urdf = ET.fromstring(xml)
    by_name = {j.get("name"): j for j in urdf.findall("joint")}
    effort, vel, lo, hi = [], [], [], []
    for n in joint_names:
        lim = by_name[n].find("limit")
        effort.append(float(lim.get("effort")))
        vel.append(float(lim.get("velocity")))
        lo.append(float(lim.get("lower")))
        hi.append(float(lim.get("upper")))
    for f in foot_names:
        if not pm.existFrame(f):
            raise RobotModelError(f"URDF of {name!r} lacks foot link {f}")
    radii = []
    for link in urdf.findall("link"):
        if link.get("name") in foot_names:
            sph = link.find("collision/geometry/sphere")
            radii.append(float(sph.get("radius")))
    foot_radius = spec.foot_radius if params.foot_radius is None else params.foot_radius
    if not np.allclose(radii, foot_radius):
        raise RobotModelError(f"foot radii {radii} differ from the expected {foot_radius}")

    return RobotModel(
        name=name,
        spec=spec,
        joint_names=joint_names,
        foot_names=foot_names,
        trunk_name=spec.trunk_link,
        default_joint_pos=_default_pose(spec, joint_names),
        kp=spec.kp,
        kd=spec.kd,
        torque_limits=np.array(effort),
        joint_limits=np.stack([lo, hi], axis=1),
        velocity_limits=np.array(vel),
        joint_damping=np.asarray(pm.damping)[idx_v].copy(),
        joint_friction=np.asarray(pm.friction)[idx_v].copy(),
        total_mass=float(pin.computeTotalMass(pm)),
        trunk_height=spec.trunk_height,
        foot_radius=foot_radius,
        urdf_path=urdf_path,
        urdf_xml=xml,
        pin_model=pm,
        params=params,
        _pin_idx_q=idx_q,
        _pin_idx_v=idx_v,
        _pin_leg_perm=pin_leg_perm,
    )
