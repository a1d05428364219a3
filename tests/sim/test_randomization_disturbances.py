"""Statistics of the domain randomization and the disturbance schedules; terrain grids."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from hybrid_hac.policy.layouts import ACTUATOR_PARAMS, PRIVILEGED_PARAMS
from hybrid_hac.robot import load_robot
from hybrid_hac.sim.config import (
    ActuatorRandConfig,
    CommandConfig,
    DisturbanceConfig,
    DomainRandConfig,
    TerrainConfig,
)
from hybrid_hac.sim.curriculum import TerrainCurriculum, VelocityCurriculum
from hybrid_hac.sim.disturbances import RandomDisturbances
from hybrid_hac.sim.randomization import (
    ModelDefaults,
    apply_params,
    damping_ratio_for_restitution,
    delay_steps,
    imu_quat_wxyz,
    imu_rotation,
    param_names,
    sample_joint_factors,
    sample_params,
)
from hybrid_hac.sim.terrain import TerrainBank, generate_tile

RANGES = {
    "friction": (0.2, 1.2),
    "restitution": (0.0, 0.2),
    "trunk_mass_delta": (-1.0, 3.0),
    "com_x": (-0.03, 0.03),
    "com_y": (-0.03, 0.03),
    "com_z": (-0.03, 0.03),
    "inertia_scale": (0.95, 1.05),
    "kp_factor": (0.8, 1.2),
    "kd_factor": (0.8, 1.2),
    "motor_strength": (0.9, 1.1),
    "action_delay": (0.0, 0.02),
}


def test_every_parameter_stays_in_and_covers_its_range():
    p = sample_params(DomainRandConfig(), 20000, np.random.default_rng(0))
    assert set(RANGES) == set(PRIVILEGED_PARAMS)
    for i, name in enumerate(PRIVILEGED_PARAMS):
        lo, hi = RANGES[name]
        col = p[:, i]
        assert col.min() >= lo and col.max() <= hi, name
        span = hi - lo
        assert col.min() < lo + 0.01 * span and col.max() > hi - 0.01 * span, name
        # uniform: each tenth of the range holds about 10 % of the draws
        hist, _ = np.histogram(col, bins=10, range=(lo, hi))
        assert hist.min() > 0.08 * len(col), name
    d = delay_steps(p, 0.005)
    assert set(np.unique(d)) == {0, 1, 2, 3, 4}


def test_friction_skew_draws_the_slippery_end_more_often_in_the_same_range():
    """P(f <= lo + q (hi - lo)) = q ** (1 / skew): at skew 2, the lowest quarter of
    [0.2, 1.2] (f <= 0.45) half the time, the lowest 6 % (f <= 0.26) 24.5 %; skew 1 is
    the uniform draw of Table III, draw for draw; a skew <= 0 is an error naming it."""
    from hybrid_hac.errors import ConfigError

    idx = PRIVILEGED_PARAMS.index("friction")
    f = sample_params(DomainRandConfig(friction_skew=2.0), 40000, np.random.default_rng(1))[:, idx]
    assert 0.2 <= f.min() and f.max() <= 1.2
    assert abs(np.mean(f <= 0.45) - 0.5) < 0.01
    assert abs(np.mean(f <= 0.26) - np.sqrt(0.06)) < 0.01
    assert abs(f.mean() - (0.2 + 1.0 / 3.0)) < 0.005  # lo + (hi - lo) E[u^2]
    uni = sample_params(DomainRandConfig(), 1000, np.random.default_rng(2))
    ref = np.random.default_rng(2).uniform(0.2, 1.2, size=1000)
    np.testing.assert_array_equal(uni[:, idx], ref)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ConfigError, match=r"domain_rand\.friction_skew"):
            DomainRandConfig(friction_skew=bad)


def test_parameters_are_written_into_the_model():
    robot = load_robot("go1")
    m = robot.mujoco_model()
    d = mujoco.MjData(m)
    trunk = robot.mujoco_layout.trunk_body
    defaults = ModelDefaults.from_model(m, trunk, robot.kp, robot.kd)
    p = sample_params(DomainRandConfig(), 1, np.random.default_rng(1))[0]
    apply_params(m, d, p, defaults)
    idx = {n: i for i, n in enumerate(PRIVILEGED_PARAMS)}
    assert m.body_mass[trunk] == pytest.approx(defaults.trunk_mass + p[idx["trunk_mass_delta"]])
    np.testing.assert_allclose(
        m.body_inertia[trunk], defaults.trunk_inertia * p[idx["inertia_scale"]]
    )
    assert np.all(m.geom_friction[:, 0] == p[idx["friction"]])
    kp = robot.kp * p[idx["kp_factor"]] * p[idx["motor_strength"]]
    np.testing.assert_allclose(m.actuator_gainprm[:, 0], kp)
    np.testing.assert_allclose(m.actuator_biasprm[:, 1], -kp)


ACTUATOR_RANGES = {
    "joint_damping": (0.0, 2.5),
    "joint_friction": (0.0, 0.6),
    "armature": (0.0, 0.02),
    "imu_x": (-0.03, 0.03),
    "imu_y": (-0.03, 0.03),
    "imu_z": (-0.03, 0.03),
    "imu_roll": (-0.035, 0.035),
    "imu_pitch": (-0.035, 0.035),
}


def _actuator_cfg(**kw) -> DomainRandConfig:
    return DomainRandConfig(actuator=ActuatorRandConfig(enabled=True, **kw))


def test_actuator_columns_follow_table_iii_without_changing_its_draws():
    """With actuator randomization the first 11 columns are the draws of a run without
    it (same seed), and each actuator column covers its range uniformly."""
    off = sample_params(DomainRandConfig(), 20000, np.random.default_rng(3))
    on = sample_params(_actuator_cfg(), 20000, np.random.default_rng(3))
    assert off.shape == (20000, 11) and on.shape == (20000, 19)
    np.testing.assert_array_equal(on[:, :11], off)
    assert param_names(_actuator_cfg()) == PRIVILEGED_PARAMS + ACTUATOR_PARAMS
    assert set(ACTUATOR_RANGES) == set(ACTUATOR_PARAMS)
    for i, name in enumerate(ACTUATOR_PARAMS):
        lo, hi = ACTUATOR_RANGES[name]
        col = on[:, 11 + i]
        assert col.min() >= lo and col.max() <= hi, name
        hist, _ = np.histogram(col, bins=10, range=(lo, hi))
        assert hist.min() > 0.08 * len(col), name
    off_all = DomainRandConfig(enabled=False, actuator=ActuatorRandConfig(enabled=True))
    nominal = sample_params(off_all, 3, np.random.default_rng(0))
    assert nominal.shape == (3, 19) and np.all(nominal[:, 11:] == 0.0)
    assert np.all(sample_joint_factors(off_all, 3, np.random.default_rng(0)) == 1.0)


def test_actuator_parameters_are_written_per_joint():
    """dof_damping / dof_frictionloss / dof_armature of each joint = the robot's value x
    that joint's factor (in 1 +- spread), in canonical joint order; the IMU site moves by
    the offset and turns by R_y(pitch) R_x(roll)."""
    from hybrid_hac.robot import quat_to_rotmat_wxyz

    robot = load_robot("go1")
    m = robot.mujoco_model()
    d = mujoco.MjData(m)
    lay = robot.mujoco_layout
    defaults = ModelDefaults.from_model(m, lay.trunk_body, robot.kp, robot.kd, lay.qvel_joints)
    cfg = _actuator_cfg()
    rng = np.random.default_rng(5)
    p = sample_params(cfg, 1, rng)[0]
    f = sample_joint_factors(cfg, 1, rng)[0]
    assert f.shape == (3, 12) and np.all(np.abs(f - 1.0) <= 0.25) and f.std() > 0
    site_pos0 = m.site_pos[defaults.imu_site].copy()
    apply_params(m, d, p, defaults, f)
    idx = {n: i for i, n in enumerate(PRIVILEGED_PARAMS + ACTUATOR_PARAMS)}
    dofs = lay.qvel_joints
    np.testing.assert_allclose(m.dof_damping[dofs], p[idx["joint_damping"]] * f[0])
    np.testing.assert_allclose(m.dof_frictionloss[dofs], p[idx["joint_friction"]] * f[1])
    np.testing.assert_allclose(m.dof_armature[dofs], p[idx["armature"]] * f[2])
    off = p[[idx["imu_x"], idx["imu_y"], idx["imu_z"]]]
    np.testing.assert_allclose(m.site_pos[defaults.imu_site], site_pos0 + off)
    R_site = quat_to_rotmat_wxyz(m.site_quat[defaults.imu_site])
    np.testing.assert_allclose(R_site, imu_rotation(p[None])[0], atol=1e-12)


def test_imu_rotation_hand_worked():
    """roll 0.1 alone is R_x(0.1): gravity (0, 0, -1) in the trunk reads
    R^T g = (0, -sin 0.1, -cos 0.1) in the IMU; pitch 0.2 alone is R_y(0.2): the trunk's
    x axis reads (cos 0.2, 0, sin 0.2). The quaternion form gives the same matrix."""
    from hybrid_hac.robot import quat_to_rotmat_wxyz

    n = len(PRIVILEGED_PARAMS + ACTUATOR_PARAMS)
    idx = {k: i for i, k in enumerate(PRIVILEGED_PARAMS + ACTUATOR_PARAMS)}
    p = np.zeros((3, n))
    p[0, idx["imu_roll"]] = 0.1
    p[1, idx["imu_pitch"]] = 0.2
    p[2, idx["imu_roll"]], p[2, idx["imu_pitch"]] = -0.03, 0.02
    R = imu_rotation(p)
    np.testing.assert_allclose(R[0].T @ [0, 0, -1.0], [0, -np.sin(0.1), -np.cos(0.1)])
    np.testing.assert_allclose(R[1].T @ [1.0, 0, 0], [np.cos(0.2), 0, np.sin(0.2)])
    np.testing.assert_allclose(quat_to_rotmat_wxyz(imu_quat_wxyz(p)), R, atol=1e-12)
    np.testing.assert_allclose(imu_rotation(np.zeros((2, 11))), np.tile(np.eye(3), (2, 1, 1)))


def test_tilted_imu_gyro_is_what_the_policy_reads():
    """Independent implementations agree: MuJoCo's gyro sensor at the tilted IMU site
    equals R_trunk_imu^T omega_trunk, the rotation the environment applies to the body
    rate in the policy's observation (noise off); gravity turns the same way."""
    from hybrid_hac.sim import EnvConfig, LocomotionEnv, NoiseConfig, TerrainConfig

    cfg = EnvConfig(
        num_envs=3,
        num_threads=1,
        terrain=TerrainConfig(types=("flat",), proportions=(1.0,)),
        noise=NoiseConfig(enabled=False),
        domain_rand=_actuator_cfg(imu_tilt=(-0.3, 0.3)),
    )
    env = LocomotionEnv(cfg, seed=2)
    env.reset()
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs, *_ = env.step(rng.uniform(-1, 1, (3, 12)))
    from hybrid_hac.robot import quat_to_rotmat_wxyz

    lay, sl = env.obs_layout, env.sl
    R = imu_rotation(env.params)
    assert np.abs(R - np.eye(3)).max() > 0.05  # the IMUs are tilted
    # MuJoCo's gyro sensor on robot 0's current state against our rotation of its
    # body rate.
    model, data = env.models[0], mujoco.MjData(env.models[0])
    data.qpos[:] = env.state[0, sl.qpos]
    data.qvel[:] = env.state[0, sl.qvel]
    mujoco.mj_forward(model, data)
    gyro = data.sensordata[lay_sensors(env)["gyro"]]
    w_body = data.qvel[3:6]
    assert np.abs(w_body).max() > 0.01  # the robot moves
    np.testing.assert_allclose(gyro, R[0].T @ w_body, atol=1e-9)
    # the policy's observation of the same state (noise off) reads the same rotation
    pol = obs["policy"]
    np.testing.assert_allclose(pol[0, lay.slice("ang_vel")], R[0].T @ w_body, atol=1e-5)
    quat = env.state[:, sl.qpos][:, 3:7]
    Rw = quat_to_rotmat_wxyz(quat / np.linalg.norm(quat, axis=1, keepdims=True))
    g = pol[:, lay.slice("gravity")]
    np.testing.assert_allclose(g, np.einsum("nji,nj->ni", R, -Rw[:, 2, :]), atol=1e-5)


def lay_sensors(env) -> dict:
    """Sensor name -> slice of ``sensordata`` of the environment's robot model."""
    return env.layout.sensors


def test_restitution_mapping_hand_worked():
    # e = exp(-zeta pi / sqrt(1 - zeta^2)) inverted: e = 0.2 -> zeta = 0.4559
    assert damping_ratio_for_restitution(0.0) == pytest.approx(1.0)
    zeta = float(damping_ratio_for_restitution(0.2))
    assert zeta == pytest.approx(0.4559, abs=1e-4)
    assert np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2)) == pytest.approx(0.2)


def test_persistent_forces_redrawn_every_4s_and_impulses_every_10s():
    cfg = DisturbanceConfig(curriculum=False)
    n = 64
    dist = RandomDisturbances(cfg, n, np.random.default_rng(0))
    dist.reset(np.arange(n))
    dt = 0.02
    last = np.zeros((n, 3))
    redraws = [[] for _ in range(n)]
    impulses = [[] for _ in range(n)]
    for k in range(int(40 / dt)):
        t = np.full(n, k * dt)
        hit, dv, dw = dist.step(t)
        changed = np.any(dist.force_world != last, axis=1)
        last = dist.force_world.copy()
        for i in np.flatnonzero(changed):
            redraws[i].append(k * dt)
        for i in np.flatnonzero(hit):
            impulses[i].append(k * dt)
            assert np.linalg.norm(dv[i]) <= cfg.impulse_lin_max + 1e-9
            assert np.linalg.norm(dw[i]) <= cfg.impulse_ang_max + 1e-9
    for i in range(n):
        np.testing.assert_allclose(np.diff(redraws[i]), 4.0, atol=dt + 1e-9)
        np.testing.assert_allclose(np.diff(impulses[i]), 10.0, atol=dt + 1e-9)
        assert len(impulses[i]) == 4
    assert np.linalg.norm(dist.force_world, axis=1).max() <= cfg.force_max + 1e-9
    # The magnitude covers its range.
    mags = np.linalg.norm(dist.force_world, axis=1)
    assert mags.max() > 0.7 * cfg.force_max


def test_terrain_tiles_and_height_lookup():
    cfg = TerrainConfig(variants=1)
    bank = TerrainBank(cfg, seed=0)
    n = bank.n
    assert bank.tiles.shape == (6, 10, 1, n, n)
    # The spawn square is flat at zero for every type and level.
    c = n // 2
    assert np.all(bank.tiles[:, :, :, c - 4 : c + 5, c - 4 : c + 5] == 0.0)
    # Harder stairs have higher steps: one tread out of the spawn square.
    stairs = cfg.types.index("stairs_up")
    h_easy = bank.tiles[stairs, 0, 0].max()
    h_hard = bank.tiles[stairs, 9, 0].max()
    assert h_hard > h_easy > 0
    # Bilinear lookup reproduces grid values at grid points and interpolates midway.
    idx = np.array([[stairs, 9, 0]])
    x = np.array([[-4.0, -3.9, -3.95]])
    y = np.array([[-4.0, -4.0, -4.0]])
    h = bank.heights_at(idx, x, y)
    tile = bank.tiles[stairs, 9, 0]
    assert h[0, 0] == pytest.approx(tile[0, 0])
    assert h[0, 1] == pytest.approx(tile[0, 1])
    assert h[0, 2] == pytest.approx(0.5 * (tile[0, 0] + tile[0, 1]))
    assert bank.heights_at(idx, np.array([[9.0]]), np.array([[0.0]]))[0, 0] == 0.0
    with pytest.raises(Exception, match="unknown"):
        generate_tile(cfg, "lava", 0, np.random.default_rng(0))


def test_mujoco_collides_with_the_same_heights():
    """A foot resting on a stair tread sits at the bank's height (one grid of truth)."""
    from hybrid_hac.sim import EnvConfig, LocomotionEnv, NoiseConfig

    cfg = EnvConfig(
        num_envs=1,
        terrain=TerrainConfig(types=("smooth_slope",), proportions=(1.0,), level=9),
        noise=NoiseConfig(enabled=False),
        disturbances=DisturbanceConfig(mode="none"),
        domain_rand=DomainRandConfig(enabled=False),
    )
    env = LocomotionEnv(cfg, seed=0)
    env.reset()
    m = env.models[0]
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    ray_from = np.array([2.0, 1.0, 2.0])
    geomid = np.zeros(1, np.int32)
    dist = mujoco.mj_ray(m, d, ray_from, np.array([0, 0, -1.0]), None, 1, -1, geomid)
    z_mujoco = ray_from[2] - dist
    z_bank = env.terrain.heights_at(env.tile_index, np.array([[2.0]]), np.array([[1.0]]))[0, 0]
    assert z_mujoco == pytest.approx(z_bank, abs=0.01)
    env.close()


def test_velocity_curriculum_grows_from_good_bins():
    cur = VelocityCurriculum(CommandConfig(), np.random.default_rng(0))
    start = cur.coverage
    cmd, bins = cur.sample(5000)
    ok = bins[:, 0] >= 0
    # Bins whose centre is within the initial +-1 are enabled (bin width 4/21).
    half_bin = 2.0 / 21
    assert np.abs(cmd[ok, 0]).max() <= 1.0 + half_bin
    assert np.abs(cmd[ok, 2]).max() <= 1.0 + half_bin
    assert np.mean(~ok) == pytest.approx(0.1, abs=0.02)  # standing commands
    edge = bins[ok][np.argmax(cmd[ok, 0])]
    cur.update(edge[None], np.array([0.9]), np.array([0.9]))
    assert cur.coverage > start
    cur.update(edge[None], np.array([0.5]), np.array([0.9]))  # poor tracking: no change
    c2 = cur.coverage
    cur.update(edge[None], np.array([0.5]), np.array([0.9]))
    assert cur.coverage == c2


def test_velocity_curriculum_reach_is_the_outer_enabled_bin_edge():
    cur = VelocityCurriculum(CommandConfig(), np.random.default_rng(0))
    # 21 bins of 4/21 m/s over [-2, 2]; the centres within +-1 are rows 5..15, whose outer
    # edges are -2 + 5 * 4/21 = -22/21 and -2 + 16 * 4/21 = 22/21
    assert cur.vx_reach == pytest.approx((-22 / 21, 22 / 21))
    # a well-tracked episode in the top row (15) opens row 16: forward edge 26/21
    cur.update(np.array([[15, 10]]), np.array([0.9]), np.array([0.9]))
    assert cur.vx_reach == pytest.approx((-22 / 21, 26 / 21))


def test_terrain_curriculum_promotes_and_demotes():
    cfg = TerrainConfig(initial_max_level=0)
    cur = TerrainCurriculum(cfg, 10, np.random.default_rng(0))
    ids = np.arange(10)
    cur.update(ids, np.full(10, 3.5), np.full(10, 10.0))
    assert np.all(cur.levels == 1)
    cur.update(ids, np.full(10, 1.0), np.full(10, 10.0))  # walked < 40 % of 10 m
    assert np.all(cur.levels == 0)
    # Proportions of types follow the config.
    cur = TerrainCurriculum(cfg, 1000, np.random.default_rng(0))
    share = np.bincount(cur.types, minlength=6) / 1000
    np.testing.assert_allclose(share, np.array(cfg.proportions) / sum(cfg.proportions), atol=0.002)


def test_disturbance_curriculum_rises_falls_and_keeps_its_floor():
    from hybrid_hac.sim import EnvConfig, LocomotionEnv, TerrainConfig

    env = LocomotionEnv(
        EnvConfig(num_envs=4, terrain=TerrainConfig(types=("flat",), proportions=(1.0,))),
        seed=0,
    )
    d = env.disturbances
    assert d.level == pytest.approx(0.2)  # starts at the floor
    good = (np.zeros(4, bool), np.full(4, 0.9))  # nobody failed, tracking 0.9
    env._update_disturbance_curriculum(*good, 4)
    assert d.level == pytest.approx(0.25)  # + level_step * 4/4
    env._update_disturbance_curriculum(np.zeros(2, bool), np.full(2, 0.9), 4)
    assert d.level == pytest.approx(0.275)  # half the robots ended: half a step
    bad = (np.ones(4, bool), np.full(4, 0.9))  # all failed
    for _ in range(5):
        env._update_disturbance_curriculum(*bad, 4)
    assert d.level == pytest.approx(0.2)  # never below the floor
    mixed = (np.array([True, False, False, False]), np.full(4, 0.3))  # poor tracking
    env._update_disturbance_curriculum(*mixed, 4)
    assert d.level == pytest.approx(0.2)
    env.close()


def test_disturbance_curriculum_judges_the_flat_robots_only():
    """With several terrains, only the flat type's episodes move the level, at the
    rate of the share of flat robots that ended."""
    from hybrid_hac.sim import EnvConfig, LocomotionEnv, TerrainConfig
    from hybrid_hac.sim.config import ConfigError, DisturbanceConfig

    tcfg = TerrainConfig(types=("flat", "stairs_up"), proportions=(0.5, 0.5), size=4.0)
    env = LocomotionEnv(EnvConfig(num_envs=4, terrain=tcfg), seed=0)
    types = env.terrain_curriculum.types
    assert sorted(types.tolist()) == [0, 0, 1, 1]
    ids = np.arange(4)
    judged = env._disturbance_judged(ids)
    np.testing.assert_array_equal(judged, types == 0)
    assert env._judged_population == 2
    # Flat robots all fine, stairs robots all failed: the level rises a full step
    # (both flat robots ended = the whole judged population).
    fail = types == 1
    env._update_disturbance_curriculum(fail[judged], np.full(2, 0.9), env._judged_population)
    assert env.disturbances.level == pytest.approx(0.25)
    env.close()
    with pytest.raises(ConfigError, match="judge_terrain"):
        DisturbanceConfig(judge_terrain="lava")
