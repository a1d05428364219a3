"""The fused force: inverse-variance weighting by hand, one input, none, and the
controller reporting it without changing its decisions."""

from __future__ import annotations

import numpy as np
import pytest

from hybrid_hac.errors import ConfigError
from hybrid_hac.estimation.fusion import ForceFusion, FusionConfig
from hybrid_hac.estimation.types import ForceEstimate


def _est(f, healthy=True, source=""):
    f = np.asarray(f, float)
    return ForceEstimate(force_world=f, force_body=f, healthy=healthy, source=source)


def test_two_steady_inputs_meet_at_their_inverse_variance_average():
    # sigma 8 N (learned) and 1.2 N (observer) on x: weights 1/64 and 1/1.44, so
    # 10 N and 12 N fuse to (10/64 + 12/1.44) / (1/64 + 1/1.44) = 11.956 N
    cfg = FusionConfig(sigma_learned=(8.0, 8.0, 8.0), sigma_observer=(1.2, 1.2, 1.2),
                       process_std=1e-6)  # fmt: skip
    fusion = ForceFusion(cfg)
    for _ in range(2000):
        out = fusion.update(0.02, _est([10.0, 0, 0]), _est([12.0, 0, 0]))
    expect = (10 / 64 + 12 / 1.44) / (1 / 64 + 1 / 1.44)
    assert out.force_body[0] == pytest.approx(expect, abs=0.02)
    assert out.healthy and out.source == "fused"
    np.testing.assert_allclose(out.force_world, np.full(3, np.nan))  # no orientation given


def test_one_healthy_input_is_followed_and_none_is_held_as_unhealthy():
    fusion = ForceFusion()
    q = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])  # yaw 90 deg
    for _ in range(100):
        out = fusion.update(0.02, _est([5.0, 0, 0]), _est([50.0, 0, 0], healthy=False), q)
    assert out.force_body[0] == pytest.approx(5.0, abs=1e-3)
    np.testing.assert_allclose(out.force_world, [0.0, 5.0, 0.0], atol=1e-3)
    held = fusion.update(0.02, None, _est([np.nan, 0, 0]))
    assert not held.healthy and held.problems
    assert held.force_body[0] == pytest.approx(5.0, abs=1e-3)
    # after a fast step in the observer's force the fused one follows within ~0.1 s
    for _ in range(5):
        out = fusion.update(0.02, _est([5.0, 0, 0]), _est([25.0, 0, 0]))
    assert out.force_body[0] > 23.0


def test_bad_settings_name_the_field():
    with pytest.raises(ConfigError, match=r"fusion\.sigma_observer"):
        FusionConfig(sigma_observer=(1.0, 0.0, 1.0))
    with pytest.raises(ConfigError, match=r"fusion\.process_std"):
        FusionConfig(process_std=-1.0)


def test_the_rotation_is_the_quaternions_matrix():
    from hybrid_hac.estimation.fusion import rotate_wxyz
    from hybrid_hac.robot import quat_to_rotmat_wxyz

    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        v = rng.normal(size=3)
        np.testing.assert_allclose(rotate_wxyz(q, v), quat_to_rotmat_wxyz(q) @ v, atol=1e-12)
