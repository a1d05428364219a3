"""The locomotion environment: smoke over terrains and disturbance modes, delays,
reproducibility, bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hybrid_hac.config import from_dict
from hybrid_hac.errors import ConfigError, InputError
from hybrid_hac.robot import FRICTION_CONES
from hybrid_hac.sim import (
    DisturbanceConfig,
    DisturbanceScript,
    DomainRandConfig,
    EnvConfig,
    ForceSegment,
    Impulse,
    LocomotionEnv,
    NoiseConfig,
    TerrainConfig,
)
from hybrid_hac.sim.config import TERRAIN_TYPES


def _cfg(**kw) -> EnvConfig:
    base = dict(num_envs=4, num_threads=2)
    base.update(kw)
    return EnvConfig(**base)


def _quiet(**kw) -> EnvConfig:
    """No randomization, noise or disturbances, flat ground."""
    base = dict(
        terrain=TerrainConfig(types=("flat",), proportions=(1.0,)),
        domain_rand=DomainRandConfig(enabled=False),
        noise=NoiseConfig(enabled=False),
        disturbances=DisturbanceConfig(mode="none"),
    )
    base.update(kw)
    return _cfg(**base)


@pytest.mark.parametrize("terrain", TERRAIN_TYPES)
@pytest.mark.parametrize("mode", ["random", "scripted", "none"])
def test_smoke_every_terrain_and_disturbance_mode(terrain, mode):
    cfg = _cfg(
        terrain=TerrainConfig(types=(terrain,), proportions=(1.0,), initial_max_level=9),
        disturbances=DisturbanceConfig(mode=mode, curriculum=False),
    )
    env = LocomotionEnv(cfg, seed=3)
    if mode == "scripted":
        env.set_disturbance_script(
            DisturbanceScript(
                segments=(ForceSegment(0.5, 1.5, (20.0, 0.0, 0.0)),),
                impulses=(Impulse(1.0, (0.5, 0.0, 0.0)),),
            )
        )
    obs = env.reset()
    rng = np.random.default_rng(0)
    assert obs["policy"].shape == (4, env.obs_layout.size) == (4, 71)
    assert obs["history"].shape == (4, 10, 71)
    assert obs["critic"].shape == (4, env.critic_obs_layout.size)
    forces = []
    for _ in range(100):  # 2 s
        obs, rew, _, info = env.step(rng.uniform(-1, 1, (4, 12)))
        for k in ("policy", "history", "critic"):
            assert np.isfinite(obs[k]).all()
        assert np.isfinite(rew).all()
        forces.append(info["truth"].force_world.copy())
    for d in env.backend.datas:
        assert all(w.number == 0 for w in d.warning), [w.number for w in d.warning]
    assert env.num_nonfinite_resets == 0
    forces = np.array(forces)
    if mode == "none":
        assert np.all(forces == 0)
    elif mode == "scripted":
        # 20 N along x between 0.5 s and 1.5 s of each episode
        assert np.abs(forces[:, :, 0]).max() == pytest.approx(20.0)
    env.close()


def test_scripted_force_reaches_the_trunk_in_world_and_trunk_frames():
    env = LocomotionEnv(_quiet(disturbances=DisturbanceConfig(mode="scripted")), seed=0)
    env.set_disturbance_script(
        DisturbanceScript(segments=(ForceSegment(0.0, 10.0, (0.0, 0.0, 5.0), frame="trunk"),))
    )
    env.reset()
    _, _, _, info = env.step(np.zeros((4, 12)))
    truth = info["truth"]
    # A trunk-frame force is rotated into the world frame with the trunk's attitude.
    np.testing.assert_allclose(np.linalg.norm(truth.force_world, axis=1), 5.0)
    env.close()


def test_action_delay_shows_up_k_physics_steps_later():
    env = LocomotionEnv(_quiet(num_envs=5), seed=0)
    env.reset()
    env.delay[:] = np.arange(5)  # 0 .. 4 physics steps (0 .. 20 ms)
    zero = np.zeros((5, 12))
    for _ in range(25):
        env.step(zero)
    tau = env.layout.sensors["joint_torque"]
    prev_last = env.backend._sens_out[:, -1, tau].copy()
    env.step(np.ones((5, 12)))
    sub = env.backend._sens_out[:, :, tau].copy()
    env.step(np.ones((5, 12)))
    nxt = env.backend._sens_out[:, :, tau].copy()
    seq = np.concatenate([prev_last[:, None], sub, nxt], axis=1)  # [5, 9, 12]
    jump = np.abs(np.diff(seq, axis=1)).max(axis=2)  # [5, 8]
    # Target step of 0.25 rad -> 7.5 N m at Kp = 30 on some joint; dynamics alone move
    # the torque by far less in 5 ms.
    first = np.argmax(jump > 4.0, axis=1)
    np.testing.assert_array_equal(first, np.arange(5))
    env.close()


def test_seeded_runs_are_reproducible():
    def run(seed):
        env = LocomotionEnv(_cfg(num_envs=3), seed=seed)
        env.reset()
        rng = np.random.default_rng(7)
        for _ in range(30):
            obs, rew, _, _ = env.step(rng.uniform(-1, 1, (3, 12)))
        env.close()
        return obs["critic"], rew

    a, ra = run(5)
    b, rb = run(5)
    c, _ = run(6)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(ra, rb)
    assert not np.array_equal(a, c)


def test_state_dict_round_trip_continues_identically():
    env = LocomotionEnv(_cfg(num_envs=3), seed=1)
    env.reset()
    rng = np.random.default_rng(0)
    for _ in range(10):
        env.step(rng.uniform(-1, 1, (3, 12)))
    saved = env.state_dict()
    acts = rng.uniform(-1, 1, (20, 3, 12))
    ref = [env.step(a)[0]["critic"].copy() for a in acts]
    env2 = LocomotionEnv(_cfg(num_envs=3), seed=1)  # same config, another history
    env2.reset()
    for _ in range(3):
        env2.step(rng.uniform(-1, 1, (3, 12)))
    env2.load_state_dict(saved)
    out = [env2.step(a)[0]["critic"].copy() for a in acts]
    np.testing.assert_array_equal(np.array(ref), np.array(out))
    env.close()
    env2.close()


def test_bad_actions_name_the_robots():
    env = LocomotionEnv(_quiet(), seed=0)
    env.reset()
    a = np.zeros((4, 12))
    a[2, 3] = np.nan
    a[3, 0] = np.inf
    with pytest.raises(InputError, match=r"robot indices \[2, 3\]"):
        env.step(a)
    with pytest.raises(InputError, match=r"expected shape \(4, 12\)"):
        env.step(np.zeros((4, 11)))
    env.close()


def test_unknown_terrain_and_config_key():
    with pytest.raises(ConfigError, match="unknown terrain"):
        TerrainConfig(types=("lava",), proportions=(1.0,))
    with pytest.raises(ConfigError, match="unknown key"):
        from_dict(EnvConfig, {"num_envs": 4, "nmu_envs": 3})
    with pytest.raises(ConfigError, match=r"terrain: unknown key"):
        from_dict(EnvConfig, {"terrain": {"sise": 3.0}})
    with pytest.raises(ConfigError, match="expected an integer"):
        from_dict(EnvConfig, {"num_envs": "many"})


def test_truth_and_observation_frames():
    """The observation's gravity and velocity targets match the trunk's attitude."""
    env = LocomotionEnv(_quiet(num_envs=2), seed=0)
    obs = env.reset()
    for _ in range(50):
        obs, _, _, info = env.step(np.zeros((2, 12)))
    lay = env.obs_layout
    g = obs["policy"][:, lay.slice("gravity")]
    # Standing still and level: gravity points down in the trunk frame.
    np.testing.assert_allclose(g, [[0, 0, -1]] * 2, atol=0.05)
    assert np.all(info["truth"].trunk_height > 0.2)
    np.testing.assert_allclose(obs["base_lin_vel_body"], 0.0, atol=0.05)
    env.close()


def test_config_dataclasses_are_frozen():
    cfg = EnvConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.num_envs = 3  # type: ignore[misc]


def test_proprio_samples_are_consistent_instants():
    """Sample k: the state at the start of physics step k, MuJoCo's gyro there, and the
    joint torque and accelerometer that step realized (see hybrid_hac.sim.sensors)."""
    import mujoco

    env = LocomotionEnv(_cfg(num_envs=2, disturbances=DisturbanceConfig(mode="none")), seed=2)
    env.reset()
    rng = np.random.default_rng(1)
    for _ in range(5):
        env.step(rng.uniform(-1, 1, (2, 12)))
    before = env.state.copy()
    ctrl = env.robot.default_joint_pos + 0.25 * np.clip(rng.uniform(-1, 1, (2, 12)), -10, 10)
    env.delay[:] = 0
    env.step((ctrl - env.robot.default_joint_pos) / 0.25)
    p = env.proprio()
    sl = env.sl
    for i in range(2):
        m = env.models[i]
        d = mujoco.MjData(m)
        d.qpos[:] = before[i, sl.qpos]
        d.qvel[:] = before[i, sl.qvel]
        d.ctrl[:] = ctrl[i]
        mujoco.mj_forward(m, d)
        s = env.layout.sensors
        np.testing.assert_allclose(p["gyro"][i, 0], d.sensordata[s["gyro"]], atol=1e-9)
        np.testing.assert_allclose(
            p["motor_torque"][i, 0], d.sensordata[s["joint_torque"]], atol=1e-9
        )
        np.testing.assert_allclose(p["joint_pos"][i, 0], before[i, sl.qpos][env.layout.qpos_joints])
        # Torque and accelerometer: what the step realized, checked against MuJoCo's
        # own dynamics and site velocities (an implementation independent of
        # hybrid_hac.sim.sensors).
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        v0 = d.qvel.copy()
        rest = d.qfrc_bias - d.qfrc_constraint - d.qfrc_passive
        site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "imu")
        vel0 = np.zeros(6)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, site, vel0, 0)
        R0 = d.site_xmat[site].reshape(3, 3).copy()
        mujoco.mj_step(m, d)
        mujoco.mj_forward(m, d)
        # The motor's torque: M dv / h + bias - constraint + damping dq_end (MuJoCo's
        # implicit step charges the joint's viscous damping at the end velocity);
        # ``rest`` took out the explicit passive force at the start, -damping dq_start.
        motor = M @ (d.qvel - v0) / m.opt.timestep + rest + m.dof_damping * (d.qvel - v0)
        dofs = env.layout.qvel_joints
        np.testing.assert_allclose(p["joint_torque"][i, 0], motor[dofs], atol=1e-6)
        vel1 = np.zeros(6)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, site, vel1, 0)
        a = (vel1[3:] - vel0[3:]) / m.opt.timestep + np.array([0.0, 0.0, 9.81])
        np.testing.assert_allclose(p["accel"][i, 0], R0.T @ a, atol=1e-6)
    assert p["time"].shape == (2, 4)
    np.testing.assert_allclose(np.diff(p["time"], axis=1), 0.005)
    env.close()


def test_rewards_read_joint_speeds_within_the_motor_limits(monkeypatch):
    """A contact-solver spike of 1e6 rad/s in one physics substep reaches the rewards as
    the motor's velocity limit, so tau dq stays within the actuator's power."""
    import hybrid_hac.sim.env as env_mod

    env = LocomotionEnv(_quiet(), seed=0)
    env.reset()
    seen = []
    real_step, real_rewards = env.backend.step, env_mod.compute_rewards

    def spiking_step(state, control):
        states, sens = real_step(state, control)
        j = env.sl.qvel.start + env.layout.qvel_joints[2]  # FR calf
        states[0, 1, j] = 1e6  # a middle substep: the final state stays finite
        return states, sens

    def spy(inputs, cfg, terms):
        seen.append(inputs)
        return real_rewards(inputs, cfg, terms)

    monkeypatch.setattr(env.backend, "step", spiking_step)
    monkeypatch.setattr(env_mod, "compute_rewards", spy)
    _, reward, _, _ = env.step(np.zeros((4, 12)))
    r = env.robot
    x = seen[0]
    assert np.all(np.abs(x.dq) <= r.velocity_limits + 1e-12)
    assert np.all(np.abs(x.power) <= r.torque_limits * r.velocity_limits + 1e-9)
    assert np.isfinite(reward).all() and reward[0] >= env.cfg.rewards.step_reward_floor
    env.close()


@pytest.mark.parametrize("cone", sorted(FRICTION_CONES))
@pytest.mark.parametrize("terrain", [("flat",), ("rough_slope",)])
def test_every_robot_model_gets_the_configured_friction_cone(cone, terrain):
    """``EnvConfig.friction_cone`` reaches every robot's model, on the plane and on the
    height field; a name that is not a cone is refused by the config."""
    cfg = _quiet(
        num_envs=2,
        friction_cone=cone,
        terrain=TerrainConfig(types=terrain, proportions=(1.0,)),
    )
    env = LocomotionEnv(cfg, seed=0)
    try:
        assert [m.opt.cone for m in env.models] == [FRICTION_CONES[cone]] * 2
    finally:
        env.close()
    with pytest.raises(ConfigError, match="friction_cone"):
        from_dict(EnvConfig, {"friction_cone": "round"})


def test_set_command_offset_reaches_the_newest_observation_and_the_next():
    """The residual is in the command part of the newest history entry at once (the
    low level acting now reads c + a') and in the observations built after it."""
    env = LocomotionEnv(
        _cfg(num_envs=2, terrain=TerrainConfig(types=("flat",), proportions=(1.0,))), seed=0
    )
    env.reset()
    cmd = env.obs_layout.slice("command")
    offset = np.array([[0.3, -0.2, 0.1], [0.0, 0.5, 0.0]])
    env.set_command_offset(offset)
    np.testing.assert_allclose(env.history[:, -1, cmd], env.commands + offset, atol=1e-6)
    np.testing.assert_allclose(env.history[:, -2, cmd], env.commands, atol=1e-6)
    obs, *_ = env.step(np.zeros((2, 12)))
    np.testing.assert_allclose(obs["policy"][:, cmd], env.commands + offset, atol=1e-6)
    env.close()
