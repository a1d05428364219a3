"""The batched locomotion environment: N Go1 robots in MuJoCo, policy at 50 Hz.

Each robot has its own ``MjModel`` (its randomized dynamics and its terrain tile) and
the whole batch is advanced ``decimation`` physics steps per policy step by a
:mod:`physics backend <hybrid_hac.sim.backend>`. Everything else (observations,
rewards, curricula, disturbances, resets) is vectorized numpy over ``[N, ...]``.

Actions: ``a`` [N, 12] (canonical joint order), joint targets
``q* = q_default + action_scale * clip(a)`` with ``action_scale = 0.25`` rad per unit,
tracked by the MuJoCo position actuators (PD at every physics step, Kp 30, Kd 0.75,
times the randomized factors, clipped at the URDF torque limits). A robot with
action delay d physics steps (0..4 at 5 ms) keeps its previous targets for the
first d physics steps of the policy step.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from hybrid_hac import seeding
from hybrid_hac.errors import InputError
from hybrid_hac.policy.layouts import (
    build_critic_obs,
    build_policy_obs,
    policy_layout,
)
from hybrid_hac.robot import load_robot, quat_multiply_wxyz, quat_to_rotmat_wxyz
from hybrid_hac.sim.backend import MujocoBackend
from hybrid_hac.sim.config import EnvConfig
from hybrid_hac.sim.curriculum import TerrainCurriculum, VelocityCurriculum
from hybrid_hac.sim.disturbances import DisturbanceScript, RandomDisturbances
from hybrid_hac.sim.randomization import (
    ModelDefaults,
    apply_params,
    delay_steps,
    imu_offset,
    imu_quat_wxyz,
    imu_rotation,
    nominal_params,
    sample_joint_factors,
    sample_params,
)
from hybrid_hac.sim.rewards import (
    LOW_LEVEL_TERMS,
    RewardInputs,
    clock_swing_target,
    compute_rewards,
    tracking_ang_vel,
    tracking_lin_vel,
)
from hybrid_hac.sim.sensors import actuator_parameters, realized_readings
from hybrid_hac.sim.stages import RecoveryStages, freeze_tracking
from hybrid_hac.sim.terrain import HFIELD_Z_RANGE, TerrainBank, tile_shape

__all__ = ["LocomotionEnv", "StepTruth"]

log = logging.getLogger(__name__)

_CONTACT_THRESHOLD = 1.0  # [N] touch force that counts as a foot contact
_UNDESIRED_THRESHOLD = 0.1  # [N] on thighs and calves
_MAX_TILT_GRAVITY_Z = -0.2  # terminate when the trunk tilts past ~78 degrees


@dataclass
class StepTruth:
    """Ground truth of one policy step, for training and judging estimators.

    Attributes:
        force_world: [N, 3] external force on the trunk during the step, world [N].
        force_body: [N, 3] the same in the trunk frame at the end of the step [N].
        base_lin_vel_body: [N, 3] trunk linear velocity, trunk frame [m/s].
        base_lin_vel_world: [N, 3] [m/s].
        base_ang_vel_body: [N, 3] trunk angular velocity, trunk frame [rad/s].
        foot_contacts: [N, 4] bool, canonical leg order.
        joint_torque: [N, 12] at the last physics step [N m].
        terrain_level: [N] curriculum level of each robot's tile.
        trunk_pos_world: [N, 3] [m].
        trunk_quat_wxyz: [N, 4].
        trunk_height: [N] above the terrain [m].
        leash_force_world: [N, 3] the part of ``force_world`` a scripted leash pulls
            with (zeros without one) [N].
        leash_anchor_world: [N, 2] the leash's anchor when the force was computed
            (NaN without one) [m].
        leash_distance: [N] trunk-to-anchor distance then, horizontal (NaN without
            one) [m].
    """

    force_world: np.ndarray
    force_body: np.ndarray
    base_lin_vel_body: np.ndarray
    base_lin_vel_world: np.ndarray
    base_ang_vel_body: np.ndarray
    foot_contacts: np.ndarray
    joint_torque: np.ndarray
    terrain_level: np.ndarray
    trunk_pos_world: np.ndarray
    trunk_quat_wxyz: np.ndarray
    trunk_height: np.ndarray
    leash_force_world: np.ndarray | None = None
    leash_anchor_world: np.ndarray | None = None
    leash_distance: np.ndarray | None = None


class LocomotionEnv:
    """Batched MuJoCo locomotion environment (see the module docstring).

    Args:
        config: the environment configuration.
        seed: seed of every random draw (terrain, randomization, commands, noise).

    Attributes:
        obs_layout: layout of the policy observation o_t.
        critic_obs_layout: layout of the privileged observation.
        num_envs, num_actions, history_length: sizes.
    """

    def __init__(self, config: EnvConfig | None = None, seed: int = 0):
        cfg = config or EnvConfig()
        self.cfg = cfg
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        # Sensor noise has its own stream, so that what a controller does (and when
        # robots reset) does not change the noise another controller sees.
        self.noise_rng = seeding.stream(seed, seeding.SENSOR_NOISE)
        self.robot = load_robot(cfg.robot)
        r = self.robot
        n = cfg.num_envs
        self.num_envs = n
        self.num_actions = r.num_joints
        self.history_length = cfg.history_length
        self.dt = cfg.policy_dt

        tcfg = cfg.terrain
        self.use_hfield = tuple(tcfg.types) != ("flat",)
        if self.use_hfield:
            self.terrain = TerrainBank(tcfg, seed=seed)
            ns = tile_shape(tcfg)
            half = tcfg.size / 2
            spec = r.mujoco_spec(
                floor="hfield",
                hfield_shape=(ns, ns),
                hfield_size=(half, half, HFIELD_Z_RANGE, 0.1),
                timestep=cfg.physics_dt,
                friction_cone=cfg.friction_cone,
            )
            spec.geom("floor").pos = [0, 0, -HFIELD_Z_RANGE / 2]
        else:
            self.terrain = None
            spec = r.mujoco_spec(
                floor="plane", timestep=cfg.physics_dt, friction_cone=cfg.friction_cone
            )
        spec.option.iterations = cfg.solver_iterations
        spec.option.ls_iterations = cfg.ls_iterations
        base_model = spec.compile()
        self.layout = r.mujoco_layout
        self.models = [_copy_model(base_model) for _ in range(n)]
        self._scratch = mujoco.MjData(base_model)
        self._defaults = ModelDefaults.from_model(
            base_model, self.layout.trunk_body, r.kp, r.kd, joint_dofs=self.layout.qvel_joints
        )
        if cfg.backend != "mujoco":
            from hybrid_hac.sim.warp_backend import make_warp_backend

            self.backend = make_warp_backend(self.models, cfg)
        else:
            self.backend = MujocoBackend(self.models, cfg.num_threads)
        self.sl = self.backend.layout
        self.nbody = base_model.nbody

        self.obs_layout = policy_layout(r.num_joints)
        self.critic_obs_layout = cfg.critic_layout(r.num_joints)
        sx, sy = np.meshgrid(np.asarray(cfg.height_scan_x), np.asarray(cfg.height_scan_y))
        self._scan_x, self._scan_y = sx.ravel(), sy.ravel()

        self.vel_curriculum = VelocityCurriculum(cfg.commands, self.rng)
        self.terrain_curriculum = TerrainCurriculum(tcfg, n, self.rng)
        self.disturbances = RandomDisturbances(cfg.disturbances, n, self.rng)
        self.script: DisturbanceScript | None = None
        self.recovery = (
            RecoveryStages(cfg.recovery, n, cfg.policy_dt) if cfg.recovery.enabled else None
        )
        """The DCC-style recovery stages (``EnvConfig.recovery``), or ``None``."""
        self._disturbance_events = np.zeros(n, bool)
        self.ep_recovering = np.zeros(n)
        self.reward_terms = LOW_LEVEL_TERMS
        self.base_height_target = cfg.rewards.base_height_target or r.trunk_height
        if cfg.rewards.air_time_target is None:  # the clock gait's swing time
            self.reward_cfg = replace(cfg.rewards, air_time_target=0.5 / cfg.clock_frequency)
        else:
            self.reward_cfg = cfg.rewards
        """The reward weights with ``air_time_target`` resolved."""
        self._gait_offsets = np.asarray(cfg.rewards.gait_offsets, dtype=np.float64)

        j = r.num_joints
        self.state = np.zeros((n, self.sl.nstate))
        self._actuator_rand = cfg.domain_rand.actuator.enabled
        self.params = np.tile(nominal_params(self._actuator_rand), (n, 1))
        """[N, P] the drawn parameters (:func:`~hybrid_hac.sim.randomization.param_names`)."""
        self.joint_factors = np.ones((n, 3, r.num_joints))
        """[N, 3, 12] per-joint factors of damping, friction and armature."""
        self.delay = np.zeros(n, np.int64)
        self.tile_index = np.zeros((n, 3), np.int64)
        self.commands = np.zeros((n, 3))
        self.command_bins = np.full((n, 2), -1)
        self.command_offset = np.zeros((n, 3))
        """[N, 3] added to the command the policy sees (the high-level residual a')."""
        self.episode_step = np.zeros(n, np.int64)
        self.actions = np.zeros((n, j))
        self.targets = np.tile(r.default_joint_pos, (n, 1))
        self.targets_prev = self.targets.copy()
        self.targets_prev2 = self.targets.copy()
        self.applied_targets = self.targets.copy()
        self.q_noisy_prev = np.zeros((n, j))
        self.dq_noisy_prev = np.zeros((n, j))
        self.q_prev = np.zeros((n, j))
        self.dq_prev = np.zeros((n, j))
        self.contact_prev = np.zeros((n, 4), bool)
        self.air_time = np.zeros((n, 4))
        self.duty = np.full((n, 4), 0.5)
        self.force_world = np.zeros((n, 3))
        self.force_history = np.zeros((n, cfg.force_history_steps, 3))
        self.history = np.zeros((n, cfg.history_length, self.obs_layout.size), np.float32)
        self.start_xy = np.zeros((n, 2))
        self.start_yaw = np.zeros(n)
        self.leash_force_world = np.zeros((n, 3))
        self.leash_anchor_world = np.full((n, 2), np.nan)
        self.leash_distance = np.full(n, np.nan)
        self.commanded_distance = np.zeros(n)
        self.ep_sums: dict[str, np.ndarray] = {}
        self.ep_tracking = np.zeros((n, 2))
        self.control = np.zeros((n, cfg.decimation, self.sl.ncontrol))
        self._v_body_obs = np.zeros((n, 3))
        self._proprio: dict[str, np.ndarray] | None = {}
        self._proprio_src: tuple | None = None
        self.num_resets = 0
        self.num_nonfinite_resets = 0

    # ------------------------------------------------------------------ API
    @property
    def obs_dim(self) -> int:
        """Size of o_t (71)."""
        return self.obs_layout.size

    @property
    def critic_obs_dim(self) -> int:
        """Size of the privileged observation."""
        return self.critic_obs_layout.size

    def set_command_offset(self, offset: np.ndarray | float) -> None:
        """Add ``offset`` ([N, 3] or a scalar; the high level's residual a') to the
        command the policy sees, from the newest observation of :attr:`history` on
        (so a low level acting now walks on ``c + a'``) and in every observation
        built after it, until it is set again."""
        self.command_offset[:] = offset
        cmd = self.obs_layout.slice("command")
        self.history[:, -1, cmd] = self.commands + self.command_offset

    def set_disturbance_script(self, script: DisturbanceScript | None) -> None:
        """Use a scripted profile (``disturbances.mode == "scripted"``)."""
        self.script = script

    def reset(self) -> dict[str, np.ndarray]:
        """Reset every robot; returns the observation dict (see :meth:`step`)."""
        ids = np.arange(self.num_envs)
        self._reset_ids(ids, first=True)
        obs, critic = self._observe(np.ones(self.num_envs, bool))
        return self._obs_dict(obs, critic)

    def step(
        self, actions: np.ndarray
    ) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, dict]:
        """Advance one policy step.

        Args:
            actions: [N, 12] policy actions (canonical joint order).

        Returns:
            ``obs``: ``{"policy": [N, 71], "history": [N, H, 71], "critic": [N, P]}``
            (float32; for robots that were reset, the first observation of their new
            episode), plus the estimation targets at the time of that observation,
            ``"base_lin_vel_body"`` [N, 3] and ``"force_body"`` [N, 3];
            ``reward`` [N]; ``done`` [N] bool (failure or time-out);
            ``info`` with ``time_outs`` [N] bool, ``failures`` [N] bool,
            ``truth`` (:class:`StepTruth`, before the resets), ``reward_terms``
            (name -> mean weighted term), ``episode`` (means over the episodes that
            ended), ``next_obs_valid`` [N] (False where the returned observation
            starts a new episode).
        """
        cfg = self.cfg
        n = self.num_envs
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != (n, self.num_actions):
            raise InputError(
                f"actions: expected shape ({n}, {self.num_actions}), got {actions.shape}"
            )
        bad = ~np.isfinite(actions).all(axis=1)
        if bad.any():
            raise InputError(
                f"actions: NaN or inf for robot indices {np.flatnonzero(bad).tolist()}"
            )
        self.actions = np.clip(actions, -cfg.clip_actions, cfg.clip_actions)
        self.targets_prev2 = self.targets_prev
        self.targets_prev = self.targets
        self.targets = self.robot.default_joint_pos + cfg.action_scale * self.actions

        sl = self.sl
        ctrl = self.control
        k = np.arange(cfg.decimation)
        late = k[None, :] < self.delay[:, None]  # [N, dec]: still the previous targets
        ctrl[:, :, sl.ctrl] = np.where(
            late[:, :, None], self.applied_targets[:, None], self.targets[:, None]
        )
        self.applied_targets = self.targets

        t_ep = self.episode_step * self.dt
        qpos = self.state[:, sl.qpos]
        R = quat_to_rotmat_wxyz(qpos[:, 3:7])
        self._apply_disturbances(t_ep, R)
        # Only the trunk's force columns of xfrc_applied are ever non-zero.
        f0 = sl.xfrc.start + 6 * self.layout.trunk_body
        ctrl[:, :, f0 : f0 + 3] = self.force_world[:, None]

        state_before = self.state.copy()
        states, sens = self.backend.step(self.state, ctrl)
        self.state = states[:, -1].copy()
        self.episode_step += 1
        self._store_proprio(state_before, states, sens)

        # ---------------------------------------------------------- derived state
        qpos = self.state[:, sl.qpos]
        qvel = self.state[:, sl.qvel]
        finite = np.isfinite(self.state).all(axis=1) & (np.abs(qvel).max(axis=1) < 1e3)
        if not finite.all():
            self.state[~finite] = 0.0
            self.state[~finite, sl.qpos.start + 3] = 1.0
            qpos = self.state[:, sl.qpos]
            qvel = self.state[:, sl.qvel]
        quat = qpos[:, 3:7] / np.linalg.norm(qpos[:, 3:7], axis=1, keepdims=True)
        R = quat_to_rotmat_wxyz(quat)
        v_world = qvel[:, 0:3]
        v_body = np.einsum("nji,nj->ni", R, v_world)
        w_body = qvel[:, 3:6]
        gravity_body = -R[:, 2, :]
        dq = qvel[:, self.layout.qvel_joints]
        S = self.layout.sensors
        tau_sub = sens[:, :, S["joint_torque"]]
        dq_sub = states[:, :, sl.qvel][:, :, self.layout.qvel_joints]
        in_contact = (sens[:, :, S["foot_touch"]] > _CONTACT_THRESHOLD).any(axis=1)
        undesired = np.concatenate(
            [sens[:, :, S["thigh_touch"]], sens[:, :, S["calf_touch"]]], axis=-1
        )
        undesired = (undesired > _UNDESIRED_THRESHOLD).any(axis=1)
        trunk_touch = (sens[:, :, S["touch_trunk"]] > _CONTACT_THRESHOLD).any(axis=(1, 2))
        foot_pos = sens[:, -1, S["foot_pos"]].reshape(n, 4, 3)

        ground = self._terrain_heights(qpos[:, 0:1], qpos[:, 1:2])[:, 0]
        height = qpos[:, 2] - ground
        foot_ground = self._terrain_heights(foot_pos[:, :, 0], foot_pos[:, :, 1])
        foot_height = foot_pos[:, :, 2] - self.robot.foot_radius - foot_ground

        first_contact = in_contact & ~self.contact_prev
        air_before = self.air_time.copy()
        self.air_time = np.where(in_contact, 0.0, self.air_time + self.dt)
        alpha = self.dt / cfg.rewards.duty_factor_tau
        self.duty = (1 - alpha) * self.duty + alpha * in_contact
        self.contact_prev = in_contact

        cmd_seen = self.commands + self.command_offset
        # The rewards read joint velocities within the motors' range: a foot striking a
        # height-field edge gives the collision solver single-substep spikes of
        # 100-1500 rad/s (measured in training: 0.1 % of robot-steps over 100 rad/s, calves
        # mostly), whose tau dq and joint acceleration outweighed a whole iteration's
        # other rewards.
        vmax = self.robot.velocity_limits
        dq_r = np.clip(dq, -vmax, vmax)
        inputs = RewardInputs(
            cmd=cmd_seen if self.reward_terms is LOW_LEVEL_TERMS else self.commands,
            residual=self.command_offset,
            v_body=v_body,
            w_body=w_body,
            gravity_body=gravity_body,
            height=height,
            dq=dq_r,
            dq_prev=np.clip(self.dq_prev, -vmax, vmax),
            tau_sq_mean=np.mean(tau_sub**2, axis=1),
            power=np.mean(tau_sub * np.clip(dq_sub, -vmax, vmax), axis=1),
            target=self.targets,
            target_prev=self.targets_prev,
            target_prev2=self.targets_prev2,
            undesired_contacts=undesired,
            air_time=air_before,
            first_contact=first_contact,
            in_contact=in_contact,
            foot_height=foot_height,
            swing_target=clock_swing_target(
                # the clock at the instant foot_pos was sampled (last physics step)
                self.episode_step * self.dt - cfg.physics_dt,
                cfg.clock_frequency,
                self._gait_offsets,
                cfg.rewards.swing_height,
            ),
            duty_factor=self.duty,
            dt=self.dt,
            base_height_target=self.base_height_target,
        )
        reward, parts = compute_rewards(inputs, self.reward_cfg, self.reward_terms)
        # The curricula's tracking score: the tracking terms' kernels, unweighted.
        sigma = cfg.rewards.tracking_sigma
        kernels = np.stack(
            [
                tracking_lin_vel(cmd_seen[:, :2], v_body[:, :2], sigma),
                tracking_ang_vel(cmd_seen[:, 2], w_body[:, 2], sigma),
            ],
            axis=1,
        )
        self.ep_tracking += kernels
        if self.recovery is not None:
            # the episode step at the start of this step (t_ep's)
            recovering = self.recovery.update(
                self.episode_step - 1, self._disturbance_events, kernels
            )
            reward, parts = freeze_tracking(
                parts, recovering, self.recovery.frozen, self.reward_cfg, self.dt
            )
            self.ep_recovering += recovering
        for name, val in parts.items():
            self.ep_sums.setdefault(name, np.zeros(n))
            self.ep_sums[name] += val

        force_body = np.einsum("nji,nj->ni", R, self.force_world)
        self.force_history = np.roll(self.force_history, -1, axis=1)
        self.force_history[:, -1] = force_body
        truth = StepTruth(
            force_world=self.force_world.copy(),
            force_body=force_body,
            base_lin_vel_body=v_body,
            base_lin_vel_world=v_world.copy(),
            base_ang_vel_body=w_body.copy(),
            foot_contacts=in_contact.copy(),
            joint_torque=tau_sub[:, -1].copy(),
            terrain_level=self.terrain_curriculum.levels.copy(),
            trunk_pos_world=qpos[:, 0:3].copy(),
            trunk_quat_wxyz=quat,
            trunk_height=height,
            leash_force_world=self.leash_force_world.copy(),
            leash_anchor_world=self.leash_anchor_world.copy(),
            leash_distance=self.leash_distance.copy(),
        )

        # ----------------------------------------------------------- termination
        failure = trunk_touch | (gravity_body[:, 2] > _MAX_TILT_GRAVITY_Z) | (height < 0.08)
        failure |= ~finite
        time_out = self.episode_step >= cfg.max_episode_steps
        if self.use_hfield:
            lim = cfg.terrain.size / 2 - 0.3
            time_out |= (np.abs(qpos[:, 0]) > lim) | (np.abs(qpos[:, 1]) > lim)
        time_out &= ~failure
        done = failure | time_out

        # resample commands mid-episode
        resample_every = round(cfg.commands.resample_time / self.dt)
        mid = (~done) & (self.episode_step % resample_every == 0)
        if mid.any():
            ids = np.flatnonzero(mid)
            self._note_command_distance(ids)
            self.commands[ids], self.command_bins[ids] = self.vel_curriculum.sample(len(ids))

        episode_info = {}
        if done.any():
            episode_info = self._reset_ids(np.flatnonzero(done), failures=failure)
        self.num_nonfinite_resets += int((~finite).sum())

        obs, critic = self._observe(done)
        info = {
            "time_outs": time_out,
            "failures": failure,
            "truth": truth,
            "reward_terms": {k: float(v.mean()) for k, v in parts.items()},
            "episode": episode_info,
            "next_obs_valid": ~done,
        }
        return self._obs_dict(obs, critic), reward, done, info

    def proprio(self) -> dict[str, np.ndarray]:
        """What a robot's sensors read at each physics step of the last policy step.

        Sample k is the state at the start of physics step k, the gyro MuJoCo computed
        there, and the torque and accelerometer of step k as the step realized them
        (:mod:`hybrid_hac.sim.sensors`: ``joint_torque`` is what the joints received
        under MuJoCo's implicit PD damping, ``accel`` the IMU's mean specific force
        over the step), as a robot's torque sensors and IMU report them. Noise-free;
        before the resets of that step. Canonical joint order.

        Returns:
            ``joint_pos``, ``joint_vel``, ``joint_torque``: [N, dec, 12] [rad, rad/s,
            N m]; ``gyro``: [N, dec, 3] trunk frame [rad/s]; ``accel``: [N, dec, 3]
            specific force, trunk frame [m/s^2]; ``quat_wxyz``: [N, dec, 4];
            ``time``: [N, dec] episode time at each sample [s]; ``foot_contacts``:
            [N, dec, 4] bool; ``motor_torque``: [N, dec, 12] the actuators' output
            at the step's start (within the torque limits) [N m].
        """
        if self._proprio is None:
            self._proprio = self._build_proprio()
        return self._proprio

    def _store_proprio(self, before: np.ndarray, states: np.ndarray, sens: np.ndarray) -> None:
        # Kept by reference and turned into arrays only when proprio() is called
        # (training never does): ``states`` and ``sens`` are the backend's output
        # buffers, valid until its next step, which only the next env.step() makes.
        self._proprio = None
        self._proprio_src = (before, states, sens, (self.episode_step - 1) * self.dt)

    def _build_proprio(self) -> dict[str, np.ndarray]:
        before, states, sens, t0 = self._proprio_src
        sl, S, lay = self.sl, self.layout.sensors, self.layout
        at = np.concatenate([before[:, None], states[:, :-1]], axis=1)
        qpos = at[:, :, sl.qpos]
        qvel = at[:, :, sl.qvel]
        dec = states.shape[1]
        motor_torque = sens[:, :, S["joint_torque"]].copy()
        params = tuple(p[:, None] for p in actuator_parameters(self.robot, self.models))
        quat = qpos[:, :, 3:7] / np.linalg.norm(qpos[:, :, 3:7], axis=2, keepdims=True)
        imu = {}
        if self._actuator_rand:  # the tilted IMU's own orientation
            quat = quat_multiply_wxyz(quat, imu_quat_wxyz(self.params)[:, None])
            imu = {
                "imu_position": (self.robot.imu_position + imu_offset(self.params))[:, None],
                "imu_rotation": imu_rotation(self.params)[:, None],
            }
        joint_torque, accel = realized_readings(
            self.robot,
            params,
            motor_torque,
            qpos,
            qvel,
            states[:, :, sl.qpos],
            states[:, :, sl.qvel],
            self.cfg.physics_dt,
            **imu,
        )
        return {
            "joint_pos": qpos[:, :, lay.qpos_joints],
            "joint_vel": qvel[:, :, lay.qvel_joints],
            "joint_torque": joint_torque,
            "motor_torque": motor_torque,
            "gyro": sens[:, :, S["gyro"]].copy(),
            "accel": accel,
            "quat_wxyz": quat,
            "time": t0[:, None] + self.cfg.physics_dt * np.arange(dec)[None, :],
            "foot_contacts": sens[:, :, S["foot_touch"]] > _CONTACT_THRESHOLD,
        }

    # ------------------------------------------------------------- internals
    def _obs_dict(self, obs: np.ndarray, critic: np.ndarray) -> dict[str, np.ndarray]:
        return {
            "policy": obs,
            "history": self.history,
            "critic": critic,
            "base_lin_vel_body": self._v_body_obs,
            "force_body": self.force_history[:, -1].copy(),
        }

    def _terrain_heights(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        if self.terrain is None:
            return np.zeros_like(x)
        return self.terrain.heights_at(self.tile_index, x, y)

    def _apply_disturbances(self, t_ep: np.ndarray, R: np.ndarray) -> None:
        mode = self.cfg.disturbances.mode
        sl = self.sl
        self._disturbance_events[:] = False
        if mode == "none":
            self.force_world[:] = 0.0
            return
        if mode == "random":
            hit, dv, dw = self.disturbances.step(t_ep)
            self.force_world[:] = self.disturbances.force_world
            self._disturbance_events[:] = hit | self.disturbances.last_redraw
            if hit.any():
                qv = self.state[:, sl.qvel]
                qv[hit, 0:3] += dv[hit]
                qv[hit, 3:6] += np.einsum("nji,nj->ni", R[hit], dw[hit])
                self.state[:, sl.qvel] = qv
            return
        if self.script is None:
            self.force_world[:] = 0.0
            return
        fw, ft = self.script.force_at(t_ep)
        self.force_world[:] = fw + np.einsum("nij,nj->ni", R, ft)
        leash = getattr(self.script, "leash", None)
        if leash is not None:
            qpos, qvel = self.state[:, sl.qpos], self.state[:, sl.qvel]
            f, anchor, dist = leash.force(
                t_ep, qpos[:, 0:3], qvel[:, 0:3], self.start_xy, self.start_yaw
            )
            self.leash_force_world[:] = f
            self.leash_anchor_world[:] = anchor
            self.leash_distance[:] = dist
            self.force_world += f
        qv = self.state[:, sl.qvel]
        for mask, imp in self.script.impulses_between(t_ep, t_ep + self.dt):
            dv = np.asarray(imp.lin_vel, float)
            dw = np.asarray(imp.ang_vel, float)
            if imp.frame == "trunk":
                dv_world = np.einsum("nij,j->ni", R[mask], dv)
                dw_body = np.broadcast_to(dw, (int(mask.sum()), 3))
            else:
                dv_world = np.broadcast_to(dv, (int(mask.sum()), 3))
                dw_body = np.einsum("nji,j->ni", R[mask], dw)
            qv[mask, 0:3] += dv_world
            qv[mask, 3:6] += dw_body
            self._disturbance_events |= mask
        self.state[:, sl.qvel] = qv

    def _note_command_distance(self, ids: np.ndarray) -> None:
        steps = self.episode_step[ids] % round(self.cfg.commands.resample_time / self.dt)
        steps = np.where(steps == 0, round(self.cfg.commands.resample_time / self.dt), steps)
        self.commanded_distance[ids] += (
            np.linalg.norm(self.commands[ids, :2], axis=1) * steps * self.dt
        )

    def _reset_ids(
        self, ids: np.ndarray, first: bool = False, failures: np.ndarray | None = None
    ) -> dict:
        cfg = self.cfg
        r = self.robot
        sl = self.sl
        info: dict = {}
        if not first:
            self._note_command_distance(ids)
            qpos = self.state[ids][:, sl.qpos]
            dist = np.linalg.norm(qpos[:, 0:2] - self.start_xy[ids], axis=1)
            self.terrain_curriculum.update(ids, dist, self.commanded_distance[ids])
            steps = np.maximum(self.episode_step[ids], 1)
            lin = self.ep_tracking[ids, 0] / steps
            ang = self.ep_tracking[ids, 1] / steps
            full = self.episode_step[ids] >= cfg.max_episode_steps // 2
            self.vel_curriculum.update(self.command_bins[ids][full], lin[full], ang[full])
            info = {
                f"reward/{k}": float(np.mean(v[ids] / (steps * self.dt)))
                for k, v in self.ep_sums.items()
            }
            info["episode_length_s"] = float(np.mean(self.episode_step[ids]) * self.dt)
            fail = failures[ids] if failures is not None else np.zeros(len(ids), bool)
            info["failure_rate"] = float(np.mean(fail))
            if self.recovery is not None:
                info["recovery_frac"] = float(np.mean(self.ep_recovering[ids] / steps))
            info["tracking_lin"] = float(np.mean(lin))
            info["tracking_ang"] = float(np.mean(ang))
            judged = self._disturbance_judged(ids)
            if judged.any():
                info["disturbance_judged_failure"] = float(np.mean(fail[judged]))
                info["disturbance_judged_tracking"] = float(np.mean(lin[judged]))
            self._update_disturbance_curriculum(fail[judged], lin[judged], self._judged_population)
            self.num_resets += len(ids)
        for v in self.ep_sums.values():
            v[ids] = 0.0
        self.ep_tracking[ids] = 0.0
        self.commanded_distance[ids] = 0.0
        self.ep_recovering[ids] = 0.0
        if self.recovery is not None:
            self.recovery.reset(ids)

        k = len(ids)
        self.params[ids] = sample_params(cfg.domain_rand, k, self.rng)
        self.joint_factors[ids] = sample_joint_factors(cfg.domain_rand, k, self.rng)
        self.delay[ids] = np.minimum(delay_steps(self.params[ids], cfg.physics_dt), cfg.decimation)
        for i in ids:
            m = self.models[i]
            if self.use_hfield:
                ti = self.terrain_curriculum.types[i]
                lv = self.terrain_curriculum.levels[i]
                va = self.rng.integers(0, cfg.terrain.variants)
                self.tile_index[i] = (ti, lv, va)
                m.hfield_data[:] = self.terrain.hfield_data(ti, lv, va)
            apply_params(m, self._scratch, self.params[i], self._defaults, self.joint_factors[i])

        state = np.zeros((k, sl.nstate))
        if cfg.initial_yaw is None:
            yaw = self.rng.uniform(-np.pi, np.pi, k)
        else:
            yaw = np.full(k, float(cfg.initial_yaw))
        qpos = np.zeros((k, 19))
        ground = self._terrain_heights(np.zeros((self.num_envs, 1)), np.zeros((self.num_envs, 1)))[
            ids, 0
        ]
        qpos[:, 2] = ground + r.trunk_height + 0.04
        qpos[:, 3] = np.cos(yaw / 2)
        qpos[:, 6] = np.sin(yaw / 2)
        q0 = r.default_joint_pos + self.rng.uniform(-0.1, 0.1, (k, 12))
        qpos[:, self.layout.qpos_joints] = q0
        qvel = np.zeros((k, 18))
        qvel[:, 0:3] = self.rng.uniform(-0.2, 0.2, (k, 3))
        state[:, sl.qpos] = qpos
        state[:, sl.qvel] = qvel
        self.state[ids] = state
        self.start_xy[ids] = 0.0
        self.start_yaw[ids] = yaw

        self.commands[ids], self.command_bins[ids] = self.vel_curriculum.sample(k)
        self.command_offset[ids] = 0.0
        self.episode_step[ids] = 0
        self.actions[ids] = 0.0
        self.targets[ids] = r.default_joint_pos
        self.targets_prev[ids] = r.default_joint_pos
        self.targets_prev2[ids] = r.default_joint_pos
        self.applied_targets[ids] = r.default_joint_pos
        self.contact_prev[ids] = False
        self.air_time[ids] = 0.0
        self.duty[ids] = 0.5
        self.force_world[ids] = 0.0
        self.force_history[ids] = 0.0
        self.disturbances.reset(ids)
        self.q_prev[ids] = q0
        self.dq_prev[ids] = 0.0
        self.q_noisy_prev[ids] = q0 - r.default_joint_pos
        self.dq_noisy_prev[ids] = 0.0
        info["terrain_level"] = self.terrain_curriculum.mean_level
        info["disturbance_level"] = self.disturbances.level
        info["command_coverage"] = self.vel_curriculum.coverage
        info["max_command_vx"] = self.vel_curriculum.max_vx
        return info

    def _disturbance_judged(self, ids: np.ndarray) -> np.ndarray:
        """Mask over ``ids``: the episodes the disturbance curriculum judges."""
        t = self.cfg.disturbances.judge_terrain
        types = tuple(self.cfg.terrain.types)
        if t is None or t not in types or len(set(types)) == 1:
            return np.ones(len(ids), bool)
        return self.terrain_curriculum.types[ids] == types.index(t)

    @property
    def _judged_population(self) -> int:
        """How many robots the disturbance curriculum judges (when all of them end)."""
        return max(int(self._disturbance_judged(np.arange(self.num_envs)).sum()), 1)

    def _update_disturbance_curriculum(
        self, fail: np.ndarray, lin: np.ndarray, population: int
    ) -> None:
        """Raise or lower the disturbance level from the judged ending episodes.

        The step is ``level_step`` times the share of the judged ``population`` that
        ended, so the level moves at the same rate whichever robots are judged.
        """
        dcfg = self.cfg.disturbances
        if not dcfg.curriculum or dcfg.mode != "random" or len(fail) == 0:
            return
        d = self.disturbances
        step = dcfg.level_step * len(fail) / population
        if np.mean(fail) <= dcfg.promote_max_failure and np.mean(lin) > dcfg.promote_tracking:
            d.level = d.level + step
        elif np.mean(fail) > dcfg.demote_failure:
            d.level = d.level - step
        d.level = float(np.clip(d.level, dcfg.min_level, 1.0))

    def _observe(self, new: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Build o_t and o^p_t from the current state; ``new`` marks fresh episodes."""
        cfg = self.cfg
        r = self.robot
        n = self.num_envs
        sl = self.sl
        qpos = self.state[:, sl.qpos]
        qvel = self.state[:, sl.qvel]
        quat = qpos[:, 3:7] / np.linalg.norm(qpos[:, 3:7], axis=1, keepdims=True)
        R = quat_to_rotmat_wxyz(quat)
        v_body = np.einsum("nji,nj->ni", R, qvel[:, 0:3])
        w_body = qvel[:, 3:6].copy()
        gravity = -R[:, 2, :]
        if self._actuator_rand:  # what a tilted IMU reads: R_trunk_imu^T x
            R_imu = imu_rotation(self.params)
            w_imu = np.einsum("nji,nj->ni", R_imu, w_body)
            g_imu = np.einsum("nji,nj->ni", R_imu, gravity)
        else:
            w_imu, g_imu = w_body, gravity
        q = qpos[:, self.layout.qpos_joints]
        dq = qvel[:, self.layout.qvel_joints]
        q_rel = q - r.default_joint_pos
        q_prev_rel = np.where(new[:, None], q_rel, self.q_prev - r.default_joint_pos)
        dq_prev = np.where(new[:, None], dq, self.dq_prev)

        nz = cfg.noise
        if nz.enabled:
            u = lambda s, shape: self.noise_rng.uniform(-s, s, shape)
            w_n = w_imu + u(nz.ang_vel, (n, 3))
            g_n = g_imu + u(nz.gravity, (n, 3))
            q_n = q_rel + u(nz.joint_pos, (n, 12))
            dq_n = dq + u(nz.joint_vel, (n, 12))
        else:
            w_n, g_n, q_n, dq_n = w_imu, g_imu, q_rel, dq
        qn_prev = np.where(new[:, None], q_n, self.q_noisy_prev)
        dqn_prev = np.where(new[:, None], dq_n, self.dq_noisy_prev)
        t_ep = self.episode_step * self.dt
        cmd = self.commands + self.command_offset
        obs = build_policy_obs(
            w_n, g_n, q_n, dq_n, qn_prev, dqn_prev, t_ep, cfg.clock_frequency, cmd, self.actions
        )
        clean = build_policy_obs(
            w_body,
            gravity,
            q_rel,
            dq,
            q_prev_rel,
            dq_prev,
            t_ep,
            cfg.clock_frequency,
            cmd,
            self.actions,
        )
        yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
        c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        px = qpos[:, 0:1] + c * self._scan_x - s * self._scan_y
        py = qpos[:, 1:2] + s * self._scan_x + c * self._scan_y
        scan = np.clip(qpos[:, 2:3] - self._terrain_heights(px, py), -1.0, 1.0)
        critic = build_critic_obs(clean, v_body, self.params, self.force_history, scan)
        self._v_body_obs = v_body

        self.q_noisy_prev = q_n
        self.dq_noisy_prev = dq_n
        self.q_prev = q
        self.dq_prev = dq
        self.history = np.roll(self.history, -1, axis=1)
        self.history[:, -1] = obs
        if new.any():
            self.history[new] = obs[new][:, None, :]
        return obs, critic

    # ------------------------------------------------------------ checkpoint
    _PER_ROBOT = (
        "state", "params", "joint_factors", "delay", "tile_index", "commands", "command_bins",
        "command_offset", "episode_step", "actions", "targets", "targets_prev",
        "targets_prev2", "applied_targets", "q_noisy_prev", "dq_noisy_prev", "q_prev",
        "dq_prev", "contact_prev", "air_time", "duty", "force_world", "force_history",
        "history", "start_xy", "start_yaw", "commanded_distance", "ep_tracking", "_v_body_obs",
    )  # fmt: skip

    def state_dict(self) -> dict:
        """Everything a resumed run needs to continue exactly: the per-robot arrays,
        curricula, disturbance schedules and the RNG (numpy arrays and plain data)."""
        return {
            "arrays": {k: np.array(getattr(self, k)) for k in self._PER_ROBOT},
            "ep_sums": {k: v.copy() for k, v in self.ep_sums.items()},
            "velocity_curriculum": self.vel_curriculum.state_dict(),
            "terrain_curriculum": self.terrain_curriculum.state_dict(),
            "disturbances": self.disturbances.state_dict(),
            **self._recovery_state(),
            "rng": self.rng.bit_generator.state,
            "noise_rng": self.noise_rng.bit_generator.state,
        }

    def _recovery_state(self) -> dict:
        if self.recovery is None:
            return {}
        return {
            "recovery": {**self.recovery.state_dict(), "ep_recovering": self.ep_recovering.copy()}
        }

    def load_state_dict(self, s: dict) -> None:
        """Restore :meth:`state_dict` (no :meth:`reset` needed afterwards)."""
        for k in self._PER_ROBOT:
            cur = getattr(self, k)
            if k in ("joint_factors", "start_yaw") and k not in s["arrays"]:
                continue  # a state from before actuator randomization / the leash: defaults
            setattr(self, k, np.array(s["arrays"][k], dtype=cur.dtype).reshape(cur.shape))
        self.ep_sums = {k: np.array(v) for k, v in s["ep_sums"].items()}
        self.vel_curriculum.load_state_dict(s["velocity_curriculum"])
        self.terrain_curriculum.load_state_dict(s["terrain_curriculum"])
        self.disturbances.load_state_dict(s["disturbances"])
        if self.recovery is not None and "recovery" in s:
            self.recovery.load_state_dict(s["recovery"])
            self.ep_recovering[:] = s["recovery"]["ep_recovering"]
        self.rng.bit_generator.state = s["rng"]
        if "noise_rng" in s:
            self.noise_rng.bit_generator.state = s["noise_rng"]
        for i in range(self.num_envs):
            m = self.models[i]
            if self.use_hfield:
                m.hfield_data[:] = self.terrain.hfield_data(*self.tile_index[i])
            apply_params(m, self._scratch, self.params[i], self._defaults, self.joint_factors[i])

    def close(self) -> None:
        """Release the backend's threads."""
        self.backend.close()


def _copy_model(m: mujoco.MjModel) -> mujoco.MjModel:
    import copy

    return copy.copy(m)
