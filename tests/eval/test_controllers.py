"""The analytic controller's correction: cut when applied, the law's own when recorded."""

from __future__ import annotations

from types import MethodType, SimpleNamespace

import numpy as np
import pytest
import torch

from hybrid_hac.compliance import AdmittanceLaw
from hybrid_hac.eval.controllers import HacAnalyticController
from hybrid_hac.sim.env import LocomotionEnv


class _StillPolicy:
    """Stands in for the low level: zero actions and estimates, shapes of the real one."""

    config = SimpleNamespace(force_scale=20.0)

    def eval(self):
        return self

    def estimator_forward(self, h):
        self.seen = h.numpy().copy()
        n = h.shape[0]
        return SimpleNamespace(
            latent=torch.zeros(n, 22),
            force_scaled=torch.zeros(n, 3),
            velocity_body=torch.zeros(n, 3),
        )

    def action_mean(self, obs, latent):
        return torch.zeros(obs.shape[0], 12)


def _env(n: int = 2):
    """The parts of a LocomotionEnv a controller touches; its history's newest
    observation holds the command, as the environment builds it."""
    ranges = ((-2.0, 2.0), (-1.0, 1.0), (-2.0, 2.0))
    env = SimpleNamespace(
        num_envs=n,
        commands=np.tile([1.0, 0.0, 0.5], (n, 1)),
        command_offset=np.zeros((n, 3)),
        cfg=SimpleNamespace(commands=SimpleNamespace(ranges=ranges)),
        obs_layout=SimpleNamespace(slice=lambda name: {"command": slice(1, 4)}[name]),
        history=np.zeros((n, 10, 4), np.float32),
    )
    env.history[:, :, 1:4] = env.commands[:, None]
    env.set_command_offset = MethodType(LocomotionEnv.set_command_offset, env)
    return env


@pytest.mark.parametrize("feed_back", [True, False])
def test_analytic_correction_is_cut_when_applied_and_recorded_whole_when_not(feed_back):
    # Continuous law, alpha 10 N, beta 10 N s/m: 30 N along trunk x -> (30 - 10) / 10 =
    # 2.0 m/s; robot 1 is pushed along -x -> -2.0 m/s. Command vx 1.0 in (-2, 2): applied
    # 1.0 + 2.0 = 3.0 is cut to 2.0 (a' = 1.0); 1.0 - 2.0 = -1.0 is inside (a' = -2.0).
    law = AdmittanceLaw(alpha=10.0, beta=10.0, form="continuous")
    policy = _StillPolicy()
    ctrl = HacAnalyticController(policy, law, feed_back=feed_back)
    env = _env()
    force = np.array([[30.0, 0.0, 0.0], [-30.0, 0.0, 0.0]])
    ctrl.observers.observe = lambda env: (force, np.zeros((2, 3)), np.ones(2, bool))
    _, rec = ctrl.act({"history": env.history}, env)
    if feed_back:
        np.testing.assert_allclose(rec["residual"], [[1.0, 0.0, 0.0], [-2.0, 0.0, 0.0]])
        np.testing.assert_allclose(env.command_offset, rec["residual"])
        # The low level acts on c + a' in this very step (its newest observation).
        want = env.commands + rec["residual"]
        np.testing.assert_allclose(policy.seen[:, -1, 1:4], want)
        np.testing.assert_allclose(env.history[:, -1, 1:4], want)
    else:
        np.testing.assert_allclose(rec["residual"], [[2.0, 0.0, 0.0], [-2.0, 0.0, 0.0]])
        np.testing.assert_allclose(env.command_offset, 0.0)
        np.testing.assert_allclose(policy.seen[:, -1, 1:4], env.commands)  # c alone
    np.testing.assert_array_equal(rec["mode"], [0, 0])
