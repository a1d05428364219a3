"""The admittance law and the resistance-compliance reward, against hand-worked numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid_hac.compliance import AdmittanceLaw, admittance_correction, compliance_reward
from hybrid_hac.errors import ConfigError, InputError

ALPHA, BETA = 10.0, 10.0
PAPER = AdmittanceLaw(ALPHA, BETA, form="paper")
CONT = AdmittanceLaw(ALPHA, BETA, form="continuous")


# --------------------------------------------------------------------------- the law


@pytest.mark.parametrize("law", [PAPER, CONT], ids=["paper", "continuous"])
@pytest.mark.parametrize("force", [(0.0, 0.0), (5.0, 0.0), (0.0, -9.99), (6.0, 8.0), (-6.0, -8.0)])
def test_zero_at_or_below_threshold(law, force):
    # (6, 8) has |f_xy| = 10 = alpha exactly: still "<= alpha", no correction.
    np.testing.assert_array_equal(law.correction(np.array(force)), [0.0, 0.0, 0.0])


def test_hand_worked_above_threshold():
    # alpha = beta = 10, f = (30, 0): paper (30/10)(1 + 10/30) = 4, continuous (30-10)/10 = 2.
    np.testing.assert_allclose(PAPER.correction(np.array([30.0, 0.0])), [4.0, 0.0, 0.0])
    np.testing.assert_allclose(CONT.correction(np.array([30.0, 0.0])), [2.0, 0.0, 0.0])
    # f = (-18, 24): |f| = 30 along (-0.6, 0.8).
    np.testing.assert_allclose(PAPER.correction(np.array([-18.0, 24.0])), [-2.4, 3.2, 0.0])
    np.testing.assert_allclose(CONT.correction(np.array([-18.0, 24.0])), [-1.2, 1.6, 0.0])
    # beta = 30, alpha = 10, f = (40, 0): paper 50/30, continuous 30/30 = 1.
    np.testing.assert_allclose(
        AdmittanceLaw(10.0, 30.0, "paper").correction(np.array([40.0, 0.0])), [5 / 3, 0, 0]
    )
    np.testing.assert_allclose(
        AdmittanceLaw(10.0, 30.0, "continuous").correction(np.array([40.0, 0.0])), [1.0, 0, 0]
    )


def test_behaviour_at_the_threshold():
    eps = 1e-9
    f_at = np.array([ALPHA, 0.0])
    f_above = np.array([ALPHA + eps, 0.0])
    # Paper form: 0 at the threshold, 2 alpha / beta = 2 m/s just above (the jump).
    np.testing.assert_array_equal(PAPER.correction(f_at), [0.0, 0.0, 0.0])
    np.testing.assert_allclose(PAPER.correction(f_above), [2.0, 0.0, 0.0], atol=1e-9)
    assert PAPER.jump_at_threshold == pytest.approx(2.0)
    # Continuous form: ~0 just above, rising with slope 1/beta.
    np.testing.assert_allclose(CONT.correction(f_above), [0.0, 0.0, 0.0], atol=1e-9)
    assert CONT.jump_at_threshold == 0.0
    dv = CONT.correction(np.array([ALPHA + 1.0, 0.0]))[0]
    assert dv == pytest.approx(CONT.slope * 1.0) == pytest.approx(0.1)
    # Both forms grow with the same slope above the threshold.
    for law in (PAPER, CONT):
        a = law.correction(np.array([20.0, 0.0]))[0]
        b = law.correction(np.array([25.0, 0.0]))[0]
        assert (b - a) / 5.0 == pytest.approx(law.slope)


def test_threshold_on_xyz_is_the_papers_condition():
    # |f_xy| = 8 < alpha but ||f|| = sqrt(64 + 49) = 10.63 > alpha.
    force = np.array([8.0, 0.0, 7.0])
    np.testing.assert_array_equal(PAPER.correction(force), [0.0, 0.0, 0.0])  # default "xy"
    paper_xyz = AdmittanceLaw(ALPHA, BETA, "paper", threshold_on="xyz")
    np.testing.assert_allclose(paper_xyz.correction(force), [(8 + 10) / 10, 0.0, 0.0])
    # The continuous ramp max(|f_xy| - alpha, 0) makes "xyz" equal to "xy".
    cont_xyz = AdmittanceLaw(ALPHA, BETA, "continuous", threshold_on="xyz")
    np.testing.assert_array_equal(cont_xyz.correction(force), [0.0, 0.0, 0.0])
    # A purely vertical force never yields a horizontal correction.
    np.testing.assert_array_equal(paper_xyz.correction(np.array([0.0, 0.0, 50.0])), [0, 0, 0])
    # "xyz" needs fz.
    with pytest.raises(InputError, match=r"force: threshold_on='xyz'.*\(\.\.\., 3\)"):
        paper_xyz.correction(np.array([30.0, 0.0]))


def test_max_correction_clips_magnitude_keeps_direction():
    law = AdmittanceLaw(ALPHA, BETA, "paper", max_correction=1.5)
    out = law.correction(np.array([-18.0, 24.0, 0.0]))  # unclipped (-2.4, 3.2), |.| = 4
    np.testing.assert_allclose(out, [-0.9, 1.2, 0.0])
    assert np.hypot(out[0], out[1]) == pytest.approx(1.5)
    # Under the bound nothing changes: continuous (11 - 10)/10 = 0.1.
    law_c = AdmittanceLaw(ALPHA, BETA, "continuous", max_correction=1.5)
    np.testing.assert_allclose(law_c.correction(np.array([11.0, 0.0])), [0.1, 0.0, 0.0])


@settings(max_examples=200, deadline=None)
@given(
    angle=st.floats(-math.pi, math.pi),
    magnitude=st.floats(0.0, 400.0),
    alpha=st.floats(0.0, 50.0),
    beta=st.floats(1.0, 100.0),
    form=st.sampled_from(["paper", "continuous"]),
)
def test_property_direction_magnitude_heading(angle, magnitude, alpha, beta, form):
    law = AdmittanceLaw(alpha, beta, form)
    direction = np.array([math.cos(angle), math.sin(angle)])
    force = np.array([*(magnitude * direction), 7.0])
    out = law.correction(force)
    assert out[2] == 0.0  # heading held
    norm = np.hypot(out[0], out[1])
    f_xy = np.hypot(force[0], force[1])  # = magnitude up to rounding
    # the law's own comparison of squares, fx fx + fy fy > alpha alpha (x ** 2 may round
    # otherwise at the threshold, where the paper form jumps)
    if force[0] * force[0] + force[1] * force[1] <= alpha * alpha:
        assert norm == 0.0
    else:
        expected = (f_xy + alpha) / beta if form == "paper" else max(f_xy - alpha, 0.0) / beta
        assert norm == pytest.approx(expected, rel=1e-9, abs=1e-12)
        if norm > 0:  # parallel to the force, same sense
            np.testing.assert_allclose(out[:2] / norm, direction, atol=1e-9)


@pytest.mark.parametrize("law", [PAPER, CONT, AdmittanceLaw(5.0, 20.0, max_correction=1.0)])
def test_vectorized_equals_per_sample(law):
    rng = np.random.default_rng(0)
    forces = rng.normal(scale=25.0, size=(64, 3))
    forces[0] = [ALPHA, 0.0, 0.0]
    forces[1] = 0.0
    batch = law.correction(forces)
    assert batch.shape == (64, 3)
    for f, row in zip(forces, batch):
        np.testing.assert_array_equal(law.correction(f), row)
        np.testing.assert_array_equal(law.correction(f[:2]), row)  # (2,) input too
    np.testing.assert_array_equal(law.correction(forces[:, :2]), batch)
    np.testing.assert_array_equal(law.correction_xy(forces), batch[:, :2])
    # Arbitrary leading batch shape.
    assert law.correction(forces.reshape(4, 16, 3)).shape == (4, 16, 3)


def test_torch_matches_numpy_and_keeps_dtype():
    rng = np.random.default_rng(1)
    forces = rng.normal(scale=25.0, size=(32, 3))
    for law in (PAPER, CONT):
        expected = law.correction(forces)
        got64 = law.correction(torch.from_numpy(forces))
        assert got64.dtype == torch.float64
        np.testing.assert_allclose(got64.numpy(), expected, rtol=1e-14, atol=1e-15)
        got32 = law.correction(torch.from_numpy(forces).float())
        assert got32.dtype == torch.float32
        np.testing.assert_allclose(got32.numpy(), expected, rtol=1e-5, atol=1e-5)


def test_gradient_through_law_is_finite_at_zero_force():
    force = torch.tensor([[0.0, 0.0, 0.0], [30.0, 0.0, 0.0], [10.0, 0.0, 0.0]], requires_grad=True)
    PAPER.correction(force).sum().backward()
    assert torch.all(torch.isfinite(force.grad))
    # d(dvx)/d(fx) above the threshold on the force's axis = 1/beta.
    assert force.grad[1, 0].item() == pytest.approx(0.1)


def test_pure_function_is_the_law():
    forces = np.array([[30.0, 0.0], [5.0, 5.0], [-40.0, 30.0]])
    for form in ("paper", "continuous"):
        np.testing.assert_array_equal(
            admittance_correction(forces, ALPHA, BETA, form),
            AdmittanceLaw(ALPHA, BETA, form).correction_xy(forces),
        )
    # Per-env alpha / beta arrays broadcast over the batch: (30+10)/10, (30+20)/25.
    out = admittance_correction(
        np.array([[30.0, 0.0], [30.0, 0.0]]), np.array([10.0, 20.0]), np.array([10.0, 25.0])
    )
    np.testing.assert_allclose(out, [[4.0, 0.0], [2.0, 0.0]])


def test_bad_config_and_input_raise_clear_errors():
    with pytest.raises(ConfigError, match=r"alpha: expected .*>= 0"):
        AdmittanceLaw(-1.0, 10.0)
    with pytest.raises(ConfigError, match=r"beta: expected .*> 0"):
        AdmittanceLaw(10.0, 0.0)
    with pytest.raises(ConfigError, match=r"form: expected one of \('paper', 'continuous'\)"):
        AdmittanceLaw(10.0, 10.0, form="smooth")
    with pytest.raises(ConfigError, match="threshold_on"):
        AdmittanceLaw(10.0, 10.0, threshold_on="z")
    with pytest.raises(ConfigError, match="max_correction"):
        AdmittanceLaw(10.0, 10.0, max_correction=0.0)
    with pytest.raises(ConfigError, match="alpha: expected a float"):
        AdmittanceLaw("10", 10.0)
    with pytest.raises(InputError, match=r"force: expected shape \(\.\.\., 2\) or \(\.\.\., 3\)"):
        PAPER.correction(np.zeros((5, 4)))
    with pytest.raises(InputError, match="force: expected finite"):
        PAPER.correction(np.array([np.nan, 0.0]))
    assert PAPER.slope == pytest.approx(0.1)


# --------------------------------------------------------------------------- the reward


@pytest.mark.parametrize("kind", [np.asarray, torch.tensor], ids=["numpy", "torch"])
def test_reward_hand_worked(kind):
    def r(a, f, form="paper", threshold_on="xy"):
        out = compliance_reward(kind(a), kind(f), 10.0, 10.0, form, threshold_on)
        assert isinstance(out, torch.Tensor if kind is torch.tensor else (np.ndarray, np.floating))
        return float(out)

    # Below threshold: -||a'||^2 = -(1 + 4 + 9).
    assert r([1.0, 2.0, 3.0], [5.0, 0.0, 0.0]) == -14.0
    # Above (paper): target (4, 0); a' = (3, 1, 0.5) -> -(1 + 1) - 0.25.
    assert r([3.0, 1.0, 0.5], [30.0, 0.0, 0.0], "paper") == pytest.approx(-2.25)
    assert r([4.0, 0.0, 0.0], [30.0, 0.0, 0.0], "paper") == 0.0
    # Above (continuous): target (2, 0) -> -(1 + 1) - 0.25.
    assert r([3.0, 1.0, 0.5], [30.0, 0.0, 0.0], "continuous") == pytest.approx(-2.25)
    assert r([2.0, 0.0, 0.0], [30.0, 0.0, 0.0], "continuous") == 0.0
    # The paper's ||f|| > alpha condition: |f_xy| = 8, ||f|| = 10.63 -> target (1.8, 0).
    assert r([0.0, 0.0, 0.0], [8.0, 0.0, 7.0], threshold_on="xyz") == pytest.approx(-3.24)
    assert r([0.0, 0.0, 0.0], [8.0, 0.0, 7.0], threshold_on="xy") == 0.0
    # Batched, two rows: below and above.
    out = compliance_reward(
        kind([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]), kind([[5.0, 0.0], [0.0, -30.0]]), 10.0, 10.0
    )
    np.testing.assert_allclose(np.asarray(out), [-1.0, -16.0])


def test_reward_numpy_and_torch_identical():
    rng = np.random.default_rng(2)
    a = rng.normal(size=(128, 3))
    f = rng.normal(scale=25.0, size=(128, 3))
    for law in (PAPER, CONT, AdmittanceLaw(10.0, 30.0, threshold_on="xyz", max_correction=2.0)):
        r_np = law.reward(a, f)
        r_t = law.reward(torch.from_numpy(a), torch.from_numpy(f))
        assert r_np.shape == (128,) and tuple(r_t.shape) == (128,)
        # Same formula; torch's and NumPy's square roots may differ in the last bit.
        np.testing.assert_allclose(r_t.numpy(), r_np, rtol=1e-14, atol=1e-15)
        # Mixed kinds: the result follows a_prime.
        r_mixed = law.reward(torch.from_numpy(a), f)
        assert isinstance(r_mixed, torch.Tensor)
        np.testing.assert_array_equal(r_mixed.numpy(), r_t.numpy())
        # Per-sample equals batched.
        for i in range(0, 128, 17):
            assert law.reward(a[i], f[i]) == r_np[i]


@pytest.mark.parametrize("law", [PAPER, CONT], ids=["paper", "continuous"])
def test_reward_maximal_and_stationary_at_the_law(law):
    rng = np.random.default_rng(3)
    f = rng.normal(scale=25.0, size=(64, 3))
    target = torch.from_numpy(law.correction(f)).requires_grad_(True)
    r = law.reward(target, torch.from_numpy(f))
    np.testing.assert_array_equal(r.detach().numpy(), 0.0)
    r.sum().backward()
    np.testing.assert_array_equal(target.grad.numpy(), 0.0)  # gradient zero at target
    # Any perturbation lowers it by exactly ||delta||^2.
    delta = rng.normal(scale=0.1, size=(64, 3))
    r_pert = law.reward(law.correction(f) + delta, f)
    np.testing.assert_allclose(r_pert, -np.sum(delta**2, axis=1), rtol=1e-9)
    assert np.all(r_pert < 0)


def test_reward_bad_shapes():
    with pytest.raises(InputError, match=r"a_prime: expected shape \(\.\.\., 3\)"):
        compliance_reward(np.zeros((4, 2)), np.zeros((4, 3)), 10, 10)
    with pytest.raises(InputError, match=r"force: expected batch shape \(4,\)"):
        compliance_reward(np.zeros((4, 3)), np.zeros((5, 3)), 10, 10)
    with pytest.raises(ConfigError, match="beta"):
        compliance_reward(np.zeros(3), np.zeros(3), 10, -1)


@pytest.mark.parametrize("beta", [1e-310, 5e-305])
def test_a_beta_that_makes_the_correction_overflow_is_a_config_error(beta):
    """1e6 N over beta overflows a float for these betas: refused, naming beta."""
    from hybrid_hac.compliance import AdmittanceLaw
    from hybrid_hac.errors import ConfigError

    with pytest.raises(ConfigError, match=r"beta: .* overflow"):
        AdmittanceLaw(alpha=10.0, beta=beta)
    AdmittanceLaw(alpha=10.0, beta=1e-3)  # small, but finite everywhere


def test_residual_command_hand_worked():
    """c = (1.8, 0.6, 0), a' = (0.5, 1.5, -0.3) in the ranges +-2 / +-1 / +-2: applied
    (0.2, 0.4, -0.3), c* = (2.0, 1.0, -0.3); not applied: a' as proposed, c* = c."""
    from hybrid_hac.compliance import residual_command

    lim = ((-2.0, 2.0), (-1.0, 1.0), (-2.0, 2.0))
    c, a = np.array([1.8, 0.6, 0.0]), np.array([0.5, 1.5, -0.3])
    applied, final = residual_command(c, a, lim)
    np.testing.assert_allclose(applied, [0.2, 0.4, -0.3])
    np.testing.assert_allclose(final, [2.0, 1.0, -0.3])
    proposed, same = residual_command(c, a, lim, apply=False)
    np.testing.assert_allclose(proposed, a)
    np.testing.assert_allclose(same, c)
    batch, _ = residual_command(np.tile(c, (4, 1)), np.tile(a, (4, 1)), lim)
    np.testing.assert_allclose(batch, np.tile([0.2, 0.4, -0.3], (4, 1)))


def test_the_heading_option_turns_toward_the_force_hand_worked():
    from hybrid_hac.compliance.admittance import heading_rate

    b = 0.3  # bearing [rad]
    f = np.array(
        [
            [20 * math.cos(b), 20 * math.sin(b)],  # 20 N at 0.3 rad to the left
            [0.0, -20.0],  # to the right, 90 deg: the bound
            [5.0, 5.0],  # under the threshold
            [-20.0, 1e-9],  # from behind, a shade left: a full turn left
        ]
    )
    want = [2.0 * b, -1.0, 0.0, 1.0]
    np.testing.assert_allclose(heading_rate(f, 10.0, 2.0, 1.0), want, atol=1e-9)
    np.testing.assert_allclose(
        heading_rate(torch.tensor(f), 10.0, 2.0, 1.0).numpy(), want, atol=1e-9
    )
    law = AdmittanceLaw(alpha=10.0, beta=10.0, form="continuous", heading_gain=2.0)
    a = law.correction(f)
    np.testing.assert_allclose(a[:, 2], want, atol=1e-9)
    # the reward's maximum (0) is still the law's own output, heading included
    np.testing.assert_allclose(law.reward(a, f), 0.0, atol=1e-12)
    held = a.copy()
    held[:, 2] = 0.0
    np.testing.assert_allclose(law.reward(held, f), -np.square(want), atol=1e-9)
    # off by default: the paper's heading is held
    assert np.all(AdmittanceLaw(alpha=10.0, beta=10.0).correction(f)[:, 2] == 0.0)


@pytest.mark.parametrize(
    "kwargs, field",
    [({"heading_gain": -1.0}, "heading_gain"), ({"max_heading_rate": 0.0}, "max_heading_rate")],
)
def test_bad_heading_settings_name_the_field(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        AdmittanceLaw(**kwargs)


def test_per_robot_impedances_and_replace_hand_worked():
    """Per-robot (alpha, beta) replace the law's (an impedance-conditioned policy's
    draws): 30 N along x with (10, 10) and (20, 5), continuous form: (30 - 10) / 10 =
    2 and (30 - 20) / 5 = 2 m/s; the paper form: (30 + 10) / 10 = 4, (30 + 20) / 5 =
    10 m/s; the reward is minus the squared distance to that target."""
    law = AdmittanceLaw(form="continuous")
    f = np.array([[30.0, 0.0, 0.0], [30.0, 0.0, 0.0]])
    alpha, beta = np.array([10.0, 20.0]), np.array([10.0, 5.0])
    np.testing.assert_allclose(law.correction(f, alpha, beta), [[2, 0, 0], [2, 0, 0]])
    paper = law.replace(form="paper")
    np.testing.assert_allclose(paper.correction(f, alpha, beta)[:, 0], [4.0, 10.0])
    a = np.array([[1.0, 0.0, 0.0], [2.0, 0.0, 0.5]])
    np.testing.assert_allclose(law.reward(a, f, alpha, beta), [-1.0, -0.25])
    assert law.replace(beta=30.0).slope == pytest.approx(1 / 30)
    assert AdmittanceLaw.from_dict(law.to_dict()) == law
    with pytest.raises(ConfigError, match=r"AdmittanceLaw: unknown key\(s\) \['gain'\]"):
        law.replace(gain=1.0)
    with pytest.raises(ConfigError, match=r"^law\.form: expected one of"):
        AdmittanceLaw.from_dict({"form": "linear"})
