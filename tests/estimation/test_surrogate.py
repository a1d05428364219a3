"""The training-time stand-in of the observer: lag, error, reset, state, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from hybrid_hac.errors import ConfigError, InputError
from hybrid_hac.estimation.surrogate import ObserverSurrogate, SurrogateConfig


def test_noise_free_step_response_is_first_order():
    """With no noise or bias the estimate of a 20 N step is 20 (1 - exp(-k dt / tau))."""
    tau = (0.05, 0.05)
    s = ObserverSurrogate(3, 0.02, SurrogateConfig(tau, (0.0, 0.0), 0.0), np.random.default_rng(0))
    f = np.tile([20.0, -10.0, 0.0], (3, 1))
    for k in range(1, 11):
        est = s.update(f)
        np.testing.assert_allclose(est, f * (1.0 - np.exp(-k * 0.02 / 0.05)), rtol=1e-12)
    # After 10 steps (4 tau): 98.2 % of the step.
    assert est[0, 0] == pytest.approx(20.0 * (1.0 - np.exp(-4.0)))


def test_error_statistics_and_reset():
    cfg = SurrogateConfig((0.03, 0.1), (2.0, 2.0), 1.5)
    s = ObserverSurrogate(4000, 0.02, cfg, np.random.default_rng(1))
    assert np.all((s.tau >= 0.03) & (s.tau <= 0.1))
    zero = np.zeros((4000, 3))
    est = s.update(zero)
    # Zero force: the estimate is bias (std 1.5) + noise (std 2): std 2.5 per axis.
    assert np.std(est) == pytest.approx(2.5, rel=0.03)
    np.testing.assert_allclose(est.mean(axis=0), 0.0, atol=0.15)
    # The bias is constant over an episode: two reads differ by noise only (std 2 sqrt 2).
    d = s.update(zero) - est
    assert np.std(d) == pytest.approx(2.0 * np.sqrt(2.0), rel=0.03)
    s.update(np.full((4000, 3), 30.0))
    s.reset(np.array([0, 1]))
    np.testing.assert_array_equal(s.filtered[:2], 0.0)
    assert np.all(s.filtered[2:] > 0)


def test_state_round_trip_reproduces_the_stream():
    a = ObserverSurrogate(5, 0.02, rng=np.random.default_rng(2))
    f = np.random.default_rng(3).normal(0, 20, (5, 3))
    a.update(f)
    b = ObserverSurrogate(5, 0.02, rng=np.random.default_rng(99))
    b.load_state_dict(a.state_dict())
    b.rng.bit_generator.state = a.rng.bit_generator.state
    np.testing.assert_array_equal(a.update(f), b.update(f))


def test_bad_input_names_the_field():
    s = ObserverSurrogate(2, 0.02)
    with pytest.raises(InputError, match=r"force: expected shape \(2, 3\)"):
        s.update(np.zeros((3, 3)))
    with pytest.raises(ConfigError, match="time_constant"):
        SurrogateConfig(time_constant=(0.1, 0.05))
    with pytest.raises(ConfigError, match="dt"):
        ObserverSurrogate(2, 0.0)
