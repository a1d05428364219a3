"""The flat-ground diagnosis splits the tracking error into parts that add up
(hybrid_hac/experiments/flat_diagnosis.py)."""

from __future__ import annotations

import numpy as np
import pytest

from hybrid_hac.experiments.flat_diagnosis import _tracking_parts


def test_tracking_error_splits_into_bias_spread_and_stride_swing():
    """Robot A at 1.1 and 1.3 m/s (mean 1.2), robot B at 0.9 twice, command 1.0: errors
    0.1, 0.3, -0.1, -0.1, so bias 0.05, RMSE^2 0.03; the robots' means sit +-0.15 off the
    bias (spread^2 0.0225) and A swings +-0.1 about its mean (0.005 over the four)."""
    v = np.array([[1.1, 0.9], [1.3, 0.9], [5.0, 5.0]])  # the last row is not steady
    steady = np.array([[True, True], [True, True], [False, False]])
    means = np.array([1.2, 0.9])
    p = _tracking_parts(v, means, steady, 1.0)
    assert p["bias"] == pytest.approx(0.05)
    assert p["rmse"] == pytest.approx(np.sqrt(0.03))
    assert p["robot_spread"] == pytest.approx(0.15)
    assert p["within_robot"] == pytest.approx(np.sqrt(0.005))
    assert p["rmse"] ** 2 == pytest.approx(
        p["bias"] ** 2 + p["robot_spread"] ** 2 + p["within_robot"] ** 2
    )
