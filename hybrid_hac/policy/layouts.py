"""Observation layouts and the functions that build them (paper Section III-A).

Policy observation ``o_t = [s_t, c_t, a_{t-1}]`` with
``s_t = [omega, g, q_t, dq_t, q_{t-1}, dq_{t-1}, sin(2 pi f t), cos(2 pi f t)]``
(joint positions relative to the standing pose), 71 numbers for 12 joints; the policy
sees the last ``H`` of them (the paper: 10). Privileged (critic) observation
``o^p_t = [o_t, v_t, d_t, f^H_t, h_t]``. The high level's ``o'_t`` (paper Section
III-B) and its privileged observation are here too (:func:`high_level_layout`).

A :class:`ObsLayout` names every slice; networks, checkpoints and exporters refer to
it, and :meth:`ObsLayout.signature` is the string a checkpoint stores so that a
checkpoint built for another layout is refused with the difference named.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from hybrid_hac.errors import ConfigError
from hybrid_hac.robot_params import NUM_JOINTS

__all__ = [
    "ACTUATOR_PARAMS",
    "FORCE_INPUTS",
    "PRIVILEGED_PARAMS",
    "ObsLayout",
    "build_critic_obs",
    "build_policy_obs",
    "critic_layout",
    "high_level_critic_layout",
    "high_level_layout",
    "high_level_observation",
    "layout_difference",
    "policy_layout",
    "proprio_part",
    "signature_size",
]

PRIVILEGED_PARAMS: tuple[str, ...] = (
    "friction",
    "restitution",
    "trunk_mass_delta",
    "com_x",
    "com_y",
    "com_z",
    "inertia_scale",
    "kp_factor",
    "kd_factor",
    "motor_strength",
    "action_delay",
)
"""The environment properties d_t, in order (see :mod:`hybrid_hac.sim.randomization`)."""

ACTUATOR_PARAMS: tuple[str, ...] = (
    "joint_damping",
    "joint_friction",
    "armature",
    "imu_x",
    "imu_y",
    "imu_z",
    "imu_roll",
    "imu_pitch",
)
"""The real-actuator properties that follow d_t when actuator randomization is on
(:class:`hybrid_hac.sim.config.ActuatorRandConfig`): each robot's joint damping [N m
s/rad], Coulomb friction [N m] and armature [kg m^2] before the per-joint spread, the
IMU's position offset [m] and mounting tilt [rad]."""


@dataclass(frozen=True)
class ObsLayout:
    """Named, contiguous parts of a flat observation vector.

    Attributes:
        name: ``"policy"`` or ``"critic"`` (or a stage-specific name).
        parts: ``((part name, size), ...)`` in order.
    """

    name: str
    parts: tuple[tuple[str, int], ...]

    @property
    def size(self) -> int:
        """Total length."""
        return sum(n for _, n in self.parts)

    def slice(self, part: str) -> slice:
        """Slice of ``part`` in the flat vector."""
        start = 0
        for name, n in self.parts:
            if name == part:
                return slice(start, start + n)
            start += n
        raise KeyError(f"{self.name} layout has no part {part!r}; parts: {self.names}")

    @property
    def names(self) -> tuple[str, ...]:
        """Part names in order."""
        return tuple(n for n, _ in self.parts)

    def signature(self) -> str:
        """A stable text description: ``name:part=size,...`` (stored in checkpoints)."""
        return f"{self.name}:" + ",".join(f"{n}={s}" for n, s in self.parts)

    def digest(self) -> str:
        """Short hash of :meth:`signature`."""
        return hashlib.sha1(self.signature().encode()).hexdigest()[:12]

    @classmethod
    def from_signature(cls, signature: str) -> ObsLayout:
        """The layout a :meth:`signature` string describes."""
        name, _, rest = signature.partition(":")
        parts = []
        for item in filter(None, rest.split(",")):
            part, _, size = item.partition("=")
            parts.append((part, int(size)))
        return cls(name, tuple(parts))

    def to_dict(self) -> dict:
        """Plain form for JSON metadata."""
        return {"name": self.name, "parts": [[n, s] for n, s in self.parts]}


def signature_size(signature: str) -> int:
    """Total length of the layout an :meth:`ObsLayout.signature` describes."""
    _, _, rest = signature.partition(":")
    return sum(int(item.partition("=")[2]) for item in filter(None, rest.split(",")))


def layout_difference(expected: str, found: str) -> str:
    """Human-readable difference between two :meth:`ObsLayout.signature` strings."""
    if expected == found:
        return ""

    def parse(sig: str) -> tuple[str, list[tuple[str, int]]]:
        name, _, rest = sig.partition(":")
        parts = []
        for item in filter(None, rest.split(",")):
            n, _, s = item.partition("=")
            parts.append((n, int(s)))
        return name, parts

    en, ep = parse(expected)
    fn, fp = parse(found)
    out = []
    if en != fn:
        out.append(f"layout name {fn!r} != {en!r}")
    ed, fd = dict(ep), dict(fp)
    for n, s in ep:
        if n not in fd:
            out.append(f"missing part {n!r} (size {s})")
        elif fd[n] != s:
            out.append(f"part {n!r} has size {fd[n]}, expected {s}")
    for n, s in fp:
        if n not in ed:
            out.append(f"unexpected part {n!r} (size {s})")
    if not out:
        out.append(f"part order differs: {[n for n, _ in fp]} vs expected {[n for n, _ in ep]}")
    return "; ".join(out)


def policy_layout(num_joints: int = NUM_JOINTS) -> ObsLayout:
    """Layout of o_t (71 numbers for 12 joints)."""
    j = num_joints
    return ObsLayout(
        "policy",
        (
            ("ang_vel", 3),
            ("gravity", 3),
            ("joint_pos", j),
            ("joint_vel", j),
            ("joint_pos_prev", j),
            ("joint_vel_prev", j),
            ("clock", 2),
            ("command", 3),
            ("last_action", j),
        ),
    )


def critic_layout(
    num_joints: int = NUM_JOINTS,
    history_length: int = 10,
    num_height_samples: int = 77,
    actuator_params: bool = False,
) -> ObsLayout:
    """Layout of the privileged observation [o_t, v_t, d_t, f^H_t, h_t].

    ``history_length``: H of f^H_t, the external-force entries
    (``EnvConfig.force_history_steps``).

    ``actuator_params``: d_t also holds :data:`ACTUATOR_PARAMS` (a part of its own,
    ``actuator_params``, after ``env_params``; absent otherwise, so that the layout of
    a run without actuator randomization is the paper's).
    """
    extra = (("actuator_params", len(ACTUATOR_PARAMS)),) if actuator_params else ()
    return ObsLayout(
        "critic",
        (
            *policy_layout(num_joints).parts,
            ("base_lin_vel", 3),
            ("env_params", len(PRIVILEGED_PARAMS)),
            *extra,
            ("force_history", 3 * history_length),
            ("height_scan", num_height_samples),
        ),
    )


def build_policy_obs(
    ang_vel: np.ndarray,
    gravity: np.ndarray,
    joint_pos_rel: np.ndarray,
    joint_vel: np.ndarray,
    joint_pos_rel_prev: np.ndarray,
    joint_vel_prev: np.ndarray,
    phase_time: np.ndarray,
    clock_frequency: float,
    command: np.ndarray,
    last_action: np.ndarray,
) -> np.ndarray:
    """o_t, ``[N, 71]`` (float32).

    Args:
        ang_vel: [N, 3] trunk angular velocity, trunk frame [rad/s].
        gravity: [N, 3] unit gravity direction in the trunk frame.
        joint_pos_rel: [N, 12] q - q_default [rad]; ``*_prev`` one policy step ago.
        joint_vel: [N, 12] [rad/s].
        phase_time: [N] time for the clock [s].
        clock_frequency: f [Hz].
        command: [N, 3] [vx, vy, wz].
        last_action: [N, 12] a_{t-1}.
    """
    phase = 2 * np.pi * clock_frequency * phase_time
    return np.concatenate(
        [
            ang_vel,
            gravity,
            joint_pos_rel,
            joint_vel,
            joint_pos_rel_prev,
            joint_vel_prev,
            np.sin(phase)[:, None],
            np.cos(phase)[:, None],
            command,
            last_action,
        ],
        axis=-1,
    ).astype(np.float32)


def build_critic_obs(
    policy_obs_clean: np.ndarray,
    base_lin_vel_body: np.ndarray,
    env_params: np.ndarray,
    force_history_body: np.ndarray,
    height_scan: np.ndarray,
) -> np.ndarray:
    """The privileged observation ``[N, 71 + 3 + P + 3 H + 77]`` (float32).

    Args:
        policy_obs_clean: [N, 71] o_t without sensor noise.
        base_lin_vel_body: [N, 3] v_t, trunk frame [m/s].
        env_params: [N, P] d_t in :data:`PRIVILEGED_PARAMS` order (P = 11), followed
            by :data:`ACTUATOR_PARAMS` when actuator randomization is on (P = 19).
        force_history_body: [N, H, 3] external force, trunk frame [N], oldest first.
        height_scan: [N, K] trunk height minus terrain height at the scan points [m].
    """
    n = policy_obs_clean.shape[0]
    return np.concatenate(
        [
            policy_obs_clean,
            base_lin_vel_body,
            env_params,
            force_history_body.reshape(n, -1),
            height_scan,
        ],
        axis=-1,
    ).astype(np.float32)


# ----------------------------------------------------------------------------------
# The high level (stage two): o'_t and its privileged observation
# ----------------------------------------------------------------------------------


def proprio_part(num_joints: int = NUM_JOINTS) -> slice:
    """Slice of s_t inside o_t (everything before the command)."""
    lay = policy_layout(num_joints)
    return slice(0, lay.slice("command").start)


FORCE_INPUTS: tuple[str, ...] = ("latent", "observer")
"""Where the high level reads the external force: ``"latent"`` (the paper: only the
frozen encoder's latent and force head) or ``"observer"`` (also the model-based
observer's estimate, part ``force_observer``)."""


def high_level_layout(
    latent_size: int,
    conditioned: bool = False,
    num_joints: int = NUM_JOINTS,
    force_input: str = "latent",
) -> ObsLayout:
    """Layout of o'_t (plus ``force_observer`` [N] when ``force_input="observer"`` and
    ``impedance`` = [alpha, beta] when ``conditioned``)."""
    if force_input not in FORCE_INPUTS:
        raise ConfigError(f"force_input: expected one of {FORCE_INPUTS}, got {force_input!r}")
    parts = [
        ("proprio", proprio_part(num_joints).stop),
        ("command", 3),
        ("latent_prev", latent_size),
        ("residual_prev", 3),
        ("last_action", num_joints),
    ]
    if force_input == "observer":
        parts.append(("force_observer", 3))
    if conditioned:
        parts.append(("impedance", 2))
    return ObsLayout("high_level", tuple(parts))


def high_level_critic_layout(
    latent_size: int,
    conditioned: bool = False,
    num_joints: int = NUM_JOINTS,
    history_length: int = 10,
    num_height_samples: int = 77,
    force_input: str = "latent",
    actuator_params: bool = False,
) -> ObsLayout:
    """Layout of the high level's privileged observation: o'_t followed by the low
    level's privileged parts (everything from ``base_lin_vel`` on, ``actuator_params``
    included when the environment randomizes the actuators)."""
    low_crit = critic_layout(num_joints, history_length, num_height_samples, actuator_params)
    start = low_crit.names.index("base_lin_vel")
    extra = list(low_crit.parts[start:])
    return ObsLayout(
        "high_level_critic",
        (*high_level_layout(latent_size, conditioned, num_joints, force_input).parts, *extra),
    )


def high_level_observation(
    policy_obs: np.ndarray,
    command: np.ndarray,
    latent_prev: np.ndarray,
    residual_prev: np.ndarray,
    last_action: np.ndarray,
    impedance: np.ndarray | None = None,
    force_observer: np.ndarray | None = None,
) -> np.ndarray:
    """o'_t ``[N, D]`` (float32), in :func:`high_level_layout` order.

    Args:
        policy_obs: [N, 71] the low-level observation o_t (its first 56 numbers, s_t,
            are used; the command slot is not).
        command: [N, 3] the user's command c_t.
        latent_prev: [N, L] l_{t-1} of the frozen low-level encoder.
        residual_prev: [N, 3] a'_{t-1}.
        last_action: [N, 12] a_{t-1}.
        impedance: [N, 2] (alpha, beta) for the conditioned policy, else None.
        force_observer: [N, 3] the observer's trunk-frame force [N] (zero while it is
            not healthy) for a ``force_input="observer"`` policy, else None.
    """
    parts = [policy_obs[:, proprio_part()], command, latent_prev, residual_prev, last_action]
    if force_observer is not None:
        parts.append(force_observer)
    if impedance is not None:
        parts.append(impedance)
    return np.concatenate(parts, axis=1).astype(np.float32)
