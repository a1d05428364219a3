"""The proprioceptive force estimator: its features worked out by hand, its NumPy
forward pass against the torch network, its warm-up and fault handling, and its fit
on a synthetic momentum balance (hybrid_hac/estimation/proprio_force.py,
hybrid_hac/experiments/force_net_train.py)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from hybrid_hac.errors import ConfigError, InputError
from hybrid_hac.estimation.proprio_force import (
    FEATURE_DIM,
    ForceNet,
    ForceNetConfig,
    ProprioForceEstimator,
    feature_slices,
    running_mean,
    step_features,
)
from hybrid_hac.estimation.types import ProprioSample
from hybrid_hac.experiments.force_net_train import (
    SensorNoise,
    fit,
    noisy_features,
    predict,
    window_index,
    windows,
)

SL = feature_slices()


def _samples(n: int = 4, seed: int = 0, quat=(1.0, 0.0, 0.0, 0.0)) -> list[ProprioSample]:
    rng = np.random.default_rng(seed)
    return [
        ProprioSample(
            joint_pos=rng.normal(size=12),
            joint_vel=rng.normal(size=12),
            joint_torque=rng.normal(size=12),
            gyro=rng.normal(size=3),
            accel=rng.normal(size=3) + [0.0, 0.0, 9.81],
            quat_wxyz=np.asarray(quat),
        )
        for _ in range(n)
    ]


def _stack(samples):
    keys = ("joint_pos", "joint_vel", "joint_torque", "gyro", "accel", "quat_wxyz")
    return {k: np.stack([getattr(s, k) for s in samples]) for k in keys}


def test_features_reduce_the_samples_as_documented():
    s = _samples()
    st = _stack(s)
    f = step_features(**st)
    assert f.shape == (FEATURE_DIM,) and FEATURE_DIM == 45
    np.testing.assert_allclose(f[SL["accel"]], st["accel"].mean(0), rtol=1e-6)
    np.testing.assert_allclose(f[SL["gyro"]], st["gyro"].mean(0), rtol=1e-6)
    np.testing.assert_allclose(f[SL["joint_torque"]], st["joint_torque"].mean(0), rtol=1e-6)
    np.testing.assert_allclose(f[SL["joint_pos"]], s[-1].joint_pos, rtol=1e-6)
    np.testing.assert_allclose(f[SL["joint_vel"]], s[-1].joint_vel, rtol=1e-6)
    np.testing.assert_allclose(f[SL["gravity"]], [0.0, 0.0, -1.0], atol=1e-7)
    # rolled +90 deg about x: the world's down (0, 0, -1) is the trunk's -y... R^T g
    c = math.sqrt(0.5)
    g = step_features(**_stack(_samples(quat=(c, c, 0.0, 0.0))))[SL["gravity"]]
    np.testing.assert_allclose(g, [0.0, -1.0, 0.0], atol=1e-6)
    # batched: [N, S, *] gives [N, 45], row by row the same
    both = {k: np.stack([v, v]) for k, v in st.items()}
    np.testing.assert_allclose(step_features(**both), np.stack([f, f]))


def _net(seed: int = 0, history: int = 3, memory_s: float = 0.0, axes: str = "xyz") -> ForceNet:
    torch.manual_seed(seed)
    cfg = ForceNetConfig(history=history, hidden=(16, 8), memory_s=memory_s, memory_axes=axes)
    net = ForceNet(cfg)
    rng = np.random.default_rng(seed)
    mem = rng.normal(size=(50, FEATURE_DIM)) if memory_s > 0 else None
    net.set_normalization(rng.normal(size=(50, history, FEATURE_DIM)), mem)
    return net.eval()


def test_numpy_forward_equals_the_torch_network_and_survives_a_file(tmp_path):
    net = _net()
    est = ProprioForceEstimator(net)
    w = np.random.default_rng(1).normal(size=(3, FEATURE_DIM))
    with torch.no_grad():
        ref = net(torch.from_numpy(w[None].astype(np.float32)))[0].numpy()
    np.testing.assert_allclose(est.forward(w), ref, rtol=1e-4, atol=1e-4)
    net.save(tmp_path / "f.pt", {"version": "0.0.1"})
    again = ProprioForceEstimator.from_pretrained(tmp_path / "f.pt")
    np.testing.assert_allclose(again.forward(w), est.forward(w), rtol=1e-12)
    assert again.metadata == {"version": "0.0.1"}
    torch.save({"kind": "policy"}, tmp_path / "other.pt")
    with pytest.raises(ConfigError, match="not a force_net"):
        ForceNet.load(tmp_path / "other.pt")
    with pytest.raises(ConfigError, match="no such file"):
        ProprioForceEstimator.from_pretrained("no_such_estimator")


def test_running_mean_by_hand():
    """m_0 = f_0, then weights 1/(k+1) until they fall below 1/memory_steps: with 2
    steps, f = 1, 3, 5, 7 gives 1, 2 (1/2), 3.5 (1/2, not 1/3), 5.25."""
    f = np.broadcast_to(np.array([1.0, 3.0, 5.0, 7.0])[:, None, None], (4, 2, FEATURE_DIM))
    m = running_mean(f, memory_steps=2.0)
    np.testing.assert_allclose(m[:, 1, 0], [1.0, 2.0, 3.5, 5.25])
    # a long horizon is the plain mean of the steps so far
    np.testing.assert_allclose(running_mean(f, 1e9)[:, 0, 7], [1.0, 2.0, 3.0, 4.0], rtol=1e-6)
    assert ForceNetConfig(memory_s=10.0).memory_steps == pytest.approx(500.0)


def test_the_estimator_keeps_the_memory_the_training_computes():
    """Online, one step at a time, the memory is :func:`running_mean` of the step
    features since the reset; a step with NaN restarts the window but not the memory
    (it skips that step), nor does :meth:`restart`; :meth:`reset` forgets it."""
    net = _net(history=2, memory_s=0.06)  # 3 policy steps
    est = ProprioForceEstimator(net)
    steps = [_samples(4, seed=k) for k in range(6)]
    feats = np.stack([step_features(**_stack(s)) for s in steps])
    for s in steps[:3]:
        est.update(s)
    np.testing.assert_allclose(est._buf[2], running_mean(feats[:3], 3.0)[-1], rtol=1e-5)
    bad = [dataclasses.replace(x, gyro=np.array([np.nan, 0.0, 0.0])) for x in steps[3]]
    assert not est.update(bad).healthy
    for s in steps[4:]:
        e = est.update(s)
    keep = feats[[0, 1, 2, 4, 5]]
    np.testing.assert_allclose(est._buf[2], running_mean(keep, 3.0)[-1], rtol=1e-5)
    window = np.stack([feats[4], feats[5]])
    np.testing.assert_allclose(e.force_body, est.forward(window, est._buf[2]), rtol=1e-6)
    est.restart()  # the window alone
    assert not est.update(steps[0]).healthy
    after = running_mean(np.vstack([keep, feats[:1]]), 3.0)[-1]
    np.testing.assert_allclose(est._buf[2], after, rtol=1e-5)
    est.reset()
    est.update(steps[5])
    np.testing.assert_allclose(est._buf[2], feats[5], rtol=1e-6)
    with pytest.raises(InputError, match="memory"):
        est.forward(window)


def test_the_training_memory_starts_at_the_first_step_s_samples():
    """A collected run's row 0 is a placeholder (no samples before the first step): the
    training's memory starts at row 1, as a deployed estimator's starts at its first
    update; a NaN feature is refused, naming the features."""
    from hybrid_hac.experiments.force_net_train import memory_of

    f = np.zeros((4, 1, FEATURE_DIM), np.float32)
    f[1:, 0, 0] = [2.0, 4.0, 6.0]  # row 0 stays the placeholder zero
    m = memory_of({"features": f}, ForceNetConfig(memory_s=1e9))
    assert np.isnan(m[0]).all()
    np.testing.assert_allclose(m[1:, 0, 0], [2.0, 3.0, 4.0])
    assert memory_of({"features": f}, ForceNetConfig(memory_s=0.0)) is None
    f[2, 0, 5] = np.nan
    with pytest.raises(InputError, match="features"):
        memory_of({"features": f}, ForceNetConfig(memory_s=10.0))


@pytest.mark.parametrize("axes", ["xyz", "z"])
def test_a_net_with_memory_forward_and_files(tmp_path, axes):
    net = _net(history=3, memory_s=10.0, axes=axes)
    rng = np.random.default_rng(2)
    w, m = rng.normal(size=(3, FEATURE_DIM)), rng.normal(size=FEATURE_DIM)
    with torch.no_grad():
        w32, m32 = (torch.from_numpy(x[None].astype(np.float32)) for x in (w, m))
        ref = net(w32, m32)[0].numpy()
        with pytest.raises(InputError, match="memory"):
            net(w32)
    est = ProprioForceEstimator(net)
    np.testing.assert_allclose(est.forward(w, m), ref, rtol=1e-4, atol=1e-4)
    if axes == "z":  # the memory moves the vertical force alone
        with torch.no_grad():
            other = net(w32, m32 + 1.0)[0].numpy()
        np.testing.assert_allclose(other[:2], ref[:2], rtol=1e-6)
        assert abs(other[2] - ref[2]) > 1e-4
        net.save(tmp_path / "z.pt")
        again = ProprioForceEstimator.from_pretrained(tmp_path / "z.pt")
        np.testing.assert_allclose(again.forward(w, m), est.forward(w, m), rtol=1e-6)
    # a file from before the memory (its config has no memory_s) loads without one
    old = _net(history=3)
    old.save(tmp_path / "old.pt")
    blob = torch.load(tmp_path / "old.pt", weights_only=True)
    del blob["config"]["memory_s"]
    torch.save(blob, tmp_path / "old.pt")
    again, _ = ForceNet.load(tmp_path / "old.pt")
    assert again.config.memory_s == 0.0
    with pytest.raises(ConfigError, match="memory_s"):
        ForceNetConfig(memory_s=-1.0)
    with pytest.raises(ConfigError, match="memory_axes"):
        ForceNetConfig(memory_axes="xy")


@pytest.mark.parametrize("axes", ["xyz", "z"])
def test_the_memory_tells_a_payload_from_a_push(one_torch_thread, axes):
    """Each robot carries a constant offset c (a payload's weight) in its accelerometer
    and the label is the rest of the reading (the push): a window alone cannot tell c
    from the push, the running mean of the episode can (to about 1/sqrt(t) of the push's
    spread after t steps; the memoryless optimum shrinks the reading, about 0.95 of the
    spread). The net with a memory must err by less than 0.6 of the memoryless one's
    (0.37 against 0.74 when written)."""
    rng = np.random.default_rng(0)

    def run(n_robots):
        T = 80
        feats = rng.normal(size=(T, n_robots, FEATURE_DIM)).astype(np.float32)
        push = feats[..., SL["accel"]].copy()
        payload = rng.normal(scale=3.0, size=(1, n_robots, 3)).astype(np.float32)
        feats[..., SL["accel"]] += payload
        ok = np.ones((T, n_robots), bool)
        ok[:20] = False  # scored once the mean has seen 20 steps
        return {"features": feats, "force": push, "ok": ok}

    train, test = run(100), run(30)
    axis = slice(None) if axes == "xyz" else slice(2, 3)  # the outputs the memory serves
    errs = {}
    for memory_s in (0.0, 100.0):
        cfg = ForceNetConfig(history=2, hidden=(64,), memory_s=memory_s, memory_axes=axes)
        est = predict(fit([train], cfg, epochs=60, batch=256), test)
        good = np.isfinite(est).all(-1)
        e = est[good][:, axis] - test["force"][good][:, axis]
        errs[memory_s] = float(np.sqrt(np.mean(e**2)))
    assert errs[100.0] < 0.6 * errs[0.0], errs


def test_warm_up_faults_and_the_estimate_in_both_frames():
    est = ProprioForceEstimator(_net(history=3))
    for k in range(2):
        e = est.update(_samples(seed=k))
        assert not e.healthy and f"{k + 1} of 3" in e.problems[0] and e.source == "proprio"
    e = est.update(_samples(seed=2))
    assert e.healthy
    bad = _samples(seed=3)
    bad[1] = dataclasses.replace(bad[1], accel=np.array([np.nan, 0.0, 9.81]))
    e = est.update(bad)
    assert not e.healthy and "NaN" in e.problems[0]
    assert not est.update(_samples(seed=4)).healthy  # the history restarted
    with pytest.raises(InputError, match="samples"):
        est.update([])
    # yawed 90 deg: the world force is the trunk force turned by +90 deg about z
    c = math.sqrt(0.5)
    est.reset()
    for k in range(3):
        e = est.update(_samples(seed=k, quat=(c, 0.0, 0.0, c)))
    fb, fw = e.force_body, e.force_world
    np.testing.assert_allclose(fw, [-fb[1], fb[0], fb[2]], atol=1e-9)


def test_config_names_the_bad_field():
    with pytest.raises(ConfigError, match="history"):
        ForceNetConfig(history=0)
    with pytest.raises(ConfigError, match="hidden"):
        ForceNetConfig(hidden=())


def test_windows_end_at_their_step_and_skip_the_unscored():
    T, N, H = 6, 2, 3
    feats = np.arange(T * N * FEATURE_DIM, dtype=np.float32).reshape(T, N, FEATURE_DIM)
    ok = np.ones((T, N), bool)
    ok[:2, 0] = False  # robot 0 scored from step 2
    ok[4:, 1] = False  # robot 1 fell at step 4
    t, n = window_index(ok, H)
    assert sorted(zip(t.tolist(), n.tolist(), strict=True)) == [
        (2, 0), (2, 1), (3, 0), (3, 1), (4, 0), (5, 0)
    ]  # fmt: skip
    w = windows(feats, np.array([4]), np.array([0]), H)
    np.testing.assert_array_equal(w[0], feats[2:5, 0])


def test_noise_free_features_are_the_plain_ones_and_a_bias_shifts_the_accel():
    rng = np.random.default_rng(0)
    st = {k: v[None] for k, v in _stack(_samples()).items()}  # N = 1
    zero = SensorNoise(0, 0, 0, 0, 0, 0, 0, 0)
    errors = {"accel_bias": np.zeros((1, 3)), "torque_scale": np.ones((1, 12))}
    np.testing.assert_allclose(noisy_features(st, zero, errors, rng), step_features(**st))
    errors = {"accel_bias": np.array([[0.5, -0.2, 0.1]]), "torque_scale": np.full((1, 12), 1.1)}
    f = noisy_features(st, zero, errors, rng)[0]
    plain = step_features(**st)[0]
    np.testing.assert_allclose(f[SL["accel"]] - plain[SL["accel"]], [0.5, -0.2, 0.1], atol=1e-5)
    np.testing.assert_allclose(f[SL["joint_torque"]], 1.1 * plain[SL["joint_torque"]], rtol=1e-5)


def test_the_fit_learns_a_momentum_balance_it_was_not_told(one_torch_thread):
    """The force is m a - sum(tau) k (a linear balance of the features the observer
    would use, over the window's mean), noise elsewhere: the fit must find it from
    4,000 windows within a few seconds to an error under 10 % of the force's spread."""
    rng = np.random.default_rng(0)

    def run(n_robots):
        T = 60
        feats = rng.normal(size=(T, n_robots, FEATURE_DIM)).astype(np.float32)
        a = feats[..., SL["accel"]]
        tau = feats[..., SL["joint_torque"]]
        force = 12.0 * a - 2.0 * tau[..., :3]
        force = np.stack([force[max(0, t - 1) : t + 1].mean(0) for t in range(T)])
        ok = np.ones((T, n_robots), bool)
        return {"features": feats, "force": force.astype(np.float32), "ok": ok}

    train, test = run(80), run(20)
    net = fit([train], ForceNetConfig(history=2, hidden=(64,), memory_s=0.0), epochs=40, batch=256)
    est = predict(net, test)
    good = np.isfinite(est).all(-1)
    err = np.sqrt(np.mean((est[good] - test["force"][good]) ** 2))
    assert err < 0.1 * test["force"].std(), err


def test_the_runtime_features_are_step_features():
    """The estimator's one-robot reduction (written out for speed) gives the same
    feature vector as the batched :func:`step_features` the training used."""
    est = ProprioForceEstimator(_net(history=3))
    for n_samples, quat in ((4, (0.9, 0.1, -0.3, 0.2)), (1, (1.0, 0.0, 0.0, 0.0))):
        s = _samples(n_samples, seed=n_samples, quat=np.asarray(quat) / np.linalg.norm(quat))
        est.update(s)
        np.testing.assert_allclose(est._buf[-1], step_features(**_stack(s)), atol=1e-5)


def test_a_collected_walk_has_the_physics_the_features_name(one_torch_thread):
    """Two robots walking the force protocol for 1.5 s: the features are finite where
    scored, the accelerometer's mean along the trunk's z is about g and the gravity
    direction about (0, 0, -1) while it walks upright, and the labels are within the
    protocol's bound."""
    from hybrid_hac.experiments.force_net_train import collect

    run = collect("go1_low", seed=5, num_envs=2, episode_length=1.5)
    T = run["features"].shape[0]
    assert run["features"].shape == (T, 2, FEATURE_DIM) and run["force"].shape == (T, 2, 3)
    # scored from the forces' start at 0.5 s (step k ends at (k + 1) dt)
    assert run["ok"][: round(0.5 / run["dt"]) - 1].sum() == 0 and run["ok"][-1].all()
    f = run["features"][run["ok"]]
    assert np.isfinite(f).all() and len(f) > 20
    assert abs(np.median(f[:, SL["accel"]][:, 2]) - 9.81) < 1.0
    np.testing.assert_allclose(np.median(f[:, SL["gravity"]], axis=0), [0, 0, -1], atol=0.1)
    assert np.abs(run["force"][run["ok"]]).max() <= 50.0 + 1e-3  # the protocol's bound


def test_robots_of_a_one_sample_driver_get_the_last_sample_s_features(one_torch_thread):
    """``one_sample_share=1``: every robot's features are those of the last sample of
    each step, as ``samples_per_step=1`` gives them (no sensor errors, the same walk)."""
    from hybrid_hac.experiments.force_net_train import collect

    zero = SensorNoise(0, 0, 0, 0, 0, 0, 0, 0)
    a = collect("go1_low", seed=5, num_envs=2, noise=zero, episode_length=1.0,
                one_sample_share=1.0)  # fmt: skip
    b = collect("go1_low", seed=5, num_envs=2, noise=zero, episode_length=1.0,
                samples_per_step=1)  # fmt: skip
    c = collect("go1_low", seed=5, num_envs=2, noise=zero, episode_length=1.0)
    np.testing.assert_allclose(a["features"], b["features"], atol=1e-6)
    assert not np.allclose(a["features"][5:, :, SL["accel"]], c["features"][5:, :, SL["accel"]])
