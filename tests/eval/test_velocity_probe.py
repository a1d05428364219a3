"""The velocity probe reads only the channels it is given, and scores against the truth."""

from __future__ import annotations

import numpy as np

from hybrid_hac.estimation.proprio_force import FEATURE_DIM, feature_slices
from hybrid_hac.experiments.velocity_probe import fit_score, head_score, velocity_run


def _run(seed: int, T: int = 80, N: int = 128) -> dict:
    """Noise in the gyro and accelerometer channels (the rest zero); the velocity is 0.5 x
    the step's gyro x (a channel both sets read) plus 0.3 x its accelerometer x (a
    channel only ``all`` reads)."""
    rng = np.random.default_rng(seed)
    sl = feature_slices()
    f = np.zeros((T, N, FEATURE_DIM), np.float32)
    for c in ("gyro", "accel"):
        f[..., sl[c]] = rng.normal(size=(T, N, 3))
    v = np.zeros((T, N, 3), np.float32)
    v[..., 0] = 0.5 * f[..., sl["gyro"]][..., 0] + 0.3 * f[..., sl["accel"]][..., 0]
    return {
        "features": f,
        "velocity": v,
        "head_velocity": v + 0.1,
        "force": np.zeros_like(v),
        "force_world": np.zeros_like(v),
        "ok": np.ones((T, N), bool),
        "dt": 0.02,
    }


def test_the_channels_left_out_are_zero_and_the_label_is_the_velocity():
    run = _run(0)
    got = velocity_run(run, ("gyro",))
    sl = feature_slices()
    np.testing.assert_array_equal(
        got["features"][..., sl["gyro"]], run["features"][..., sl["gyro"]]
    )
    assert not got["features"][..., sl["accel"]].any()
    assert got["force"] is run["velocity"]
    # the head, 0.1 m/s off on every axis: sqrt(3) x 0.1 in 3-D
    np.testing.assert_allclose(head_score(run)["rmse"], 0.1 * np.sqrt(3), rtol=1e-5)


def test_a_fit_reads_what_its_channels_hold_and_no_more():
    """The accelerometer's share of the velocity (std 0.3 m/s) is what the policy
    channels cannot explain; with it the fit gets well below that."""
    train = [_run(s) for s in (1, 2, 3)]
    tests = {"held-out": _run(9)}
    policy = fit_score("policy", train, tests, 1, 20, hidden=(32,))["held-out"]
    every = fit_score("all", train, tests, 1, 20, hidden=(32,))["held-out"]
    assert policy["rmse_x"] > 0.27  # no fit of the policy channels sees the 0.3
    assert every["rmse_x"] < 0.6 * policy["rmse_x"]
