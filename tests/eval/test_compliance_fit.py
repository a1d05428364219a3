"""The compliance experiment's linear fit (``hybrid_hac.experiments.compliance_fit``) on
constructed data."""

from __future__ import annotations

import numpy as np
import pytest

from hybrid_hac.experiments.compliance_fit import fit


def _trajectory(n=4):
    """Forces along trunk x: 0 N to 5 s, 15 N to 10 s, 30 N to 15 s; the correction
    follows (|f| - 10) / 10 along the force, exactly."""
    time = np.arange(0.0, 15.0, 0.02)
    mag = np.where(time < 5.0, 0.0, np.where(time < 10.0, 15.0, 30.0))
    force = np.zeros((time.size, n, 3))
    force[:, :, 0] = mag[:, None]
    residual = np.zeros_like(force)
    residual[:, :, 0] = np.where(mag > 0, (mag - 10.0) / 10.0, 0.0)[:, None]
    residual[:, :, 2] = 0.3  # yaw-rate correction: not part of the along-force component
    return residual, force, time, np.ones((time.size, n), bool)


def test_exact_law_gives_its_slope_and_r2_one():
    res, force, time, valid = _trajectory()
    r = fit(res, force, time, valid)
    assert r["slope"] == pytest.approx(0.1)
    assert r["intercept"] == pytest.approx(-1.0)
    assert r["r2"] == pytest.approx(1.0)
    # Steady windows only: 6-10 s and 11-15 s, 200 samples each per robot.
    assert r["samples"] == 4 * (200 + 200)
    assert r["mean_along_by_window"] == pytest.approx({"6-10s": 0.5, "11-15s": 2.0})


def test_one_bad_robot_lowers_r2_by_its_share_of_the_variance():
    res, force, time, valid = _trajectory()
    res[:, 3, 0] = 0.0  # robot 3 never corrects: along = 0 at both force levels
    r = fit(res, force, time, valid)
    # Four robots per level: y = (0.5, 0.5, 0.5, 0) at 15 N and (2, 2, 2, 0) at 30 N, the
    # same number of samples each. With two force levels the least-squares line passes
    # through the level means 0.375 and 1.5 (slope 1.125 / 15 = 0.075); what is left is
    # the spread within each level (the sample counts cancel in the ratio).
    y15 = np.array([0.5, 0.5, 0.5, 0.0])
    y30 = np.array([2.0, 2.0, 2.0, 0.0])
    ss_res = np.sum((y15 - y15.mean()) ** 2) + np.sum((y30 - y30.mean()) ** 2)
    y = np.concatenate([y15, y30])
    ss_tot = np.sum((y - y.mean()) ** 2)
    assert r["slope"] == pytest.approx(0.075)
    assert r["r2"] == pytest.approx(1.0 - ss_res / ss_tot)
    # Leaving the robot out (as the survivors' fit does with fallen robots) restores it.
    keep = valid.copy()
    keep[:, 3] = False
    assert fit(res, force, time, keep)["r2"] == pytest.approx(1.0)
