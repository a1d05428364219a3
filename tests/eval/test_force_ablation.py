"""The force-head ablation's variants (hybrid_hac/experiments/force_ablation.py): each
takes exactly one source of variation away, and the score is the model card's."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from hybrid_hac.experiments.force_ablation import VARIANTS, score, variant_config
from hybrid_hac.policy.layouts import PRIVILEGED_PARAMS
from hybrid_hac.sim.config import EnvConfig
from hybrid_hac.sim.randomization import nominal_params, sample_params


def _draw(cfg: EnvConfig, n: int = 200) -> np.ndarray:
    return sample_params(cfg.domain_rand, n, np.random.default_rng(0))


def test_a_collapsed_range_draws_the_nominal_value_and_leaves_the_others_random():
    base = EnvConfig(num_envs=4)
    nominal = nominal_params()
    # the variant's name and its column among the drawn properties
    for name, column in (
        ("trunk_mass", "trunk_mass_delta"),
        ("friction", "friction"),
        ("kp_factor", "kp_factor"),
        ("action_delay", "action_delay"),
    ):
        p = _draw(variant_config(base, name))
        j = PRIVILEGED_PARAMS.index(column)
        np.testing.assert_array_equal(p[:, j], nominal[j])
        others = [k for k in range(len(PRIVILEGED_PARAMS)) if k != j]
        assert (p[:, others].std(axis=0) > 0).sum() >= len(others) - 1
    assert variant_config(base, "protocol") is base


def test_switches_and_noise_channels():
    base = EnvConfig(num_envs=4)
    nom = variant_config(base, "nominal")
    assert not nom.domain_rand.enabled and not nom.noise.enabled
    np.testing.assert_array_equal(_draw(nom), np.tile(nominal_params(), (200, 1)))
    assert not variant_config(base, "no_noise").noise.enabled
    assert variant_config(base, "no_noise").domain_rand == base.domain_rand
    jv = variant_config(base, "noise_joint_vel").noise
    assert jv.joint_vel == 0.0 and jv.ang_vel == base.noise.ang_vel and jv.enabled
    with pytest.raises(ValueError, match="variant"):
        variant_config(base, "noise_torque")
    assert len(set(VARIANTS)) == len(VARIANTS)


def test_score_is_the_settled_error_of_the_surviving_steps():
    # 2 robots, 6 steps of 0.02 s; the force changes at step 0 only; the estimate errs by
    # (3, 4, 0) N on robot 0 and (0, 0, 2) on robot 1; robot 1 falls at step 4
    T, N, dt = 6, 2, 0.02
    time = dt * np.arange(1, T + 1)
    force_world = np.ones((T, N, 3))
    truth = np.zeros((T, N, 3))
    est = truth + np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 2.0]])
    failures = np.zeros((T, N), bool)
    failures[4:, 1] = True
    rec = SimpleNamespace(
        time=time,
        valid=np.ones((T, N), bool),
        failures=failures,
        force_world=force_world,
        force_body_prev=truth,
        est={"force_learned_body": est},
    )
    s = score(rec, start=0.0)
    # settled: steps whose previous step began >= 0.3 s after the change: none in 0.12 s
    assert s["samples"] == 0
    rec.time = 0.1 * np.arange(1, T + 1)  # 0.1 s steps: steps 4 and 5 are settled
    s = score(rec, start=0.0)
    assert s["samples"] == 2  # robot 0 at steps 4, 5 (robot 1 has fallen)
    assert s["force_hrmse"] == pytest.approx(5.0)
    assert s["rmse_z"] == pytest.approx(0.0)
    assert s["survival"] == 0.5
