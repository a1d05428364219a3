"""MuJoCo Warp backend against CPU MuJoCo, on Warp's CPU device.

Parity: the same environment (same seed, so the same per-robot randomized models,
initial states and action delays; sensor noise and disturbances off) is built twice,
once per backend, and driven by the same small actions (a standing robot whose joint
targets swing by 0.075 rad at 1 Hz) for 50 policy steps (1 s, 200 physics steps).
Trunk positions, orientations and joint positions are compared at every policy step.

The constraint solver runs to convergence here (50 Newton and line-search
iterations): with the environment's default 4 iterations each engine stops at its
own unconverged solution (MJWarp's Newton solver and line search are not CPU
MuJoCo's), and over 1 s of contacts the robots drift apart by up to 4 cm and 0.1 rad
on flat ground (docs/warp_backend.md); that is a property of the solver setting, not
something a test can bound. Converged, what is left is float32 against float64 (flat
ground: 2e-7 m, 1e-6 rad measured) and MJWarp's height-field collider, which finds
other contact points than CPU MuJoCo's on an incline (2 mm, 5 mrad trunk, 33 mrad
joints measured). The tolerances are a few times those; a control run with one
robot's trunk 2 kg too heavy exceeds the flat ones.

Kernel compilation: the first Warp step compiles MJWarp's kernels for the CPU (about
60 s on a cold cache on a 2-core machine; cached in ``wp.config.kernel_cache_dir``,
``~/.cache/warp``); all tests here share one process and that cache.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco_warp")

import mujoco

from hybrid_hac.errors import ConfigError
from hybrid_hac.sim import warp_backend
from hybrid_hac.sim.config import (
    ActuatorRandConfig,
    DisturbanceConfig,
    DomainRandConfig,
    EnvConfig,
    NoiseConfig,
    TerrainConfig,
)
from hybrid_hac.sim.env import LocomotionEnv

STEPS = 50
NUM_ROBOTS = 3
FLAT = TerrainConfig(types=("flat",), proportions=(1.0,))
SLOPE = TerrainConfig(
    types=("smooth_slope",), proportions=(1.0,), variants=1, level=3, curriculum=False
)
# (trunk position [m], trunk orientation [rad], joint position [rad]), max over the run
TOLERANCE = {"flat": (1e-4, 1e-3, 1e-3), "slope": (0.01, 0.02, 0.1)}
SOLVER_ITERATIONS = 50  # converged (see the module docstring)
SLOPE_X = (0.0, 1.5, -1.5)  # [m] robot 0 on the flat spawn square, 1 and 2 on the slope


def _cfg(backend: str, terrain: TerrainConfig) -> EnvConfig:
    # Table III randomization; on the slope friction >= 0.8, so no robot slides off
    # the incline within the second. On flat ground also the actuator randomization
    # (per-robot joint damping, Coulomb friction, armature and IMU site), which the
    # Warp backend carries per world.
    if terrain is SLOPE:
        rand = DomainRandConfig(friction=(0.8, 1.2))
    else:
        rand = DomainRandConfig(actuator=ActuatorRandConfig(enabled=True))
    return EnvConfig(
        num_envs=NUM_ROBOTS,
        terrain=terrain,
        domain_rand=rand,
        solver_iterations=SOLVER_ITERATIONS,
        ls_iterations=SOLVER_ITERATIONS,
        noise=NoiseConfig(enabled=False),
        disturbances=DisturbanceConfig(mode="none"),
        num_threads=1,
        backend=backend,
        warp_device="cpu",
        initial_yaw=0.0,
    )


def _actions(k: int) -> np.ndarray:
    """[N, 12] small smooth actions at policy step k (0.3 x 0.25 rad at 1 Hz)."""
    t = k * 0.02
    phase = 0.5 * np.arange(12)[None, :] + np.arange(NUM_ROBOTS)[:, None]
    return 0.3 * np.sin(2 * np.pi * t + phase)


def _on_slope(envs: dict[str, LocomotionEnv]) -> None:
    """Put robots 1 and 2 on the slope, let them settle (CPU MuJoCo, default pose, 0.5 s)
    and give both environments that settled state."""
    ref = envs["mujoco"]
    sl, r = ref.sl, ref.robot
    x = np.asarray(SLOPE_X)
    ground = ref._terrain_heights(x[:, None], np.zeros((NUM_ROBOTS, 1)))[:, 0]
    state = ref.state.copy()
    state[:, sl.qpos.start] = x
    state[:, sl.qpos.start + 2] = ground + r.trunk_height + 0.04 + 0.25 * np.abs(ground)
    ctrl = np.zeros((NUM_ROBOTS, 100, sl.ncontrol))
    ctrl[:, :, sl.ctrl] = r.default_joint_pos
    states, _ = ref.backend.step(state, ctrl)
    settled = states[:, -1].copy()
    settled[:, sl.time] = 0.0
    for e in envs.values():
        e.state[:] = settled


def _quat_angle(q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Rotation angle [rad] between unit quaternions (w, x, y, z), [..., 4] -> [...]."""
    w0, v0 = q0[..., 0], q0[..., 1:]
    w1, v1 = q1[..., 0], q1[..., 1:]
    vec = w0[..., None] * v1 - w1[..., None] * v0 - np.cross(v0, v1)  # vec(conj(q0) q1)
    return 2 * np.arcsin(np.clip(np.linalg.norm(vec, axis=-1), 0.0, 1.0))


def _run(terrain: TerrainConfig, mutate=None) -> dict:
    envs = {b: LocomotionEnv(_cfg(b, terrain), seed=0) for b in ("mujoco", "warp")}
    first = {b: e.reset() for b, e in envs.items()}
    if terrain is SLOPE:
        _on_slope(envs)
    if mutate is not None:
        mutate(envs["warp"])
    lay = envs["mujoco"].layout
    sl = envs["mujoco"].sl
    err = {"pos": [], "ang": [], "joint": [], "reward": []}
    outs = {}
    for k in range(STEPS):
        a = _actions(k)
        outs = {b: e.step(a) for b, e in envs.items()}
        for b, (_, _, done, _) in outs.items():
            assert not done.any(), f"{b}: a robot fell or timed out at step {k}"
        q0 = envs["mujoco"].state[:, sl.qpos]
        q1 = envs["warp"].state[:, sl.qpos]
        err["pos"].append(np.abs(q0[:, :3] - q1[:, :3]).max(axis=1))
        err["ang"].append(_quat_angle(q0[:, 3:7], q1[:, 3:7]))
        err["joint"].append(np.abs(q0[:, lay.qpos_joints] - q1[:, lay.qpos_joints]).max(axis=1))
        err["reward"].append(np.abs(outs["mujoco"][1] - outs["warp"][1]))
    res = {k: np.array(v) for k, v in err.items()}  # [STEPS, N]
    res["first"], res["outs"], res["envs"] = first, outs, envs
    return res


@pytest.fixture(scope="module")
def flat_run():
    res = _run(FLAT)
    yield res
    for e in res["envs"].values():
        e.close()


@pytest.fixture(scope="module")
def slope_run():
    res = _run(SLOPE)
    yield res
    for e in res["envs"].values():
        e.close()


def _assert_within(res: dict, tol: tuple[float, float, float]) -> None:
    worst = (res["pos"].max(), res["ang"].max(), res["joint"].max())
    for name, w, t in zip(("trunk position [m]", "orientation [rad]", "joints [rad]"), worst, tol):
        assert w <= t, f"{name}: backends differ by {w:.3g} > {t} over {STEPS} policy steps"


def test_trajectories_match_on_flat_ground(flat_run):
    _assert_within(flat_run, TOLERANCE["flat"])


def test_trajectories_match_on_a_heightfield_slope(slope_run):
    envs = slope_run["envs"]
    # robots 1 and 2 stand on the incline (0.13 rise/run), not on the flat spawn square
    x = np.asarray(SLOPE_X)[:, None] + np.array([[-0.2, 0.2]])
    ground = envs["warp"]._terrain_heights(x, np.zeros_like(x))
    assert np.all(np.abs(ground[1:, 1] - ground[1:, 0]) > 0.04)
    _assert_within(slope_run, TOLERANCE["slope"])


def test_each_robot_keeps_its_own_height_field(slope_run):
    b = slope_run["envs"]["warp"].backend
    dev = b.model.hfield_data.numpy().reshape(NUM_ROBOTS, -1)
    for i, m in enumerate(b.models):
        np.testing.assert_array_equal(dev[i], m.hfield_data.astype(np.float32))
    dataid = b.model.geom_dataid.numpy()[:, b._hfield_geoms[0]]
    np.testing.assert_array_equal(dataid, np.arange(NUM_ROBOTS))


def test_randomized_parameters_reach_each_world(flat_run):
    b = flat_run["envs"]["warp"].backend
    tb = flat_run["envs"]["warp"].layout.trunk_body
    mass = b.model.body_mass.numpy()[:, tb]
    np.testing.assert_allclose(mass, [m.body_mass[tb] for m in b.models], rtol=1e-6)
    assert np.ptp(mass) > 0.01  # the robots' trunk masses were drawn differently
    fr = b.model.geom_friction.numpy()[:, 0, 0]
    np.testing.assert_allclose(fr, [m.geom_friction[0, 0] for m in b.models], rtol=1e-6)


def test_observation_and_reward_layouts_are_the_same(flat_run):
    envs, first, outs = flat_run["envs"], flat_run["first"], flat_run["outs"]
    assert envs["mujoco"].obs_layout == envs["warp"].obs_layout
    assert envs["mujoco"].critic_obs_layout == envs["warp"].critic_obs_layout
    assert envs["mujoco"].sl == envs["warp"].sl
    for obs_cpu, obs_warp in (
        (first["mujoco"], first["warp"]),
        (outs["mujoco"][0], outs["warp"][0]),
    ):
        assert obs_cpu.keys() == obs_warp.keys()
        for k in obs_cpu:
            assert obs_cpu[k].shape == obs_warp[k].shape, k
            assert obs_cpu[k].dtype == obs_warp[k].dtype, k
    (_, r0, d0, i0), (_, r1, d1, i1) = outs["mujoco"], outs["warp"]
    assert r0.shape == r1.shape == (NUM_ROBOTS,) and r0.dtype == r1.dtype
    assert d0.dtype == d1.dtype and i0.keys() == i1.keys()
    assert i0["reward_terms"].keys() == i1["reward_terms"].keys()
    assert flat_run["reward"].max() < 1e-4  # same rewards too (contact flags included)
    # the sensors the env reads (contacts, torques, IMU) come through
    for k, v in envs["mujoco"].proprio().items():
        assert envs["warp"].proprio()[k].shape == v.shape, k


def test_no_overflow_or_warning(flat_run, slope_run):
    for res in (flat_run, slope_run):
        d = res["envs"]["warp"].backend.datas[0]
        assert all(w.number == 0 for w in d.warning), [w.number for w in d.warning]


def test_a_wrong_parameter_exceeds_the_tolerance():
    """Control run: the tolerances detect a trunk 2 kg off in one robot's Warp world."""

    def heavier(env):
        # robot 1 has just been reset: the backend re-sends its model at the next step
        env.models[1].body_mass[env.layout.trunk_body] += 2.0

    res = _run(FLAT, mutate=heavier)
    tol = TOLERANCE["flat"]
    assert res["pos"][:, 1].max() > tol[0] or res["joint"][:, 1].max() > tol[2]
    for i in (0, 2):  # the other robots still agree
        assert res["pos"][:, i].max() <= tol[0] and res["joint"][:, i].max() <= tol[2]
    for e in res["envs"].values():
        e.close()


# ----------------------------------------------------------- documented limits
def _models(n: int = 2, terrain: TerrainConfig = FLAT) -> list[mujoco.MjModel]:
    env = LocomotionEnv(_cfg("mujoco", terrain), seed=0)
    models = env.models[:n]
    env.close()
    return models


def test_missing_mujoco_warp_says_how_to_install(monkeypatch):
    monkeypatch.setattr(warp_backend, "_IMPORT_ERROR", ImportError("No module named 'warp'"))
    with pytest.raises(ConfigError, match=r'pip install "hybrid_hac\[gpu\]"'):
        LocomotionEnv(_cfg("warp", FLAT), seed=0)


@pytest.mark.parametrize(
    ("field", "change"),
    [
        ("actuator_forcerange", lambda m: m.actuator_forcerange.__setitem__((0, 1), 10.0)),
        ("jnt_range", lambda m: m.jnt_range.__setitem__((3, 1), 0.5)),
        ("geom_condim", lambda m: m.geom_condim.__setitem__(1, 1)),
        ("opt.timestep", lambda m: setattr(m.opt, "timestep", 0.002)),
    ],
)
def test_a_field_that_is_not_per_robot_raises(field, change):
    models = _models()
    change(models[1])
    with pytest.raises(ConfigError, match=rf"models\[1\]\.{field}"):
        warp_backend.WarpBackend(models, device="cpu")


def test_height_fields_of_different_sizes_raise():
    models = _models(terrain=SLOPE)
    models[1].hfield_size[0, 2] *= 2.0  # another elevation scale
    with pytest.raises(ConfigError, match=r"models\[1\]\.hfield_size"):
        warp_backend.WarpBackend(models, device="cpu")


def test_a_change_after_a_reset_is_checked_too():
    models = _models()
    b = warp_backend.WarpBackend(models, device="cpu")
    models[0].geom_margin[2] = 0.01  # robot 0 now differs from the reference
    state = np.zeros((2, b.layout.nstate))
    state[:, b.layout.qpos.start + 3] = 1.0
    with pytest.raises(ConfigError, match=r"models\[0\]\.geom_margin"):
        b.step(state, np.zeros((2, 1, b.layout.ncontrol)))


def test_torch_views_alias_the_device_buffers(flat_run):
    torch = pytest.importorskip("torch")
    b = flat_run["envs"]["warp"].backend
    dec = flat_run["envs"]["warp"].cfg.decimation
    v = b.torch_views(dec)
    assert v["states"].shape == (dec, NUM_ROBOTS, b.layout.nstate)
    assert v["sensordata"].dtype == torch.float32
    # the last step's results, time-major, without a copy
    np.testing.assert_allclose(v["states"].numpy().transpose(1, 0, 2), b._state_out, rtol=0)
    np.testing.assert_allclose(v["sensordata"].numpy().transpose(1, 0, 2), b._sens_out, rtol=0)


def test_cuda_without_a_gpu_says_so():
    import warp as wp

    if wp.get_cuda_device_count() > 0:
        pytest.skip("this machine has a CUDA device")
    with pytest.raises(ConfigError, match="warp_device: 'cuda' is not available"):
        warp_backend.WarpBackend(_models(), device="cuda")
