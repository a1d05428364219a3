"""GAE and time-out bootstrapping against hand-worked numbers."""

from __future__ import annotations

import pytest
import torch

from hybrid_hac.errors import InputError
from hybrid_hac.rl.ppo import bootstrap_time_outs, compute_gae

GAMMA, LAM = 0.9, 0.5  # gamma * lam = 0.45


def test_gae_single_env_no_done():
    # r = [1, 2, 3], V = [0.5, 1.0, 1.5], V_T = 2.0, no done.
    # t=2: delta = 3 + 0.9*2.0 - 1.5 = 3.3                  A2 = 3.3
    # t=1: delta = 2 + 0.9*1.5 - 1.0 = 2.35                 A1 = 2.35 + 0.45*3.3   = 3.835
    # t=0: delta = 1 + 0.9*1.0 - 0.5 = 1.4                  A0 = 1.4  + 0.45*3.835 = 3.12575
    # returns = A + V = [3.62575, 4.835, 4.8]
    rewards = torch.tensor([[1.0], [2.0], [3.0]])
    values = torch.tensor([[0.5], [1.0], [1.5]])
    dones = torch.zeros(3, 1, dtype=torch.bool)
    adv, ret = compute_gae(rewards, values, dones, torch.tensor([2.0]), GAMMA, LAM)
    torch.testing.assert_close(adv, torch.tensor([[3.12575], [3.835], [3.3]]))
    torch.testing.assert_close(ret, torch.tensor([[3.62575], [4.835], [4.8]]))


def test_gae_two_envs_done_in_the_middle():
    # env 0: as in the single-env test.
    # env 1: r = [1, 0, -1], V = [0.2, 0.4, 0.6], V_T = 1.0, done after t=1.
    # t=2: delta = -1 + 0.9*1.0 - 0.6 = -0.7                A2 = -0.7
    # t=1: done -> no bootstrap: delta = 0 - 0.4 = -0.4     A1 = -0.4 (A2 not carried)
    # t=0: delta = 1 + 0.9*0.4 - 0.2 = 1.16                 A0 = 1.16 + 0.45*(-0.4) = 0.98
    # returns = [1.18, 0.0, -0.1]
    rewards = torch.tensor([[1.0, 1.0], [2.0, 0.0], [3.0, -1.0]])
    values = torch.tensor([[0.5, 0.2], [1.0, 0.4], [1.5, 0.6]])
    dones = torch.tensor([[False, False], [False, True], [False, False]])
    adv, ret = compute_gae(rewards, values, dones, torch.tensor([2.0, 1.0]), GAMMA, LAM)
    torch.testing.assert_close(adv, torch.tensor([[3.12575, 0.98], [3.835, -0.4], [3.3, -0.7]]))
    torch.testing.assert_close(ret, torch.tensor([[3.62575, 1.18], [4.835, 0.0], [4.8, -0.1]]))


def test_gae_lambda_one_gives_discounted_monte_carlo_returns():
    # Cross-check with an independent definition: with lam = 1 the return is the
    # discounted sum of rewards to the episode end (or to T, then + gamma^k V_T).
    gen = torch.Generator().manual_seed(0)
    T, N, gamma = 7, 3, 0.8
    rewards = torch.randn(T, N, generator=gen, dtype=torch.float64)
    values = torch.randn(T, N, generator=gen, dtype=torch.float64)
    last = torch.randn(N, generator=gen, dtype=torch.float64)
    dones = torch.rand(T, N, generator=gen) < 0.3
    _, ret = compute_gae(rewards, values, dones, last, gamma, 1.0)
    expected = torch.empty(T, N, dtype=torch.float64)
    for n in range(N):
        for t in range(T):
            total, discount, k = 0.0, 1.0, t
            while True:
                total += discount * float(rewards[k, n])
                discount *= gamma
                if dones[k, n]:
                    break
                k += 1
                if k == T:
                    total += discount * float(last[n])
                    break
            expected[t, n] = total
    torch.testing.assert_close(ret, expected)


def test_bootstrap_time_outs_hand_worked():
    # gamma = 0.5: only time-out entries gain gamma * V.
    # [[1, 2 + 0.5*20], [3 + 0.5*30, 4]] = [[1, 12], [18, 4]]
    rewards = torch.tensor([[1.0, 2.0], [3.0, 4.0]])
    values = torch.tensor([[10.0, 20.0], [30.0, 40.0]])
    time_outs = torch.tensor([[False, True], [True, False]])
    out = bootstrap_time_outs(rewards, values, time_outs, 0.5)
    torch.testing.assert_close(out, torch.tensor([[1.0, 12.0], [18.0, 4.0]]))
    torch.testing.assert_close(rewards, torch.tensor([[1.0, 2.0], [3.0, 4.0]]))  # pure


def test_gae_rejects_bad_shapes():
    with pytest.raises(InputError, match="last_values"):
        compute_gae(
            torch.zeros(3, 2), torch.zeros(3, 2), torch.zeros(3, 2), torch.zeros(3), 0.9, 0.9
        )
    with pytest.raises(InputError, match="same shape"):
        compute_gae(
            torch.zeros(3, 2), torch.zeros(3, 1), torch.zeros(3, 2), torch.zeros(2), 0.9, 0.9
        )
