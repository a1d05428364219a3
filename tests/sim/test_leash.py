"""The guided-walk leash: the anchor's path and the pull, against values worked out by
hand, and its force in the environment's truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hybrid_hac.errors import ConfigError
from hybrid_hac.sim.disturbances import DisturbanceScript, Leash, LeashLeg

R = 1.5  # turn radius [m]
V = 0.5  # [m/s]
QUARTER = (math.pi / 2) / (V / R)  # duration of a quarter circle [s]

LEASH = Leash(
    stiffness=200.0,
    damping=20.0,
    length=0.5,
    start=1.0,
    path=(
        LeashLeg(2.0, V),
        LeashLeg(QUARTER, V, V / R),
        LeashLeg(1.0, 0.0),
    ),
)


def test_the_anchor_follows_its_path():
    t = np.array([0.0, 1.0, 2.0, 3.0, 3.0 + QUARTER / 2, 3.0 + QUARTER, 3.5 + QUARTER, 50.0])
    pos, vel = LEASH.anchor_local(t)
    x0 = 0.5 + 2 * V  # end of the straight leg
    h = math.sqrt(0.5)
    want = [
        (0.5, 0.0),  # stands until start
        (0.5, 0.0),
        (0.5 + V, 0.0),
        (x0, 0.0),
        (x0 + R * h, R * (1 - h)),  # halfway round a left turn
        (x0 + R, R),  # a quarter circle: R forward, R to the left
        (x0 + R, R),  # standing (speed 0)
        (x0 + R, R),  # past the path's end
    ]
    np.testing.assert_allclose(pos, want, atol=1e-9)
    np.testing.assert_allclose(vel[2], [V, 0.0], atol=1e-12)
    np.testing.assert_allclose(vel[4], [V * h, V * h], atol=1e-9)
    np.testing.assert_allclose(vel[5:], 0.0, atol=1e-12)
    np.testing.assert_allclose(vel[0], 0.0)


def test_the_pull_is_a_spring_damper_that_cannot_push():
    leash = Leash(stiffness=200.0, damping=20.0, length=0.5, start=0.0, path=(LeashLeg(10.0, V),))
    n = 4
    t = np.array([0.0, 0.6, 0.6, 0.0])
    pos = np.zeros((n, 3))
    pos[0, 0] = -0.1  # 0.6 m behind an anchor at 0.5 m: 0.1 m stretched
    pos[2, 0] = 0.75  # 0.05 m from an anchor at 0.8 m: slack
    pos[3, 0] = 0.4  # within the slack
    vel = np.zeros((n, 3))
    vel[2, 0] = 2.0  # running at the anchor faster than it walks: d shrinks at 1.5 m/s
    f, anchor, d = leash.force(t, pos, vel, np.zeros((n, 2)), np.zeros(n))
    np.testing.assert_allclose(anchor[:, 0], [0.5, 0.8, 0.8, 0.5])
    np.testing.assert_allclose(d, [0.6, 0.8, 0.05, 0.1])
    # robot 0: 0.1 m stretched, anchor walking away at 0.5 m/s -> 200 * 0.1 + 20 * 0.5
    # robot 1: 0.3 m stretched, receding at 0.5 m/s -> 200 * 0.3 + 20 * 0.5 = 70 N
    np.testing.assert_allclose(f[:, 0], [30.0, 70.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(f[:, 1:], 0.0)
    # robot 2 is within the slack: no force; now 0.05 m stretched but closing in fast:
    # 200 * 0.05 - 20 * (2.0 - 0.5) < 0 -> a leash does not push
    pos[2, 0] = 0.8 - 0.55
    f, _, _ = leash.force(t, pos, vel, np.zeros((n, 2)), np.zeros(n))
    assert f[2, 0] == 0.0


def test_the_path_is_in_each_robots_start_frame():
    leash = Leash(length=1.0, start=0.0, path=(LeashLeg(1.0, 1.0),))
    start_xy = np.array([[2.0, 3.0]])
    yaw = np.array([math.pi / 2])  # facing world +y
    f, anchor, d = leash.force(
        np.array([0.5]), np.array([[2.0, 3.0, 0.3]]), np.zeros((1, 3)), start_xy, yaw
    )
    np.testing.assert_allclose(anchor, [[2.0, 4.5]], atol=1e-12)
    # 0.5 m stretched: 200 * 0.5 along +y, plus damping 20 * 1 m/s
    np.testing.assert_allclose(f, [[0.0, 120.0, 0.0]], atol=1e-9)
    assert d[0] == pytest.approx(1.5)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"stiffness": 0.0}, "stiffness"),
        ({"damping": -1.0}, "damping"),
        ({"length": float("nan")}, "length"),
        ({"start": -1.0}, "start"),
    ],
)
def test_bad_leash_settings_name_the_field(kwargs, field):
    with pytest.raises(ConfigError, match=f"leash {field}"):
        Leash(**kwargs)


def test_bad_legs_name_the_field():
    with pytest.raises(ConfigError, match="duration"):
        LeashLeg(0.0, 1.0)
    with pytest.raises(ConfigError, match="speed"):
        LeashLeg(1.0, -0.5)


def test_the_environment_applies_the_pull_and_reports_it():
    from hybrid_hac.sim.config import DisturbanceConfig, EnvConfig, TerrainConfig
    from hybrid_hac.sim.env import LocomotionEnv

    cfg = EnvConfig(
        num_envs=2,
        num_threads=1,
        terrain=TerrainConfig(types=("flat",), proportions=(1.0,), curriculum=False),
        disturbances=DisturbanceConfig(mode="scripted", curriculum=False),
        initial_yaw=0.0,
    )
    env = LocomotionEnv(cfg, seed=0)
    leash = Leash(stiffness=100.0, damping=0.0, length=0.0, start=0.0, path=(LeashLeg(5.0, 1.0),))
    env.set_disturbance_script(DisturbanceScript(leash=leash))
    env.reset()
    for _ in range(5):
        pos_before = env.state[:, env.sl.qpos][:, 0:3].copy()
        t = env.episode_step * env.dt
        _, _, _, info = env.step(np.zeros((2, 12)))
        truth = info["truth"]
        anchor = np.stack([t, np.zeros_like(t)], -1)  # length 0, 1 m/s along +x
        want = np.zeros((2, 3))
        want[:, :2] = 100.0 * (anchor - pos_before[:, :2])
        np.testing.assert_allclose(truth.force_world, want, atol=1e-9)
        np.testing.assert_allclose(truth.leash_force_world, want, atol=1e-9)
        np.testing.assert_allclose(
            truth.leash_distance, np.linalg.norm(anchor - pos_before[:, :2], axis=1)
        )
    env.close()
