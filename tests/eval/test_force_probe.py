"""The offline force probe's fits and scores (hybrid_hac/experiments/force_probe.py)."""

from __future__ import annotations

import numpy as np
import pytest

from hybrid_hac.experiments.force_probe import (
    fit_gru,
    fit_ridge,
    permutation_importance,
    scores,
)


def test_ridge_recovers_an_exact_linear_map():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(2000, 6)) * [1.0, 2.0, 0.5, 3.0, 1.0, 1.0] + 4.0
    a = rng.normal(size=(6, 3))
    f = x @ a + [1.0, -2.0, 0.5]
    predict = fit_ridge({"x": x, "f": f}, lam=1e-9)
    xt = rng.normal(size=(50, 6))
    np.testing.assert_allclose(predict(xt), xt @ a + [1.0, -2.0, 0.5], atol=1e-6)


def test_scores_split_the_error_by_axis_and_time_since_the_redraw():
    f = np.zeros((4, 3))
    # errors: (3, 4, 0) at 0.1 s, then (0, 0, 2) at 0.3, 0.7 and 2.0 s after the re-draw
    pred = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 2.0], [0.0, 0.0, 2.0], [0.0, 0.0, 2.0]])
    data = {"f": f, "since": np.array([0.1, 0.3, 0.7, 2.0])}
    s = scores(pred, data)
    assert s["rmse"] == pytest.approx(np.sqrt((25 + 3 * 4) / 4))
    assert s["rmse_horizontal"] == pytest.approx(np.sqrt(25 / 4))
    assert s["rmse_axis"] == pytest.approx([np.sqrt(9 / 4), np.sqrt(16 / 4), np.sqrt(12 / 4)])
    assert s["by_since"]["0-0.2 s"] == {"share": 0.25, "rmse": pytest.approx(5.0)}
    assert s["by_since"]["1-4 s"]["rmse"] == pytest.approx(2.0)


def test_permutation_importance_charges_only_the_property_the_estimate_reads():
    # the estimate reads property 0 exactly (f_x = 10 p0) and ignores property 1
    rng = np.random.default_rng(1)
    p = rng.normal(size=(500, 2))
    data = {"f": np.stack([10 * p[:, 0], 0 * p[:, 0], 0 * p[:, 0]], 1), "params": p}
    data["since"] = np.full(500, 2.0)
    x = np.zeros((500, 1))

    def predict(xp):
        return np.stack([10 * xp[:, 1], 0 * xp[:, 1], 0 * xp[:, 1]], 1)

    imp = permutation_importance(predict, x, data, ("mass", "friction"))
    assert imp["friction"] == {"rmse": 0.0, "rmse_horizontal": 0.0, "z": 0.0}
    # a shuffled column: E[(10 (p - p'))^2] = 100 * 2 var(p), so RMSE about 10 * sqrt(2)
    assert imp["mass"]["rmse"] == pytest.approx(10 * np.sqrt(2) * p[:, 0].std(), rel=0.15)
    assert imp["mass"]["z"] == 0.0


def test_the_recurrent_fit_reads_what_only_memory_holds(one_torch_thread):
    """The force is a constant per robot, x-component 10 p, that the input shows only at
    the episode's first step (a pulse of height p, zero after): no window of the last
    steps holds it, a recurrent state does. Fitted on 48 robots and scored on 16 others
    after the pulse (the state carried across the chunks of back-propagation), the GRU's x
    error is under a quarter of the force's spread (the
    constant guess's error)."""
    rng = np.random.default_rng(2)

    def episodes(n):
        p = rng.uniform(-1.0, 1.0, size=n)
        x = np.zeros((T, n, 2), np.float32)
        x[0, :, 0] = p
        x[:, :, 1] = rng.normal(size=(T, n)) * 0.1  # noise the fit must ignore
        f = np.zeros((T, n, 3), np.float32)
        f[:, :, 0] = 10.0 * p
        ok = np.ones((T, n), dtype=bool)
        ok[:2] = False  # scored from the third step
        return {"x": x, "tau": np.zeros((T, n, 12), np.float32), "f": f, "ok": ok}

    T = 20
    train, test = episodes(32), episodes(16)
    predict = fit_gru([train], epochs=60, seed=0, chunk=10)
    pred = predict(test)
    assert pred.shape == ((T - 2) * 16, 3)
    err = np.sqrt(np.mean((pred[:, 0] - test["f"][test["ok"]][:, 0]) ** 2))
    assert err < 0.25 * test["f"][test["ok"]][:, 0].std(), err


def test_the_recurrent_fit_reads_the_accelerometer_only_when_told(one_torch_thread):
    """The force's x-component is 5 times the step's accelerometer x reading, which the
    observation does not hold: the fit with ``accel=True`` finds it (error under a
    quarter of the force's spread), the one without it cannot (over three quarters)."""
    rng = np.random.default_rng(3)
    T = 12

    def episodes(n):
        acc = rng.normal(size=(T, n, 3)).astype(np.float32)
        f = np.zeros((T, n, 3), np.float32)
        f[:, :, 0] = 5.0 * acc[:, :, 0]
        return {
            "x": (rng.normal(size=(T, n, 2)) * 0.1).astype(np.float32),
            "tau": np.zeros((T, n, 12), np.float32),
            "acc": acc,
            "f": f,
            "ok": np.ones((T, n), dtype=bool),
        }

    train, test = episodes(64), episodes(16)
    spread = test["f"][..., 0].std()
    for accel, bound in ((True, 0.25), (False, None)):
        pred = fit_gru([train], epochs=40, seed=0, chunk=6, accel=accel)(test)
        err = np.sqrt(np.mean((pred[:, 0] - test["f"][test["ok"]][:, 0]) ** 2))
        if bound is not None:
            assert err < bound * spread, err
        else:
            assert err > 0.75 * spread, err
