"""PPO losses against hand-worked numbers; storage; update; state_dict round trip."""

from __future__ import annotations

import copy
import math

import pytest
import torch
from torch.distributions import Normal, kl_divergence

from hybrid_hac.errors import ConfigError, HybridHacError, InputError
from hybrid_hac.policy.networks import ActorCriticConfig, HacActorCritic
from hybrid_hac.rl.ppo import (
    PPO,
    PPOConfig,
    RolloutStorage,
    adapt_learning_rate,
    bootstrap_time_outs,
    compute_gae,
    cpu_has_fast_bf16,
    gaussian_kl,
    resolve_precision,
    squared_error,
    surrogate_loss,
    value_loss,
)

OBS, CRITIC, H, A = 5, 8, 3, 2
T, N = 6, 4


# -- pure losses ---------------------------------------------------------------------


def test_surrogate_loss_hand_worked():
    # clip 0.2; old log-prob 0, so ratio r = exp(log_prob).
    # r=1.5, A= 1: max(-1.5, -1.2) = -1.2   (clipped at 1.2)
    # r=0.5, A= 1: max(-0.5, -0.8) = -0.5   (pessimistic: unclipped)
    # r=1.5, A=-2: max( 3.0,  2.4) =  3.0   (pessimistic: unclipped)
    # r=0.5, A=-2: max( 1.0,  1.6) =  1.6   (clipped at 0.8)
    # mean = (-1.2 - 0.5 + 3.0 + 1.6) / 4 = 0.725
    log_probs = torch.log(torch.tensor([1.5, 0.5, 1.5, 0.5]))
    advantages = torch.tensor([1.0, 1.0, -2.0, -2.0])
    loss = surrogate_loss(log_probs, torch.zeros(4), advantages, 0.2)
    torch.testing.assert_close(loss, torch.tensor(0.725))


def test_value_loss_hand_worked():
    # clip 0.2; V = [1.0, 0.0, 1.0], V_old = [0.5, 0.1, 0.5], R = [2.0, 1.0, 0.6]
    # s1: plain (1-2)^2 = 1;       clipped V = 0.5 + 0.2 = 0.7, (0.7-2)^2 = 1.69 -> 1.69
    # s2: plain (0-1)^2 = 1;       clipped V = 0.1 - 0.1 = 0.0 (inside range)   -> 1.0
    # s3: plain (1-0.6)^2 = 0.16;  clipped V = 0.7, (0.7-0.6)^2 = 0.01          -> 0.16
    # clipped: (1.69 + 1 + 0.16) / 3 = 0.95; unclipped: (1 + 1 + 0.16) / 3 = 0.72
    values = torch.tensor([1.0, 0.0, 1.0])
    old = torch.tensor([0.5, 0.1, 0.5])
    returns = torch.tensor([2.0, 1.0, 0.6])
    torch.testing.assert_close(value_loss(values, old, returns, 0.2), torch.tensor(0.95))
    torch.testing.assert_close(
        value_loss(values, old, returns, 0.2, use_clipped=False), torch.tensor(0.72)
    )


def test_gaussian_kl_hand_worked_and_vs_torch():
    # old N(0, 1), new N(1, 2): log 2 + (1 + 1) / 8 - 1/2 = 0.693147 + 0.25 - 0.5; two dims
    kl = gaussian_kl(torch.zeros(1, 2), torch.ones(1, 2), torch.ones(1, 2), torch.full((1, 2), 2.0))
    torch.testing.assert_close(kl, torch.tensor([2 * (math.log(2.0) - 0.25)]))
    gen = torch.Generator().manual_seed(0)
    m0, m1 = torch.randn(5, 3, generator=gen), torch.randn(5, 3, generator=gen)
    s0, s1 = torch.rand(5, 3, generator=gen) + 0.1, torch.rand(5, 3, generator=gen) + 0.1
    torch.testing.assert_close(
        gaussian_kl(m0, s0, m1, s1), kl_divergence(Normal(m0, s0), Normal(m1, s1)).sum(-1)
    )


@pytest.mark.parametrize(
    ("kl", "expected"),
    [(0.05, 1e-3 / 1.5), (0.001, 1.5e-3), (0.01, 1e-3), (0.02, 1e-3), (0.005, 1e-3)],
)
def test_adapt_learning_rate(kl, expected):
    assert adapt_learning_rate(1e-3, kl, 0.01, 1e-5, 1e-2) == pytest.approx(expected)


def test_adapt_learning_rate_clamps():
    assert adapt_learning_rate(1e-2, 0.0, 0.01, 1e-5, 1e-2) == 1e-2
    assert adapt_learning_rate(1.2e-5, 1.0, 0.01, 1e-5, 1e-2) == 1e-5


def test_squared_error_sums_components_and_masks():
    pred = torch.tensor([[1.0, 2.0], [0.0, 0.0], [3.0, 0.0]])
    target = torch.zeros(3, 2)
    # per-sample |e|^2 = [5, 0, 9]
    torch.testing.assert_close(squared_error(pred, target), torch.tensor(14.0 / 3.0))
    mask = torch.tensor([True, False, True])
    torch.testing.assert_close(squared_error(pred, target, mask), torch.tensor(7.0))
    assert squared_error(pred, target, torch.zeros(3, dtype=torch.bool)).item() == 0.0
    nan_row = pred.clone().requires_grad_(True)
    with torch.no_grad():
        nan_row[1] = float("nan")
    loss = squared_error(nan_row, target, mask)
    loss.backward()
    assert loss.item() == 7.0 and torch.isfinite(nan_row.grad).all()


def test_ppo_config_validation():
    with pytest.raises(ConfigError, match="schedule"):
        PPOConfig(schedule="linear")
    with pytest.raises(ConfigError, match="gamma"):
        PPOConfig(gamma=1.5)
    with pytest.raises(ConfigError, match="num_mini_batches"):
        PPOConfig(num_mini_batches=0)


# -- storage -------------------------------------------------------------------------


def make_ac(seed=0, **overrides) -> HacActorCritic:
    torch.manual_seed(seed)
    cfg = dict(
        obs_dim=OBS,
        critic_obs_dim=CRITIC,
        history_len=H,
        num_actions=A,
        encoder_hidden=(16,),
        latent_dim=4,
        head_hidden=(8,),
        decoder_hidden=(8,),
        actor_hidden=(16,),
        critic_hidden=(16,),
    )
    cfg.update(overrides)
    return HacActorCritic(ActorCriticConfig(**cfg))


def fill_storage(ac, seed=0, storage_seed=0) -> RolloutStorage:
    """A storage filled with random but policy-consistent data (fixed by `seed`)."""
    gen = torch.Generator().manual_seed(seed)
    storage = RolloutStorage(T, N, (H, OBS), CRITIC, A, seed=storage_seed)
    for _ in range(T):
        history = torch.randn(N, H, OBS, generator=gen)
        critic_obs = torch.randn(N, CRITIC, generator=gen)
        with torch.no_grad():
            latent = ac.latent(history)
            dist = ac.distribution(history[:, -1], latent)
            actions = dist.mean + dist.stddev * torch.randn(N, A, generator=gen)
            log_probs = dist.log_prob(actions).sum(-1)
            values = ac.evaluate(critic_obs)
        time_outs = torch.rand(N, generator=gen) < 0.1
        dones = time_outs | (torch.rand(N, generator=gen) < 0.1)
        storage.add(
            history=history,
            critic_obs=critic_obs,
            actions=actions,
            log_probs=log_probs,
            values=values,
            action_mean=dist.mean,
            action_std=dist.stddev,
            rewards=torch.randn(N, generator=gen),
            dones=dones,
            time_outs=time_outs,
            base_lin_vel_body=torch.randn(N, 3, generator=gen),
            force_body=20.0 * torch.randn(N, 3, generator=gen),
            next_obs=torch.randn(N, OBS, generator=gen),
        )
    return storage


def test_storage_compute_returns_bootstraps_time_outs_then_gae():
    ac = make_ac()
    storage = fill_storage(ac)
    last = torch.randn(N)
    storage.compute_returns(last, 0.99, 0.95, normalize_advantages=False)
    rewards = bootstrap_time_outs(storage.rewards, storage.values, storage.time_outs, 0.99)
    adv, ret = compute_gae(rewards, storage.values, storage.dones, last, 0.99, 0.95)
    torch.testing.assert_close(storage.advantages, adv)
    torch.testing.assert_close(storage.returns, ret)
    torch.testing.assert_close(storage.next_obs_valid, ~storage.dones)
    storage.compute_returns(last, 0.99, 0.95)
    assert abs(storage.advantages.mean().item()) < 1e-5
    assert storage.advantages.std().item() == pytest.approx(1.0, abs=1e-4)


def test_storage_mini_batches_cover_every_sample_once_per_epoch_and_are_seeded():
    ac = make_ac()
    a, b = fill_storage(ac, storage_seed=3), fill_storage(ac, storage_seed=3)
    for s in (a, b):
        s.compute_returns(torch.zeros(N), 0.99, 0.95)
    batches_a = list(a.mini_batch_generator(3, 2))
    batches_b = list(b.mini_batch_generator(3, 2))
    assert len(batches_a) == 6
    for x, y in zip(batches_a, batches_b):
        torch.testing.assert_close(x.history, y.history, rtol=0, atol=0)
    flat_hist = a.history.reshape(T * N, -1)
    for epoch in range(2):
        seen = torch.cat(
            [
                mb.history.reshape(mb.history.shape[0], -1)
                for mb in batches_a[3 * epoch : 3 * epoch + 3]
            ]
        )
        assert seen.shape[0] == T * N
        match = (seen[:, None, :] == flat_hist[None]).all(-1)
        assert (match.sum(0) == 1).all()  # every sample exactly once
    assert batches_a[0].next_obs_valid.dtype == torch.bool
    assert batches_a[0].old_mean.shape[1:] == (A,)


def test_storage_guards():
    ac = make_ac()
    storage = fill_storage(ac)
    with pytest.raises(HybridHacError, match="compute_returns"):
        next(storage.mini_batch_generator(2, 1))
    with pytest.raises(HybridHacError, match="full"):
        storage.add(**{k: getattr(storage, k)[0] for k in storage._shapes()})
    storage.clear()
    bad = {k: getattr(storage, k)[0] for k in storage._shapes()}
    bad["force_body"] = torch.zeros(N, 2)
    with pytest.raises(InputError, match="force_body"):
        storage.add(**bad)
    with pytest.raises(HybridHacError, match="only 0"):
        storage.compute_returns(torch.zeros(N), 0.99, 0.95)


# -- PPO update ----------------------------------------------------------------------


def test_update_reports_losses_and_trains_encoder_from_all_losses():
    ac = make_ac()
    ppo = PPO(ac, PPOConfig(num_learning_epochs=2, num_mini_batches=2))
    storage = fill_storage(ac)
    ppo.compute_returns(storage, torch.randn(N, CRITIC))
    before = {k: v.clone() for k, v in ac.state_dict().items()}
    stats = ppo.update(storage)
    assert set(stats) == {
        "surrogate", "value", "entropy", "kl", "lr",
        "velocity_loss", "force_loss", "reconstruction_loss", "total",
    }  # fmt: skip
    assert all(math.isfinite(v) for v in stats.values())
    assert stats["force_loss"] > 0 and stats["velocity_loss"] > 0
    for name in ("encoder.0.weight", "force_head.0.weight", "decoder.0.weight", "actor.0.weight"):
        assert not torch.equal(before[name], ac.state_dict()[name]), name


def test_supervised_loss_alone_reaches_encoder():
    # L_sup must train the shared encoder (not only the heads and decoder).
    ac = make_ac()
    history = torch.randn(6, H, OBS)
    est = ac.estimator_forward(history)
    (
        squared_error(est.force_scaled, torch.ones(6, 3))
        + squared_error(ac.decode(est.latent), torch.zeros(6, OBS))
    ).backward()
    assert ac.encoder[0].weight.grad.abs().sum() > 0
    assert ac.actor[0].weight.grad is None


def test_ablated_force_head_has_zero_loss_and_is_not_trained():
    ac = make_ac(use_force_head=False)
    ppo = PPO(ac, PPOConfig(num_learning_epochs=2, num_mini_batches=2))
    storage = fill_storage(ac)
    ppo.compute_returns(storage, torch.randn(N, CRITIC))
    head_before = [p.clone() for p in ac.force_head.parameters()]
    stats = ppo.update(storage)
    assert stats["force_loss"] == 0.0
    assert stats["velocity_loss"] > 0
    for p, q in zip(head_before, ac.force_head.parameters()):
        assert torch.equal(p, q)


def test_adaptive_schedule_changes_lr_and_fixed_does_not():
    for schedule in ("adaptive", "fixed"):
        ac = make_ac()
        ppo = PPO(ac, PPOConfig(schedule=schedule, desired_kl=1e-9))  # any kl is "too big"
        storage = fill_storage(ac)
        ppo.compute_returns(storage, torch.randn(N, CRITIC))
        stats = ppo.update(storage)
        if schedule == "fixed":
            assert stats["lr"] == 1e-3
        else:
            assert stats["lr"] < 1e-3
            assert ppo.optimizer.param_groups[0]["lr"] == stats["lr"]


def test_state_dict_round_trip_gives_identical_next_update(tmp_path):
    cfg = PPOConfig(num_learning_epochs=2, num_mini_batches=2)
    ac_a = make_ac(seed=1)
    ppo_a = PPO(ac_a, cfg)
    first = fill_storage(ac_a, seed=0)
    ppo_a.compute_returns(first, torch.zeros(N, CRITIC))
    ppo_a.update(first)
    assert ppo_a.learning_rate != cfg.learning_rate  # adaptive lr moved: must be restored
    path = tmp_path / "ckpt.pt"
    torch.save({"model": ac_a.state_dict(), "ppo": ppo_a.state_dict()}, path)

    ac_b = make_ac(seed=99)  # different init, overwritten by the checkpoint
    ppo_b = PPO(ac_b, cfg)
    ckpt = torch.load(path, weights_only=True)
    ac_b.load_state_dict(ckpt["model"])
    ppo_b.load_state_dict(ckpt["ppo"])
    assert ppo_b.learning_rate == ppo_a.learning_rate

    second_a = fill_storage(ac_a, seed=5, storage_seed=7)
    second_b = fill_storage(ac_b, seed=5, storage_seed=7)
    ppo_a.compute_returns(second_a, torch.ones(N, CRITIC))
    ppo_b.compute_returns(second_b, torch.ones(N, CRITIC))
    stats_a, stats_b = ppo_a.update(second_a), ppo_b.update(second_b)
    assert stats_a == stats_b
    for (name, x), y in zip(ac_a.state_dict().items(), ac_b.state_dict().values()):
        assert torch.equal(x, y), name


def test_estimator_learning_rate_is_fixed_while_the_policy_rate_adapts():
    from hybrid_hac.policy.networks import ActorCriticConfig, HacActorCritic
    from hybrid_hac.rl.ppo import PPO, PPOConfig

    ac = HacActorCritic(
        ActorCriticConfig(obs_dim=5, critic_obs_dim=4, history_len=2, num_actions=2)
    )
    ppo = PPO(ac, PPOConfig(estimator_learning_rate=3e-4))
    groups = ppo.optimizer.param_groups
    assert len(groups) == 2
    est = {
        id(p)
        for m in (ac.encoder, ac.force_head, ac.velocity_head, ac.decoder)
        for p in m.parameters()
    }
    assert {id(p) for p in groups[1]["params"]} == est
    assert sum(p.numel() for g in groups for p in g["params"]) == sum(
        p.numel() for p in ac.parameters()
    )
    ppo._set_learning_rate(5e-3)
    assert groups[0]["lr"] == 5e-3 and groups[1]["lr"] == 3e-4
    # a state saved with one group loads into two (Adam restarts) and keeps the rate
    single = PPO(ac, PPOConfig())
    single._set_learning_rate(2e-4)
    ppo.load_state_dict(single.state_dict())
    assert ppo.learning_rate == 2e-4 and groups[1]["lr"] == 3e-4
    # and a two-group state round-trips
    ppo2 = PPO(ac, PPOConfig(estimator_learning_rate=3e-4))
    ppo2.load_state_dict(ppo.state_dict())
    assert [g["lr"] for g in ppo2.optimizer.param_groups] == [2e-4, 3e-4]


# -- update precision ----------------------------------------------------------------


def test_resolve_precision():
    assert resolve_precision("fp32", "cpu") == "fp32"
    assert resolve_precision("bf16", "cpu") == "bf16"
    assert resolve_precision("auto", "cpu") in ("bf16", "fp32")
    assert resolve_precision("auto", "meta") == "fp32"  # only a CPU with hardware bf16
    with pytest.raises(ConfigError, match="update_precision"):
        resolve_precision("fp16", "cpu")
    with pytest.raises(ConfigError, match="update_precision"):
        PPOConfig(update_precision="half")


@pytest.mark.parametrize(
    ("avx512_bf16", "amx_tile", "amx_granted", "expected"),
    [
        (True, False, False, True),  # AVX512-BF16 (e.g. AMD Zen 4): hardware bf16 products
        (False, True, True, True),  # AMX with the kernel's permission
        (False, True, False, False),  # AMX flag, tiles refused by the OS
        (False, False, False, False),  # AVX2 or plain AVX-512: emulated, slower than fp32
    ],
)
def test_cpu_has_fast_bf16_reads_avx512_bf16_and_amx(
    monkeypatch, avx512_bf16, amx_tile, amx_granted, expected
):
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: avx512_bf16)
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: amx_tile)
    monkeypatch.setattr(torch.cpu, "_init_amx", lambda: amx_granted)
    assert cpu_has_fast_bf16() is expected
    assert resolve_precision("auto", "cpu") == ("bf16" if expected else "fp32")


def _loss_and_grad(ac, ppo, mb):
    ac.zero_grad(set_to_none=True)
    losses = ppo.minibatch_losses(mb)
    losses["total"].backward()
    grad = torch.cat([p.grad.flatten() for p in ac.parameters() if p.grad is not None])
    return {k: float(v.detach()) for k, v in losses.items()}, grad


def test_bf16_losses_and_gradient_match_fp32():
    """The bf16 update computes the same losses and gradient direction as fp32.

    Network sizes of the shipped low level's order (wide enough that bf16's 8-bit
    mantissa errors average out as they do in training); the figures measured on a
    real rollout of the 65 M-sample policy were cosine 0.9999, gradient norm ratio
    1.004, values within 0.3 %.
    """
    torch.manual_seed(0)
    ac = make_ac(encoder_hidden=(128, 64), actor_hidden=(128, 64), critic_hidden=(128, 64))
    storage = fill_storage(ac)
    ppo32 = PPO(ac, PPOConfig(update_precision="fp32"))
    ppo16 = PPO(ac, PPOConfig(update_precision="bf16"))
    assert (ppo32.precision, ppo16.precision) == ("fp32", "bf16")
    ppo32.compute_returns(storage, torch.randn(N, CRITIC))
    mb = next(storage.mini_batch_generator(1, 1))
    l32, g32 = _loss_and_grad(ac, ppo32, mb)
    l16, g16 = _loss_and_grad(ac, ppo16, mb)
    assert all(isinstance(v, float) for v in l16.values())
    for key in ("surrogate", "value", "velocity_loss", "force_loss", "reconstruction_loss"):
        assert l16[key] == pytest.approx(l32[key], rel=0.03, abs=2e-3), key
    # fp32 reproduces the rollout's log-probabilities; bf16 within a few per cent
    assert l32["kl"] < 1e-6
    assert l16["kl"] < 1e-3
    cos = torch.nn.functional.cosine_similarity(g32, g16, dim=0)
    assert float(cos) > 0.99
    assert float(g16.norm() / g32.norm()) == pytest.approx(1.0, abs=0.05)


def test_optimizer_state_of_an_unfused_adam_loads_fused_and_records_precision():
    """A checkpoint written by a per-tensor Adam (before 2026-12-13) resumes with the
    fused implementation, and the next step equals the per-tensor one's."""
    torch.manual_seed(0)
    ac = make_ac()
    storage = fill_storage(ac)
    old = PPO(ac, PPOConfig(update_precision="fp32"))
    old.optimizer = torch.optim.Adam(old._param_groups(), lr=old.learning_rate)  # unfused
    old.compute_returns(storage, torch.randn(N, CRITIC))
    old.update(storage)
    saved = old.state_dict()
    assert saved["optimizer"]["param_groups"][0]["fused"] is None
    assert saved["precision"] == "fp32"
    weights = {k: v.clone() for k, v in ac.state_dict().items()}
    batches = storage.state_dict()  # the same mini-batches for both next updates

    new = PPO(ac, PPOConfig(update_precision="fp32"))
    new.load_state_dict(copy.deepcopy(saved))  # Adam's moments are updated in place
    assert new.optimizer.param_groups[0]["fused"] is True
    new.update(storage)
    after_fused = {k: v.clone() for k, v in ac.state_dict().items()}

    ac.load_state_dict(weights)
    storage.load_state_dict(batches)
    old.load_state_dict(copy.deepcopy(saved))
    old.optimizer.param_groups[0]["fused"] = None  # the reference: per-tensor loop
    old.update(storage)
    for k, v in ac.state_dict().items():
        torch.testing.assert_close(after_fused[k], v, rtol=1e-5, atol=1e-6, msg=k)
