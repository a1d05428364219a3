"""Metrics on constructed trajectories with hand-worked answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hybrid_hac.eval import metrics as M


def test_first_episode_mask_and_survival():
    # robot 0 fails at step 1 (then reset), robot 1 times out at the end, robot 2 fails last.
    done = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 0], [0, 1, 1]], bool)
    failures = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 0], [0, 0, 1]], bool)
    valid = M.first_episode_mask(done)
    np.testing.assert_array_equal(valid[:, 0], [True, True, False, False])
    assert valid[:, 1].all() and valid[:, 2].all()
    assert M.survival_rate(failures, valid) == pytest.approx(1 / 3)
    # a failure in a later (unscored) episode does not count
    failures2 = failures.copy()
    failures2[3, 0] = True
    assert M.survival_rate(failures2, valid) == pytest.approx(1 / 3)


def test_torque_power_attitude_tracking_hand_worked():
    # T = 2 steps, N = 2 robots, J = 2 joints; robot 1 invalid at step 1.
    valid = np.array([[True, True], [True, False]])
    tau_mean = np.array([[[1.0, 3.0], [2.0, 2.0]], [[5.0, 1.0], [100.0, 100.0]]])
    tau_max = tau_mean + 1.0
    t = M.torque_metrics(tau_mean, tau_max, valid)
    # valid samples: (1,3), (2,2), (5,1)
    assert t["mean_joint_torque"] == pytest.approx((1 + 3 + 2 + 2 + 5 + 1) / 6)
    assert t["mean_max_joint_torque"] == pytest.approx((3 + 2 + 5) / 3)
    assert t["mean_total_joint_torque"] == pytest.approx((4 + 4 + 6) / 3)
    assert t["peak_joint_torque"] == pytest.approx(6.0)
    assert t["mean_peak_joint_torque"] == pytest.approx((6 + 3) / 2)

    power = np.array([[10.0, 20.0], [30.0, 1e6]])
    p = M.power_metrics(power, power / 2, valid)
    assert p["mean_power"] == pytest.approx(20.0)
    assert p["mean_positive_power"] == pytest.approx(10.0)
    assert p["peak_power"] == pytest.approx(30.0)

    # roll of 30 deg about x, pitch of 10 deg about y
    r30 = [math.cos(math.radians(15)), math.sin(math.radians(15)), 0, 0]
    p10 = [math.cos(math.radians(5)), 0, math.sin(math.radians(5)), 0]
    quat = np.array([[r30, p10], [[1, 0, 0, 0], r30]])
    a = M.attitude_metrics(quat, valid)
    assert a["max_abs_roll_deg"] == pytest.approx(30.0)
    assert a["mean_abs_roll_deg"] == pytest.approx(10.0)
    assert a["max_abs_pitch_deg"] == pytest.approx(10.0)

    v = np.array([[[1.0, 0, 0], [0.0, 0, 0]], [[0.5, 0.5, 0], [9, 9, 9]]])
    wz = np.array([[0.5, 0.0], [0.0, 9.0]])
    cmd = np.tile([1.0, 0.0, 0.5], (2, 2, 1))
    tr = M.tracking_rmse(v, wz, cmd, valid)
    # squared errors: 0, 1, 0.25 + 0.25  -> mean 0.5
    assert tr["lin_vel_rmse"] == pytest.approx(math.sqrt(0.5))
    # forward only: 0, 1, 0.25 -> mean 5/12
    assert tr["vx_rmse"] == pytest.approx(math.sqrt(5 / 12))
    # yaw: 0, 0.25, 0.25 -> mean 1/6
    assert tr["yaw_rate_rmse"] == pytest.approx(math.sqrt(1 / 6))


def test_estimation_residual_modes_hand_worked():
    valid = np.array([[True, True], [True, False]])
    truth = np.zeros((2, 2, 3))
    est = np.array([[[3.0, 4.0, 0.0], [np.nan] * 3], [[0.0, 0.0, 2.0], [50.0, 0, 0]]])
    e = M.estimation_rmse(est, truth, valid)
    # two usable samples: |e|^2 = 25 and 4
    assert e["rmse"] == pytest.approx(math.sqrt(14.5))
    assert e["rmse_xy"] == pytest.approx(math.sqrt(12.5))
    assert e["coverage"] == pytest.approx(2 / 3)

    res = np.array([[[0.3, 0.4, 0.0], [0, 0, 0]], [[1.0, 0, 0.1], [7, 7, 7]]])
    r = M.residual_metrics(res, valid)
    assert r["mean_abs_xy"] == pytest.approx(0.5)
    assert r["max_abs_xy"] == pytest.approx(1.0)
    assert r["active_share"] == pytest.approx(2 / 3)
    assert r["mean_dwz"] == pytest.approx(0.1 / 3)

    f = np.array([[[10.0, 0, 0], [0, 20.0, 0]], [[20.0, 0, 0], [1, 1, 1]]])
    a = np.array([[[1.0, 0, 0], [0, 2.0, 0]], [[2.0, 0, 0], [5, 5, 5]]])
    assert M.compliance_gain(a, f, valid) == pytest.approx(0.1)

    mode = np.array([[0, 1], [1, 0]])
    s = M.mode_shares(mode, ("analytic", "no_compliance"), valid)
    assert s == {"analytic": pytest.approx(1 / 3), "no_compliance": pytest.approx(2 / 3)}


def test_empty_masks_give_nan():
    valid = np.zeros((2, 2), bool)
    assert math.isnan(
        M.torque_metrics(np.ones((2, 2, 3)), np.ones((2, 2, 3)), valid)["peak_joint_torque"]
    )
    assert math.isnan(M.power_metrics(np.ones((2, 2)), np.ones((2, 2)), valid)["mean_power"])


def test_interaction_metrics_hand_worked():
    # 3 steps, 2 robots; robot 1's last sample is not valid
    f = np.zeros((3, 2, 3))
    f[:, 0, 0] = [3.0, 4.0, 0.0]
    f[:, 1, 1] = [0.0, 6.0, 100.0]
    d = np.array([[0.5, 1.0], [0.7, 1.2], [0.6, 9.0]])
    valid = np.array([[True, True], [True, True], [True, False]])
    m = M.interaction_metrics(f, d, valid)
    assert m["interaction_force_rms"] == pytest.approx(math.sqrt((9 + 16 + 0 + 0 + 36) / 5))
    assert m["interaction_force_peak"] == 6.0
    assert m["interaction_force_peak_mean"] == pytest.approx((4.0 + 6.0) / 2)
    assert m["anchor_distance_mean"] == pytest.approx((0.5 + 0.7 + 0.6 + 1.0 + 1.2) / 5)
    assert m["anchor_distance_max"] == 1.2
    assert math.isnan(M.interaction_metrics(f, d, np.zeros((3, 2), bool))["interaction_force_rms"])


def test_roll_rms_hand_worked():
    # roll of 10 deg then 20 deg about x, pitch 0
    q = np.zeros((2, 1, 4))
    for k, deg in enumerate((10.0, 20.0)):
        a = math.radians(deg) / 2
        q[k, 0] = [math.cos(a), math.sin(a), 0.0, 0.0]
    m = M.attitude_metrics(q, np.ones((2, 1), bool))
    assert m["rms_roll_deg"] == pytest.approx(math.sqrt((100 + 400) / 2))
    assert m["rms_pitch_deg"] == pytest.approx(0.0, abs=1e-9)


def test_wilson_interval_hand_worked():
    # k = n = 128: [n / (n + z^2), 1]
    z = 1.959964
    lo, hi = M.wilson_interval(128, 128)
    assert lo == pytest.approx(128 / (128 + z * z)) and hi == 1.0
    # k = 5, n = 10: centre 0.5, half-width z sqrt(1/40 + z^2/400) / (1 + z^2/10)
    lo, hi = M.wilson_interval(5, 10)
    half = z * math.sqrt(0.25 / 10 + z * z / 400) / (1 + z * z / 10)
    assert (lo, hi) == pytest.approx((0.5 - half, 0.5 + half))
    assert lo == pytest.approx(0.2366, abs=1e-4)  # the textbook value
    assert all(math.isnan(x) for x in M.wilson_interval(0, 0))


def test_paired_survival_is_mcnemars_exact_test():
    a = np.array([True] * 90 + [True] * 8 + [False] * 1 + [False] * 1)
    b = np.array([True] * 90 + [False] * 8 + [True] * 1 + [False] * 1)
    r = M.paired_survival(a, b)
    assert (r["only_a"], r["only_b"]) == (8, 1)
    # two-sided: 2 * P(X <= 1), X ~ Bin(9, 1/2) = 2 * (1 + 9) / 512
    assert r["p_value"] == pytest.approx(20 / 512)
    assert r["difference"] == pytest.approx(0.07)
    assert M.paired_survival(a, a)["p_value"] == 1.0
    # 3 against 0 cannot separate: 2 / 8
    c = a.copy()
    c[:3] = False
    assert M.paired_survival(a, c)["p_value"] == pytest.approx(0.25)


def test_estimation_errors_per_axis_and_as_mean_absolute_error():
    # two samples, errors (3, -4, 0) and (1, 0, 2): per axis RMSE sqrt(5), sqrt(8), sqrt(2);
    # MAE 2, 2, 1; 3-D RMSE sqrt((25 + 5) / 2) = sqrt(15), horizontal sqrt((25 + 1) / 2)
    from hybrid_hac.eval.metrics import estimation_rmse

    est = np.array([[[3.0, -4.0, 0.0]], [[1.0, 0.0, 2.0]]])
    e = estimation_rmse(est, np.zeros_like(est), np.ones((2, 1), bool))
    assert e["rmse_x"] == pytest.approx(np.sqrt(5)) and e["rmse_y"] == pytest.approx(np.sqrt(8))
    assert e["rmse_z"] == pytest.approx(np.sqrt(2))
    assert (e["mae_x"], e["mae_y"], e["mae_z"]) == pytest.approx((2.0, 2.0, 1.0))
    assert e["rmse"] == pytest.approx(np.sqrt(15)) and e["rmse_xy"] == pytest.approx(np.sqrt(13))


def test_settled_samples_start_settle_time_after_each_change():
    from hybrid_hac.eval.metrics import settled_mask

    # dt 0.1 s, settle 0.3 s; robot 0: 10 N from step 0, 20 N from step 5; robot 1: a
    # force drifting by 0.1 N per step (no change after the first step)
    T = 12
    f = np.zeros((T, 2, 3))
    f[:, 0, 0] = np.where(np.arange(T) < 5, 10.0, 20.0)
    f[:, 1, 1] = 0.1 * np.arange(T)
    m = settled_mask(f, dt=0.1, settle_s=0.3)
    # sample t describes step t - 1: settled when (t - 1 - last change) * 0.1 >= 0.3
    # robot 0: changes at 0 and 5 -> settled t = 4, 5 and t >= 9
    assert m[:, 0].tolist() == [False] * 4 + [True, True] + [False] * 3 + [True] * 3
    assert m[:, 1].tolist() == [False] * 4 + [True] * 8
