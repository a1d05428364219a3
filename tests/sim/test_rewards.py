"""Each reward term of Table I against a hand-worked number on a constructed state."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from hybrid_hac.errors import ConfigError
from hybrid_hac.sim import rewards as R
from hybrid_hac.sim.config import RewardConfig


def test_tracking_lin_vel():
    # |(1.0, 0.5) - (0.8, 0.1)|^2 = 0.04 + 0.16 = 0.2 -> exp(-0.2 / 0.25) = exp(-0.8)
    out = R.tracking_lin_vel(np.array([[1.0, 0.5]]), np.array([[0.8, 0.1]]), 0.25)
    assert out[0] == pytest.approx(np.exp(-0.8))


def test_tracking_ang_vel():
    out = R.tracking_ang_vel(np.array([1.0]), np.array([0.5]), 0.25)
    assert out[0] == pytest.approx(np.exp(-1.0))


def test_high_level_tracking_uses_residual():
    # v^d + a' - v = (1 + 0.3 - 1.2, 0 - 0.1 - 0) = (0.1, -0.1): exp(-4 * 0.02)
    out = R.tracking_lin_vel_residual(
        np.array([[1.0, 0.0]]), np.array([[0.3, -0.1]]), np.array([[1.2, 0.0]])
    )
    assert out[0] == pytest.approx(np.exp(-0.08))
    out = R.tracking_ang_vel_residual(np.array([0.5]), np.array([0.2]), np.array([0.5]))
    assert out[0] == pytest.approx(np.exp(-4 * 0.04))


def test_simple_penalties():
    v = np.array([[0.1, 0.2, 0.3]])
    w = np.array([[0.5, -0.5, 2.0]])
    g = np.array([[0.1, -0.2, -0.97]])
    assert R.lin_vel_z(v)[0] == pytest.approx(0.09)
    assert R.ang_vel_xy(w)[0] == pytest.approx(0.5)
    assert R.orientation(g)[0] == pytest.approx(0.05)
    assert R.base_height(np.array([0.25]), 0.30)[0] == pytest.approx(np.exp(-0.0025 / 0.01))


def test_joint_terms():
    dq_prev = np.zeros((1, 12))
    dq = np.full((1, 12), 0.02)
    # ((0 - 0.02) / 0.02)^2 = 1 per joint -> 12
    assert R.joint_acc(dq_prev, dq, 0.02)[0] == pytest.approx(12.0)
    assert R.joint_torque(np.full((1, 12), 4.0))[0] == pytest.approx(48.0)
    t0 = np.zeros((1, 12))
    t1 = np.full((1, 12), 0.1)
    t2 = np.full((1, 12), 0.3)
    assert R.action_rate_1(t1, t2)[0] == pytest.approx(12 * 0.04)
    # t0 - 2 t1 + t2 = 0.1 per joint -> 12 * 0.01
    assert R.action_rate_2(t0, t1, t2)[0] == pytest.approx(0.12)


def test_power_distribution():
    # Hips of the four legs draw 1, 2, 3, 4 W; thighs and calves are even.
    p = np.zeros((1, 12))
    p[0, [0, 3, 6, 9]] = [1, 2, 3, 4]
    p[0, [1, 4, 7, 10]] = 5.0
    # population variance of 1,2,3,4 = 1.25
    assert R.power_distribution(p)[0] == pytest.approx(1.25)


def test_collision_counts_links():
    c = np.zeros((1, 8), bool)
    c[0, [1, 6]] = True
    assert R.collision(c)[0] == 2.0


def test_feet_air_time():
    air = np.array([[0.3, 0.5, 0.1, 0.0]])
    first = np.array([[True, True, False, False]])
    # min(0.3 - 0.4, 0) + min(0.5 - 0.4, 0) = -0.1
    out = R.feet_air_time(air, first, np.array([1.0]), 0.4, 0.1)
    assert out[0] == pytest.approx(-0.1)
    assert R.feet_air_time(air, first, np.array([0.05]), 0.4, 0.1)[0] == 0.0


def test_feet_swing_height():
    h = np.array([[0.08, 0.0, 0.18, 0.08]])
    target = np.array([[0.08, 0.05, 0.08, 0.0]])  # FR, FL, RR in swing; RL in stance
    contact = np.array([[False, True, False, False]])
    # FR on target (1), FL standing in its swing phase (0), RR 10 cm high
    # (exp(-0.01 / 0.02)), RL in the air during its stance phase (0)
    expect = 1.0 + np.exp(-0.01 / 0.02)
    assert R.feet_swing_height(h, target, contact, 0.02)[0] == pytest.approx(expect)


def test_swing_term_ranks_stepping_over_a_foot_held_up_over_standing():
    """Per foot over one gait cycle: a foot that lifts with the clock earns most, a
    foot kept up (an exploit a first run found) less, and a foot that stays down nothing."""
    sigma = RewardConfig().swing_height_sigma
    t = np.arange(0, 0.4, 0.005)
    target = R.clock_swing_target(t, 2.5, np.array([0.0, 0.5, 0.5, 0.0]), 0.08)
    in_swing = target > 0
    follows = R.feet_swing_height(target, target, ~in_swing, sigma).sum()
    standing = R.feet_swing_height(np.zeros_like(target), target, np.ones_like(in_swing), sigma)
    held_h = np.full_like(target, 0.08)
    held = R.feet_swing_height(held_h, target, np.zeros_like(in_swing), sigma).sum()
    assert follows == pytest.approx(in_swing.sum())  # 1 per foot per swing-phase step
    assert standing.sum() == 0.0
    # held up: only its swing half pays, at exp(-(0.08 (1 - sin))^2 / sigma)
    phase = np.linspace(0, np.pi, 20001)
    swing_mean = np.exp(-((0.08 * (1 - np.sin(phase))) ** 2) / sigma).mean()
    assert held / in_swing.sum() == pytest.approx(swing_mean, rel=2e-2)
    assert follows > held > 0.0


def test_clock_swing_target_is_a_trot():
    # t = 0.1 s at 2.5 Hz: phase pi/2 -> FR and RL at their peak, FL and RR in stance
    t = np.array([0.1, 0.3])
    p = R.clock_swing_target(t, 2.5, np.array([0.0, 0.5, 0.5, 0.0]), 0.08)
    np.testing.assert_allclose(p[0], [0.08, 0.0, 0.0, 0.08], atol=1e-12)
    np.testing.assert_allclose(p[1], [0.0, 0.08, 0.08, 0.0], atol=1e-12)


def test_stable_stride():
    assert R.stable_stride(np.array([[0.5, 0.5, 0.5, 0.5]]))[0] == pytest.approx(0.0)
    beta = np.array([[0.4, 0.6, 0.4, 0.6]])
    assert R.stable_stride(beta, eps=0.0)[0] == pytest.approx(0.01 / 0.5)


def _standing_inputs(n: int = 3) -> R.RewardInputs:
    z12 = np.zeros((n, 12))
    return R.RewardInputs(
        cmd=np.tile([1.0, 0.0, 0.0], (n, 1)),
        residual=np.zeros((n, 3)),
        v_body=np.tile([1.0, 0.0, 0.0], (n, 1)),
        w_body=np.zeros((n, 3)),
        gravity_body=np.tile([0.0, 0.0, -1.0], (n, 1)),
        height=np.full(n, 0.30),
        dq=z12,
        dq_prev=z12.copy(),
        tau_sq_mean=z12,
        power=z12,
        target=z12,
        target_prev=z12,
        target_prev2=z12,
        undesired_contacts=np.zeros((n, 8), bool),
        air_time=np.zeros((n, 4)),
        first_contact=np.zeros((n, 4), bool),
        in_contact=np.ones((n, 4), bool),
        foot_height=np.zeros((n, 4)),
        swing_target=np.zeros((n, 4)),
        duty_factor=np.full((n, 4), 0.5),
        dt=0.02,
        base_height_target=0.30,
    )


def test_table_has_fifteen_terms_and_weights_sum():
    assert len(R.LOW_LEVEL_TERMS) == 15
    assert set(R.LOW_LEVEL_TERMS) == set(R.HIGH_LEVEL_TERMS)
    cfg = replace(RewardConfig(), air_time_target=0.2)
    inputs = _standing_inputs(2)
    total, parts = R.compute_rewards(inputs, cfg)
    # Perfect tracking, level, at height, four feet standing: (1.0 + 0.5 + 0.5) * dt;
    # all penalties zero.
    np.testing.assert_allclose(total, 2.0 * 0.02)
    with pytest.raises(ConfigError, match="air_time_target"):
        R.compute_rewards(inputs, RewardConfig())
    assert parts["tracking_lin_vel"][0] == pytest.approx(0.02)


def test_step_reward_floor_bounds_a_flung_robot_and_replaces_nan():
    cfg = replace(RewardConfig(), air_time_target=0.2)
    x = _standing_inputs()
    # Robot 1: trunk roll rate 100 rad/s -> ang_vel_xy = 1e4, weighted -0.05 * 1e4 * 0.02
    # = -10 per step; the rest of its reward is the standing 0.04 -> -9.96, floored at -1.
    # Robot 2: roll rate 5 rad/s -> -0.05 * 25 * 0.02 = -0.025 -> 0.015, above the floor.
    x.w_body[1, 0] = 100.0
    x.w_body[2, 0] = 5.0
    total, parts = R.compute_rewards(x, cfg)
    np.testing.assert_allclose(total, [0.04, -1.0, 0.015])
    assert parts["ang_vel_xy"][1] == pytest.approx(-10.0)  # parts stay unbounded
    unbounded, _ = R.compute_rewards(x, replace(cfg, step_reward_floor=None))
    np.testing.assert_allclose(unbounded, [0.04, -9.96, 0.015])
    x.v_body[0, 0] = np.nan
    total, _ = R.compute_rewards(x, cfg)
    assert total[0] == -1.0 and np.isfinite(total).all()
