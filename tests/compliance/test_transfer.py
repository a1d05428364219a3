"""The bumpless transfer of the compliance residual across mode changes, by hand at
50 Hz (dt = 0.02 s), and in the controller."""

from __future__ import annotations

import numpy as np
import pytest

from hybrid_hac.compliance.transfer import ResidualTransfer
from hybrid_hac.errors import ConfigError

DT = 0.02


def _walk(tr, mode, residual, steps, walking=True):
    out = []
    for _ in range(steps):
        r = tr.step(mode, residual, walking, DT)
        if walking:
            tr.applied(r)
        out.append(r)
    return np.array(out)


def test_an_offset_decays_linearly_over_the_transfer_time():
    """[1, 0, 0.5] under mode A, then mode B's zero residual: the first step of B
    applies the whole offset, then 1 - k/50 of it at step k, zero from step 50 on."""
    tr = ResidualTransfer(1.0)
    a = np.array([1.0, 0.0, 0.5])
    np.testing.assert_allclose(_walk(tr, "A", a, 5), np.tile(a, (5, 1)))
    out = _walk(tr, "B", np.zeros(3), 60)
    for k in (0, 1, 25, 49):
        np.testing.assert_allclose(out[k], a * (1 - k / 50), atol=1e-12)
    np.testing.assert_allclose(out[50:], 0.0, atol=1e-12)


def test_the_new_modes_residual_moves_at_once_under_the_offset():
    """Under a transfer the new mode's own changes pass unchanged: applied = new + the
    decaying offset (here the law's residual grows by 0.01 per step)."""
    tr = ResidualTransfer(0.5)
    _walk(tr, "A", np.array([0.4, 0.0, 0.0]), 3)
    out = [tr.step("B", np.array([0.01 * k, 0, 0]), True, DT) for k in range(30)]
    for k, r in enumerate(out):
        frac = max(0.0, 1 - k / 25)
        assert r[0] == pytest.approx(0.01 * k + 0.4 * frac, abs=1e-12)


def test_no_decay_while_the_policy_does_not_walk():
    """A change during a fault (the ladder drives the joints): the offset waits at its
    full value and decays once the policy walks again, from the last walking residual."""
    tr = ResidualTransfer(1.0)
    a = np.array([0.0, -1.0, 0.0])
    _walk(tr, "LEARNED", a, 10)
    blind = _walk(tr, "SAFE", np.zeros(3), 20, walking=False)
    np.testing.assert_allclose(blind, np.tile(a, (20, 1)))
    back = _walk(tr, "SAFE", np.zeros(3), 50)
    np.testing.assert_allclose(back[0], a)
    np.testing.assert_allclose(back[25], 0.5 * a, atol=1e-12)


def test_a_change_during_a_transfer_starts_from_what_was_applied():
    """A (1) -> B (0) -> C (-1): at the switch to C the applied residual is 1 - 20/50 =
    0.6 (one step of B repeats A's last value: 0.62), so C's offset is 1.62 and no step
    moves the residual by more than 1.62 / 50; the switches themselves do not move it."""
    tr = ResidualTransfer(1.0)
    out = np.concatenate(
        [
            _walk(tr, "A", np.array([1.0, 0.0, 0.0]), 10),
            _walk(tr, "B", np.zeros(3), 20),
            _walk(tr, "C", np.array([-1.0, 0.0, 0.0]), 60),
        ]
    )
    steps = np.abs(np.diff(out[:, 0]))
    assert steps.max() == pytest.approx(1.62 / 50)
    assert steps[9] == 0.0 and steps[29] == 0.0  # the switches to B and to C
    assert out[-1, 0] == pytest.approx(-1.0)


def test_zero_transfer_time_switches_at_once_and_bad_times_are_refused():
    tr = ResidualTransfer(0.0)
    _walk(tr, "A", np.ones(3), 3)
    np.testing.assert_allclose(tr.step("B", np.zeros(3), True, DT), 0.0)
    with pytest.raises(ConfigError, match=r"ControllerConfig\.transfer_time"):
        ResidualTransfer(-0.1)
    with pytest.raises(ConfigError, match=r"ControllerConfig\.transfer_time"):
        ResidualTransfer(float("inf"))


def test_reset_forgets_the_offset():
    tr = ResidualTransfer(1.0)
    _walk(tr, "A", np.ones(3), 3)
    tr.reset()
    np.testing.assert_allclose(tr.step("B", np.zeros(3), True, DT), 0.0)
