"""Typed, frozen configuration of the locomotion environment.

Defaults follow the HAC-LOCO paper (Tables I and III, Section III-C); where the
paper is silent the choice is legged_gym's and is said so in the field's docstring.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from hybrid_hac.errors import ConfigError
from hybrid_hac.robot_params import NUM_JOINTS

__all__ = [
    "ActuatorRandConfig",
    "CommandConfig",
    "DisturbanceConfig",
    "DomainRandConfig",
    "EnvConfig",
    "NoiseConfig",
    "RecoveryConfig",
    "RewardConfig",
    "TerrainConfig",
]

TERRAIN_TYPES: tuple[str, ...] = (
    "flat",
    "smooth_slope",
    "rough_slope",
    "stairs_up",
    "stairs_down",
    "discrete",
)


@dataclass(frozen=True)
class RewardConfig:
    """Weights of the reward terms (paper Table I) and their parameters.

    Every weight multiplies one term of :mod:`hybrid_hac.sim.rewards`; the weighted
    sum is multiplied by the policy period ``dt`` (0.02 s), as in legged_gym, whose
    weight scale the paper's table uses.

    Attributes:
        tracking_lin_vel: exp(-|v*_xy - v_xy|^2 / sigma), body frame.
        tracking_ang_vel: exp(-(w*_z - w_z)^2 / sigma).
        lin_vel_z: v_z^2 (body frame).
        ang_vel_xy: |w_xy|^2.
        orientation: g_x^2 + g_y^2 of the projected gravity.
        base_height: exp(-(h* - h)^2 / 0.01), h above the terrain under the trunk.
        joint_acc: |(dq_{t-1} - dq_t) / dt|^2.
        joint_torque: |tau|^2 (mean over the physics steps of the policy step).
        power_distribution: sum over hip/thigh/calf of the variance over legs of tau dq.
        action_rate_1: |q*_{t-1} - q*_t|^2 of the joint targets [rad].
        action_rate_2: |q*_{t-2} - 2 q*_{t-1} + q*_t|^2.
        collision: number of thighs and calves in contact (the robot's undesired
            contacts; legged_gym's "collision" term).
        feet_air_time: sum over feet landing this step of min(t_air - air_time_target, 0),
            zero when the command is below ``min_command``.
        feet_swing_height: sum over the feet that are in the air during their swing
            phase of exp(-(z_f - p_d)^2 / sigma), p_d the foot height of the trot the
            policy's clock encodes (:func:`hybrid_hac.sim.rewards.clock_swing_target`:
            ``swing_height`` at mid-swing). An earlier form scored all four feet
            against p_d = 0 in stance (sigma 0.002): standing then earns 67 % of the
            term, and a run of 6.4 M samples stood still; paying only lifted feet in
            their swing phase rewards stepping with the clock and still pays a foot
            held up no more than a stepping one.
        stable_stride: V(beta) / E(beta) of the duty factors of the four legs. The
            paper lists weight +1.0 for a quantity that is smallest for an even gait;
            it is applied here as a penalty (-1.0).
        tracking_sigma: the 0.25 of the tracking terms [m^2/s^2].
        base_height_target: h* [m]; ``None`` takes the robot's nominal height.
        air_time_target: [s]; ``None`` (default) takes the clock gait's swing time,
            half the clock period (0.2 s at 2.5 Hz). Table I lists 0.4 s, but with the
            paper's 2.5 Hz clock a gait that follows the clock swings each foot for
            0.2 s, and a 0.4 s target charges every one of its ten touch-downs a
            second 0.2 (-2 per second, twice the tracking reward's maximum): a first
            run trained a step-avoiding, three-legged gait under it. Set 0.4 for the
            paper's number.
        swing_height: peak swing-foot height of the clock gait above the terrain [m].
        swing_height_sigma: sigma of the swing-height term [m^2] (Table I: 0.02).
        gait_offsets: phase offsets of FR, FL, RR, RL in the clock gait [cycles]
            (trot: the diagonal pairs half a cycle apart).
        duty_factor_tau: time constant of the duty-factor moving average [s] (one
            gait cycle at 2.5 Hz).
        min_command: command norm under which air time is not rewarded [m/s].
        high_level_sigma_inv: the high-level stage's tracking exponent factor (4 in
            exp(-4 |v^d + a' - v|^2)).
        compliance: weight of the resistance-compliance reward (high level only). The
            paper gives none. 20: stage two (beta = 10, observer input, 2 M samples)
            measured on the compliance experiment a slope of 0.61, 0.74 and 0.94 of
            the law's at weights 1, 5 and 20; at the lower weights PPO trades the law
            for slowing the robot down (-0.44 m/s at no force), which the frozen low
            level's survival under the training's 50 N forces rewards.
        step_reward_floor: lower bound of one robot's reward in one policy step
            (after the dt scaling; -1 is a rate of -50 per second, twice the most
            negative 0.1 % of a trained policy's steps), and the reward of a step whose
            terms are not finite. Training runs showed rare steps in which the contact
            solver flings a joint or the trunk (joint speeds of 1e3 rad/s, trunk roll
            rates of 100 rad/s) costing up to -1e3 in one step, so that the
            power-distribution term averaged -2.4 per second against +0.5 of velocity
            tracking and the critic's loss was 8e3. ``None``: no bound.
    """

    tracking_lin_vel: float = 1.0
    tracking_ang_vel: float = 0.5
    lin_vel_z: float = -2.0
    ang_vel_xy: float = -0.05
    orientation: float = -1.0
    base_height: float = 0.5
    joint_acc: float = -2.5e-7
    joint_torque: float = -1e-4
    power_distribution: float = -1e-10
    action_rate_1: float = -0.01
    action_rate_2: float = -0.01
    collision: float = -0.2
    feet_air_time: float = 1.0
    feet_swing_height: float = 0.3
    stable_stride: float = -1.0
    tracking_sigma: float = 0.25
    base_height_target: float | None = None
    air_time_target: float | None = None
    swing_height: float = 0.08
    swing_height_sigma: float = 0.02
    gait_offsets: tuple[float, float, float, float] = (0.0, 0.5, 0.5, 0.0)
    duty_factor_tau: float = 0.4
    min_command: float = 0.1
    high_level_sigma_inv: float = 4.0
    compliance: float = 20.0
    step_reward_floor: float | None = -1.0


@dataclass(frozen=True)
class CommandConfig:
    """Velocity commands c = [vx, vy, wz] in the trunk frame (the tracking rewards
    compare them with the trunk-frame velocity).

    Attributes:
        vx_range: [m/s] maximum range (paper: [-2, 2]).
        vy_range: [m/s] (paper: [-1, 1]).
        wz_range: [rad/s] (paper: [-2, 2]).
        initial_vx: half-width of the vx range enabled at the start of the curriculum.
        initial_wz: half-width of the wz range enabled at the start.
        num_bins_vx: bins of the (vx, wz) curriculum grid along vx.
        num_bins_wz: bins along wz.
        curriculum: grid-adaptive velocity curriculum (Margolis et al.); off samples
            uniformly over the full ranges.
        promote_lin: normalized linear tracking reward above which a bin's
            neighbours are enabled.
        promote_ang: same for the angular tracking reward.
        resample_time: [s] commands are re-drawn this often within an episode.
        zero_command_prob: fraction of commands set to zero (standing).
        fixed: a fixed command [vx, vy, wz] for evaluation, or ``None``.
    """

    vx_range: tuple[float, float] = (-2.0, 2.0)
    vy_range: tuple[float, float] = (-1.0, 1.0)
    wz_range: tuple[float, float] = (-2.0, 2.0)
    initial_vx: float = 1.0
    initial_wz: float = 1.0
    num_bins_vx: int = 21
    num_bins_wz: int = 21
    curriculum: bool = True
    promote_lin: float = 0.8
    promote_ang: float = 0.7
    resample_time: float = 10.0
    zero_command_prob: float = 0.1
    fixed: tuple[float, float, float] | None = None

    @property
    def ranges(self) -> tuple[tuple[float, float], ...]:
        """``((vx_lo, vx_hi), (vy_lo, vy_hi), (wz_lo, wz_hi))`` [m/s, m/s, rad/s]."""
        return (tuple(self.vx_range), tuple(self.vy_range), tuple(self.wz_range))


@dataclass(frozen=True)
class TerrainConfig:
    """Terrain tiles (one MuJoCo height field per robot) and their curriculum.

    Each robot walks on its own tile, centred on its spawn point. A tile is a
    ``size`` x ``size`` m height field at ``resolution``; its type is one of
    :data:`TERRAIN_TYPES` and its difficulty one of ``num_levels`` levels.

    Attributes:
        types: terrain types in the mix; ``("flat",)`` alone uses a plane.
        proportions: relative share of each type (same length as ``types``).
        num_levels: difficulty levels per type.
        size: tile side [m].
        resolution: grid spacing [m].
        variants: random tiles generated per (type, level) cell.
        curriculum: grid-based adaptive curriculum (promote/demote per robot cell).
        initial_max_level: robots start at a level drawn in [0, initial_max_level].
        promote_distance: [m] walked in an episode to move one level up.
        demote_fraction: below this fraction of the commanded distance a robot moves
            one level down.
        level: fixed level for evaluation (``None`` = curriculum/initial draw).
        slope_max: [rise/run] slope of the hardest smooth/rough slope.
        rough_noise: (easiest, hardest) amplitude of the rough noise [m].
        step_height: (easiest, hardest) stair step height [m].
        step_width: stair tread [m].
        obstacle_height: (easiest, hardest) discrete obstacle height [m].
    """

    types: tuple[str, ...] = TERRAIN_TYPES
    proportions: tuple[float, ...] = (0.1, 0.2, 0.2, 0.2, 0.15, 0.15)
    num_levels: int = 10
    size: float = 8.0
    resolution: float = 0.1
    variants: int = 4
    curriculum: bool = True
    initial_max_level: int = 2
    promote_distance: float = 3.0
    demote_fraction: float = 0.4
    level: int | None = None
    slope_max: float = 0.4
    rough_noise: tuple[float, float] = (0.02, 0.08)
    step_height: tuple[float, float] = (0.04, 0.16)
    step_width: float = 0.3
    obstacle_height: tuple[float, float] = (0.03, 0.15)

    def __post_init__(self) -> None:
        unknown = [t for t in self.types if t not in TERRAIN_TYPES]
        if unknown:
            raise ConfigError(
                f"terrain.types: unknown terrain {unknown}; expected some of {list(TERRAIN_TYPES)}"
            )
        if len(self.proportions) != len(self.types):
            raise ConfigError(
                f"terrain.proportions: expected {len(self.types)} values (one per type), "
                f"got {len(self.proportions)}"
            )
        if self.level is not None and not 0 <= self.level < self.num_levels:
            raise ConfigError(
                f"terrain.level: expected 0..{self.num_levels - 1} or None, got {self.level}"
            )


def _check_range(name: str, r: tuple[float, float], low: float | None = 0.0) -> None:
    ok = (
        isinstance(r, tuple | list)
        and len(r) == 2
        and all(isinstance(v, int | float) and math.isfinite(v) for v in r)
        and r[0] <= r[1]
        and (low is None or r[0] >= low)
    )
    if not ok:
        bound = "" if low is None else f" with lo >= {low}"
        raise ConfigError(f"{name}: expected a range (lo, hi), lo <= hi{bound}, got {r!r}")


@dataclass(frozen=True)
class ActuatorRandConfig:
    """Real-actuator randomization: what a real Go1's joints and IMU do that the URDF
    does not say (beyond the paper's Table III, which randomizes none of it).

    Each robot draws one value per parameter at every reset (the critic sees these,
    :data:`hybrid_hac.policy.layouts.ACTUATOR_PARAMS`); each joint then gets that
    value times its own factor drawn uniformly in ``1 +- joint_spread``, so that the
    joints of one robot differ as a real robot's do. The ranges cover an independent
    Go1 model with joint damping 1-2 N m s/rad and rotor armature 0.01 kg m^2 (the
    URDF: 0.01 N m s/rad and none) and the Coulomb friction of geared actuators.

    Attributes:
        enabled: master switch (off: the URDF's joints and an IMU where the URDF puts
            it; the paper's configuration).
        joint_damping: viscous joint damping [N m s/rad] (MuJoCo ``dof_damping``).
        joint_friction: Coulomb (dry) joint friction [N m] (MuJoCo ``dof_frictionloss``).
        armature: reflected rotor inertia [kg m^2] (MuJoCo ``dof_armature``).
        joint_spread: per-joint relative spread around the robot's value.
        imu_position: offset of the IMU from the URDF's ``imu_link`` per trunk axis [m]
            (what the accelerometer reads; the policy does not read it).
        imu_tilt: mounting error of the IMU about the trunk's x and y axes [rad]: the
            gyro and the gravity direction the policy reads are rotated by it.
    """

    enabled: bool = False
    joint_damping: tuple[float, float] = (0.0, 2.5)
    joint_friction: tuple[float, float] = (0.0, 0.6)
    armature: tuple[float, float] = (0.0, 0.02)
    joint_spread: float = 0.25
    imu_position: tuple[float, float] = (-0.03, 0.03)
    imu_tilt: tuple[float, float] = (-0.035, 0.035)

    def __post_init__(self) -> None:
        for name in ("joint_damping", "joint_friction", "armature"):
            _check_range(f"domain_rand.actuator.{name}", getattr(self, name))
        for name in ("imu_position", "imu_tilt"):
            _check_range(f"domain_rand.actuator.{name}", getattr(self, name), low=None)
        if not (math.isfinite(self.joint_spread) and 0.0 <= self.joint_spread < 1.0):
            raise ConfigError(
                f"domain_rand.actuator.joint_spread: expected 0 <= spread < 1, "
                f"got {self.joint_spread}"
            )


@dataclass(frozen=True)
class DomainRandConfig:
    """Per-robot randomization, paper Table III; drawn at every reset.

    Attributes:
        enabled: master switch.
        trunk_mass: added trunk mass range [kg].
        inertia_scale: trunk inertia scale range.
        com_displacement: trunk COM displacement per axis [m].
        friction: ground friction coefficient range.
        friction_skew: friction is drawn as ``lo + (hi - lo) * u ** friction_skew`` with
            ``u`` uniform in [0, 1]: 1 is uniform (Table III); above 1 the slippery end
            comes more often, the range unchanged (a share ``q`` of the range from ``lo``
            is drawn with probability ``q ** (1 / friction_skew)``: at 1.5 the lowest
            6 % of the range 15 % of the time).
        restitution: ground restitution coefficient range (mapped to the contact
            damping ratio, see :mod:`hybrid_hac.sim.randomization`).
        kp_factor: joint Kp factor range.
        kd_factor: joint Kd factor range.
        motor_strength: PD torque scale range.
        action_delay: action delay range [s], applied at physics-step resolution.
        actuator: real-actuator randomization (joint damping, Coulomb friction,
            armature, IMU offset); off by default (Table III has none of it).
    """

    enabled: bool = True
    trunk_mass: tuple[float, float] = (-1.0, 3.0)
    inertia_scale: tuple[float, float] = (0.95, 1.05)
    com_displacement: tuple[float, float] = (-0.03, 0.03)
    friction: tuple[float, float] = (0.2, 1.2)
    friction_skew: float = 1.0
    restitution: tuple[float, float] = (0.0, 0.2)
    kp_factor: tuple[float, float] = (0.8, 1.2)
    kd_factor: tuple[float, float] = (0.8, 1.2)
    motor_strength: tuple[float, float] = (0.9, 1.1)
    action_delay: tuple[float, float] = (0.0, 0.02)
    actuator: ActuatorRandConfig = field(default_factory=ActuatorRandConfig)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.friction_skew) and self.friction_skew > 0):
            raise ConfigError(
                f"domain_rand.friction_skew: expected a finite number > 0, got {self.friction_skew}"
            )


@dataclass(frozen=True)
class NoiseConfig:
    """Uniform sensor noise on the policy observation, paper Table III.

    Attributes:
        enabled: master switch.
        ang_vel: [rad/s].
        gravity: projected gravity components.
        joint_pos: [rad].
        joint_vel: [rad/s].
    """

    enabled: bool = True
    ang_vel: float = 0.05
    gravity: float = 0.05
    joint_pos: float = 0.01
    joint_vel: float = 0.075


@dataclass(frozen=True)
class DisturbanceConfig:
    """External disturbances on the trunk (paper Section III-C).

    Attributes:
        mode: ``"random"`` (the training protocol), ``"scripted"`` (a profile set
            with :meth:`LocomotionEnv.set_disturbance_script`), or ``"none"``.
        force_max: [N] maximum persistent force magnitude (paper: 50).
        force_period: [s] the persistent force is re-drawn this often (paper: 4).
        force_vertical_ratio: the force direction is horizontal-uniform with a
            vertical component of at most this fraction of the magnitude.
        impulse_lin_max: [m/s] maximum velocity impulse (paper: 1.5).
        impulse_ang_max: [rad/s] maximum angular-velocity impulse (paper: 1.5).
        impulse_period: [s] an impulse comes this often (paper: 10).
        curriculum: scale the maxima by a level in [0, 1] raised as the policy
            copes (low level); off = always at the maxima (high level).
        initial_level: starting curriculum level.
        min_level: the curriculum never goes below this level, so that the force head
            always sees some disturbance (0.2: forces up to 10 N, impulses up to
            0.3 m/s).
        level_step: change of the level per curriculum update (scaled by the share
            of robots that ended an episode in that step).
        promote_tracking: the level rises when the ending episodes' mean normalized
            linear tracking reward is above this ...
        promote_max_failure: ... and at most this share of them failed.
        demote_failure: the level falls when more than this share failed.
        judge_terrain: the terrain type whose ending episodes the promotion and
            demotion judge (``None``: all robots). The terrain curriculum holds every
            other type at the edge of what the policy can walk, so the failure rate
            over all robots stays near its own promotion threshold whatever the
            disturbances are (a run judged on all robots: 0.45 failed, level stuck at its floor for
            26.8 M samples); on the flat type only the disturbances and the commands
            make a robot fail. Falls back to all robots when the type is not trained.
    """

    mode: Literal["random", "scripted", "none"] = "random"
    force_max: float = 50.0
    force_period: float = 4.0
    force_vertical_ratio: float = 0.3
    impulse_lin_max: float = 1.5
    impulse_ang_max: float = 1.5
    impulse_period: float = 10.0
    curriculum: bool = True
    initial_level: float = 0.2
    min_level: float = 0.2
    level_step: float = 0.05
    promote_tracking: float = 0.6
    promote_max_failure: float = 0.5
    demote_failure: float = 0.8
    judge_terrain: str | None = "flat"

    def __post_init__(self) -> None:
        if self.judge_terrain is not None and self.judge_terrain not in TERRAIN_TYPES:
            raise ConfigError(
                f"disturbances.judge_terrain: expected None or one of {list(TERRAIN_TYPES)}, "
                f"got {self.judge_terrain!r}"
            )


@dataclass(frozen=True)
class RecoveryConfig:
    """Recovery stages after a disturbance: the DCC-style reward (Hartmann et al. 2024).

    While a robot recovers, its two tracking terms pay a frozen value instead of how
    well it tracks, so the policy is not paid to fight the push; every other term
    (energy, posture, smoothness) stays as it is. Off by default: the HAC low level's
    reward is unchanged.

    Attributes:
        enabled: use recovery stages.
        recovery_time: [s] length of a recovery stage. A disturbance (an impulse or a
            re-draw of the persistent force of the random protocol; a scripted impulse)
            starts one, or extends the one under way to this long after it.
    """

    enabled: bool = False
    recovery_time: float = 1.0

    def __post_init__(self) -> None:
        if not (isinstance(self.recovery_time, (int, float)) and self.recovery_time > 0):
            raise ConfigError(
                f"recovery.recovery_time: expected a positive number of seconds, "
                f"got {self.recovery_time!r}"
            )


@dataclass(frozen=True)
class EnvConfig:
    """The locomotion environment.

    Attributes:
        robot: a name of :data:`hybrid_hac.robot.ROBOTS`.
        num_envs: robots simulated in parallel.
        physics_dt: [s] (paper: 0.005).
        decimation: physics steps per policy step (policy at 50 Hz).
        episode_length: [s] (paper: 20).
        action_scale: q* = q_default + action_scale * a [rad per unit action]
            (legged_gym's 0.25).
        clip_actions: actions are clipped to +-clip_actions before scaling.
        history_length: H, observations in the policy's history (paper: 10).
        force_history_length: external-force entries in the critic's observation;
            ``None`` = ``history_length`` (the paper's f^H_t). Set apart so that
            controllers with other histories keep the same critic input.
        clock_frequency: f of the clock signal [Hz] (paper: 2.5).
        num_threads: threads stepping MuJoCo (0 = all cores).
        solver_iterations: MuJoCo Newton iterations per physics step (4: converged
            for this contact-rich but small problem, and 40 % faster than 100).
        ls_iterations: line-search iterations.
        friction_cone: MuJoCo friction cone, ``"elliptic"`` (Coulomb's, the same
            friction in every direction) or ``"pyramidal"`` (MuJoCo's default: a diamond,
            ``mu / sqrt(2)`` diagonally; go1_low was trained on it until 246.5 M samples);
            see
            :data:`hybrid_hac.robot.FRICTION_CONES`.
        backend: physics engine: ``"mujoco"`` (CPU) or ``"warp"``.
        warp_device: ``"cuda"`` or ``"cpu"`` for the warp backend.
        terrain, commands, domain_rand, noise, disturbances, rewards, recovery: see
            each class.
        initial_yaw: heading of every robot at reset [rad]; ``None`` draws it uniformly
            (training); evaluation fixes it so that world-frame forces have a meaning
            relative to the robot.
        height_scan_x: sample offsets along the trunk's heading [m].
        height_scan_y: sample offsets sideways [m].
    """

    robot: str = "go1"
    num_envs: int = 1024
    physics_dt: float = 0.005
    decimation: int = 4
    episode_length: float = 20.0
    action_scale: float = 0.25
    clip_actions: float = 10.0
    history_length: int = 10
    force_history_length: int | None = None
    clock_frequency: float = 2.5
    num_threads: int = 0
    solver_iterations: int = 4
    ls_iterations: int = 8
    friction_cone: Literal["elliptic", "pyramidal"] = "elliptic"
    backend: Literal["mujoco", "warp"] = "mujoco"
    warp_device: Literal["cuda", "cpu"] = "cuda"
    terrain: TerrainConfig = field(default_factory=TerrainConfig)
    commands: CommandConfig = field(default_factory=CommandConfig)
    domain_rand: DomainRandConfig = field(default_factory=DomainRandConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    disturbances: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    rewards: RewardConfig = field(default_factory=RewardConfig)
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
    initial_yaw: float | None = None
    height_scan_x: tuple[float, ...] = (-0.5, -0.4, -0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3, 0.4, 0.5)
    height_scan_y: tuple[float, ...] = (-0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3)

    def __post_init__(self) -> None:
        if self.num_envs < 1:
            raise ConfigError(f"num_envs: expected >= 1, got {self.num_envs}")
        if self.decimation < 1:
            raise ConfigError(f"decimation: expected >= 1, got {self.decimation}")
        if self.history_length < 1:
            raise ConfigError(f"history_length: expected >= 1, got {self.history_length}")
        if self.force_history_length is not None and self.force_history_length < 1:
            raise ConfigError(
                f"force_history_length: expected None or >= 1, got {self.force_history_length}"
            )

    @property
    def force_history_steps(self) -> int:
        """Entries of the critic's force history (``force_history_length`` resolved)."""
        if self.force_history_length is None:
            return self.history_length
        return self.force_history_length

    @property
    def num_height_samples(self) -> int:
        """Points of the critic's height scan."""
        return len(self.height_scan_x) * len(self.height_scan_y)

    def critic_layout(self, num_joints: int = NUM_JOINTS):
        """The :class:`~hybrid_hac.policy.layouts.ObsLayout` of this environment's
        privileged observation (the one place that derives it from the config)."""
        from hybrid_hac.policy.layouts import critic_layout

        return critic_layout(
            num_joints,
            self.force_history_steps,
            self.num_height_samples,
            actuator_params=self.domain_rand.actuator.enabled,
        )

    @property
    def policy_dt(self) -> float:
        """Policy period [s]."""
        return self.physics_dt * self.decimation

    @property
    def max_episode_steps(self) -> int:
        """Policy steps in a full episode."""
        return round(self.episode_length / self.policy_dt)
