"""DCC-style recovery stages: the state machine, the frozen tracking terms, the env."""

from __future__ import annotations

import numpy as np
import pytest

from hybrid_hac.errors import ConfigError
from hybrid_hac.sim.config import EnvConfig, RecoveryConfig, RewardConfig
from hybrid_hac.sim.env import LocomotionEnv
from hybrid_hac.sim.stages import RecoveryStages, freeze_tracking

DT = 0.02


def test_a_disturbance_opens_a_stage_of_recovery_time_frozen_at_the_walking_mean():
    st = RecoveryStages(RecoveryConfig(enabled=True, recovery_time=1.0), 2, DT)
    assert st.length == 50
    kern = np.array([[0.8, 0.4], [0.2, 0.6]])
    flags = []
    for step in range(200):
        # robot 0 pushed at step 20 (t = 0.4 s); robot 1 never
        events = np.array([step == 20, False])
        k = kern if step < 20 else np.array([[0.1, 0.1], [0.2, 0.6]])
        flags.append(st.update(np.full(2, step), events, k))
        if step == 20:
            # the mean of its 20 walking steps, all 0.8 / 0.4
            np.testing.assert_allclose(st.frozen[0], [0.8, 0.4])
    flags = np.array(flags)
    # recovering from t = 0.4 s to 1.4 s: steps 20..69, 50 steps of 0.02 s
    assert flags[:, 0].sum() == 50
    assert flags[20:70, 0].all() and not flags[:20, 0].any() and not flags[70:, 0].any()
    assert not flags[:, 1].any()


def test_a_second_disturbance_extends_the_stage_and_keeps_the_frozen_value():
    st = RecoveryStages(RecoveryConfig(enabled=True, recovery_time=0.5), 1, DT)
    on = []
    for step in range(100):
        # pushed at steps 10, 30 (inside the stage: extends it) and 55 (the step the
        # extended stage ends: a new stage with no walking step between)
        events = np.array([step in (10, 30, 55)])
        k = np.array([[0.5 if step < 10 else 0.0, 1.0]])
        on.append(bool(st.update(np.array([step]), events, k)[0]))
    # 0.2 s .. 0.6 s + 0.5 s = 1.1 s: steps 10..54, then 55..79
    assert sum(on) == 70 and on[10] and on[54] and on[79] and not on[80]
    # the frozen value is the first walking stage's, kept through the second stage
    np.testing.assert_allclose(st.frozen[0], [0.5, 1.0])


def test_a_stage_opening_at_the_first_step_freezes_that_steps_kernels_and_reset_clears():
    st = RecoveryStages(RecoveryConfig(enabled=True), 1, DT)
    st.update(np.zeros(1, np.int64), np.array([True]), np.array([[0.3, 0.7]]))
    np.testing.assert_allclose(st.frozen[0], [0.3, 0.7])
    saved = st.state_dict()
    st.reset(np.array([0]))
    assert st.until[0] == 0 and st.counts[0] == 0.0 and not st.has_frozen[0]
    st.load_state_dict(saved)
    assert st.until[0] == 50 and st.has_frozen[0]


def test_freeze_replaces_only_the_recovering_robots_tracking_parts():
    cfg = RewardConfig()
    parts = {
        "tracking_lin_vel": np.array([0.01, 0.02, 0.03]),
        "tracking_ang_vel": np.array([0.004, 0.005, 0.006]),
        "joint_torque": np.array([-0.001, -0.002, -0.003]),
    }
    frozen = np.array([[0.5, 0.25], [0.5, 0.25], [0.9, 0.9]])
    rec = np.array([True, True, False])
    total, out = freeze_tracking(parts, rec, frozen, cfg, DT)
    lin = cfg.tracking_lin_vel * 0.5 * DT
    ang = cfg.tracking_ang_vel * 0.25 * DT
    # two recovering robots that tracked differently are paid the same
    np.testing.assert_allclose(out["tracking_lin_vel"][:2], [lin, lin])
    np.testing.assert_allclose(out["tracking_ang_vel"][:2], [ang, ang])
    assert out["tracking_lin_vel"][2] == 0.03 and out["tracking_ang_vel"][2] == 0.006
    np.testing.assert_array_equal(out["joint_torque"], parts["joint_torque"])
    np.testing.assert_allclose(total, [lin + ang - 0.001, lin + ang - 0.002, 0.036 - 0.003])
    # the floor holds as in compute_rewards
    low = {"joint_torque": np.array([-5.0, -5.0, -5.0])}
    total, _ = freeze_tracking(low, rec, frozen, cfg, DT)
    np.testing.assert_array_equal(total, np.full(3, cfg.step_reward_floor))


def test_recovery_time_must_be_positive():
    with pytest.raises(ConfigError, match=r"recovery\.recovery_time"):
        RecoveryConfig(recovery_time=0.0)


def test_in_the_env_only_recovering_robots_rewards_change_by_the_frozen_tracking():
    n = 6
    base = EnvConfig(num_envs=n, num_threads=1)
    plain = LocomotionEnv(base, seed=4)
    staged = LocomotionEnv(
        EnvConfig(num_envs=n, num_threads=1, recovery=RecoveryConfig(enabled=True)), seed=4
    )
    plain.reset(), staged.reset()
    w = plain.reward_cfg
    seen_recovering = 0
    for _ in range(120):
        before = plain.ep_tracking.copy()
        _, r0, d0, _ = plain.step(np.zeros((n, 12)))
        _, r1, d1, _ = staged.step(np.zeros((n, 12)))
        np.testing.assert_array_equal(d0, d1)  # the physics is the same
        if d0.any():
            break
        kernels = plain.ep_tracking - before
        rec = (staged.episode_step - 1) < staged.recovery.until
        seen_recovering += int(rec.sum())
        np.testing.assert_array_equal(r1[~rec], r0[~rec])
        fz = staged.recovery.frozen[rec]
        expect = r0[rec] + DT * (
            w.tracking_lin_vel * (fz[:, 0] - kernels[rec, 0])
            + w.tracking_ang_vel * (fz[:, 1] - kernels[rec, 1])
        )
        unfloored = r0[rec] > w.step_reward_floor
        np.testing.assert_allclose(r1[rec][unfloored], expect[unfloored], atol=1e-12)
    assert seen_recovering > 0
    # the stages travel with the env's state (a resumed run continues them)
    s = staged.state_dict()
    other = LocomotionEnv(
        EnvConfig(num_envs=n, num_threads=1, recovery=RecoveryConfig(enabled=True)), seed=9
    )
    other.load_state_dict(s)
    np.testing.assert_array_equal(other.recovery.until, staged.recovery.until)
    np.testing.assert_array_equal(other.ep_recovering, staged.ep_recovering)
