"""HacActorCritic and EmpiricalNormalizer: statistics, shapes, latent layout, ablations."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from hybrid_hac.errors import ConfigError, InputError
from hybrid_hac.policy.networks import ActorCriticConfig, EmpiricalNormalizer, HacActorCritic

OBS, CRITIC, H, A, Z = 7, 11, 4, 5, 6


def small_config(**overrides) -> ActorCriticConfig:
    base = dict(
        obs_dim=OBS,
        critic_obs_dim=CRITIC,
        history_len=H,
        num_actions=A,
        encoder_hidden=(32,),
        latent_dim=Z,
        head_hidden=(16,),
        decoder_hidden=(16,),
        actor_hidden=(32, 32),
        critic_hidden=(32,),
    )
    base.update(overrides)
    return ActorCriticConfig(**base)


def random_inputs(batch=8, seed=0):
    gen = torch.Generator().manual_seed(seed)
    history = 3.0 * torch.randn(batch, H, OBS, generator=gen) + 1.0
    critic_obs = torch.randn(batch, CRITIC, generator=gen)
    return history, critic_obs


# -- normalizer ----------------------------------------------------------------------


def test_normalizer_matches_numpy_after_batched_updates():
    rng = np.random.default_rng(0)
    norm = EmpiricalNormalizer(4, eps=1e-2)
    chunks = [
        rng.normal(5.0, 3.0, size=(17, 4)),
        rng.normal(-2.0, 0.5, size=(1, 4)),
        rng.normal(1.0, 10.0, size=(3, 6, 4)),  # leading axes are flattened
        rng.normal(0.0, 1.0, size=(250, 4)),
    ]
    for chunk in chunks:
        norm.update(torch.as_tensor(chunk, dtype=torch.float32))
    data = np.concatenate([c.reshape(-1, 4) for c in chunks]).astype(np.float32)
    assert norm.count.item() == data.shape[0]
    np.testing.assert_allclose(norm.mean64.numpy(), data.mean(0), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(norm.var64.numpy(), data.var(0), rtol=1e-6)
    np.testing.assert_allclose(norm.std.numpy(), np.sqrt(data.var(0) + 1e-2), rtol=1e-5)
    x = torch.as_tensor(data[:5])
    expected = np.clip((data[:5] - data.mean(0)) / np.sqrt(data.var(0) + 1e-2), -5, 5)
    np.testing.assert_allclose(norm(x).numpy(), expected, rtol=1e-4, atol=1e-5)


def test_normalizer_clips_frozen_in_eval_and_until():
    norm = EmpiricalNormalizer(2, until=10)
    norm.update(torch.tensor([[0.0, 0.0], [2.0, 2.0]]))  # mean 1, var 1
    assert norm(torch.tensor([[1000.0, -1000.0]])).tolist() == [[5.0, -5.0]]
    norm.eval()
    norm.update(torch.full((100, 2), 50.0))
    assert norm.count.item() == 2
    norm.train()
    norm.update(torch.zeros(9, 2))  # 11 samples: over `until` afterwards
    norm.update(torch.full((5, 2), 50.0))
    assert norm.count.item() == 11
    assert {"mean", "std", "count", "mean64", "var64"} <= set(norm.state_dict())


def test_normalizer_rejects_wrong_dim():
    with pytest.raises(InputError, match="last axis 3"):
        EmpiricalNormalizer(3)(torch.zeros(2, 4))


# -- config --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("obs_dim", 0),
        ("history_len", -1),
        ("latent_dim", 2.5),
        ("actor_hidden", ()),
        ("encoder_hidden", (32, 0)),
        ("activation", "sigmoidish"),
        ("force_scale", 0.0),
        ("init_noise_std", -1.0),
        ("use_force_head", 1),
    ],
)
def test_config_rejects_bad_values_naming_the_field(field, value):
    with pytest.raises(ConfigError, match=field):
        small_config(**{field: value})


def test_config_defaults_match_paper_sizes():
    cfg = ActorCriticConfig(obs_dim=45, critic_obs_dim=200)
    assert (cfg.history_len, cfg.num_actions, cfg.latent_dim) == (10, 12, 16)
    assert cfg.latent_size == 22
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.obs_dim = 3  # type: ignore[misc]


# -- network -------------------------------------------------------------------------


def test_shapes_and_latent_layout():
    torch.manual_seed(0)
    ac = HacActorCritic(small_config(force_scale=20.0))
    history, critic_obs = random_inputs()
    z, f_n, v = ac.estimate(history)
    latent = ac.latent(history)
    assert z.shape == (8, Z) and f_n.shape == (8, 3) and v.shape == (8, 3)
    assert ac.latent_size == Z + 6 and latent.shape == (8, ac.latent_size)
    torch.testing.assert_close(latent[:, :Z], z)
    torch.testing.assert_close(latent[:, Z : Z + 3] * 20.0, f_n)
    torch.testing.assert_close(latent[:, Z + 3 :], v)
    assert ac.decode(latent).shape == (8, OBS)
    dist = ac.distribution(history[:, -1], latent)
    assert dist.mean.shape == (8, A)
    actions, log_prob, mean, std, l = ac.act(history)
    assert actions.shape == (8, A) and log_prob.shape == (8,) and l.shape == latent.shape
    assert mean.shape == std.shape == (8, A)
    torch.testing.assert_close(std, torch.ones(8, A))  # init_noise_std = 1
    assert ac.evaluate(critic_obs).shape == (8,)
    assert ac.act_inference(history).shape == (8, A)


def test_act_inference_is_deterministic_and_obs_defaults_to_last_history_entry():
    torch.manual_seed(0)
    ac = HacActorCritic(small_config())
    history, critic_obs = random_inputs()
    ac.update_normalizers(history, critic_obs)
    first = ac.act_inference(history)
    torch.testing.assert_close(ac.act_inference(history), first, rtol=0, atol=0)
    torch.testing.assert_close(ac(history), first, rtol=0, atol=0)
    torch.testing.assert_close(ac.act_inference(history, history[:, -1]), first, rtol=0, atol=0)
    _, _, mean, _, _ = ac.act(history)
    torch.testing.assert_close(mean, first)
    other_obs = history[:, 0]
    assert not torch.allclose(ac.act_inference(history, other_obs), first)


def test_update_normalizers_uses_newest_history_entry_only():
    ac = HacActorCritic(small_config())
    history, critic_obs = random_inputs(batch=16)
    ac.update_normalizers(history, critic_obs)
    assert ac.obs_normalizer.count.item() == 16
    torch.testing.assert_close(
        ac.obs_normalizer.mean64, history[:, -1].double().mean(0), rtol=1e-6, atol=1e-6
    )
    assert ac.critic_obs_normalizer.count.item() == 16


@pytest.mark.parametrize("head", ["force", "velocity"])
def test_ablated_head_feeds_exact_zeros(head):
    torch.manual_seed(0)
    ac = HacActorCritic(small_config(**{f"use_{head}_head": False}))
    history, _ = random_inputs()
    _, f_n, v = ac.estimate(history)
    latent = ac.latent(history)
    ablated, kept = (f_n, v) if head == "force" else (v, f_n)
    sl = slice(Z, Z + 3) if head == "force" else slice(Z + 3, Z + 6)
    assert torch.count_nonzero(ablated) == 0
    assert torch.count_nonzero(latent[:, sl]) == 0
    assert torch.count_nonzero(kept) > 0
    assert latent.shape == (8, Z + 6)  # same shapes as the full model


def test_bad_input_shapes_raise():
    ac = HacActorCritic(small_config())
    with pytest.raises(InputError, match="history"):
        ac.act_inference(torch.zeros(2, H + 1, OBS))
    with pytest.raises(InputError, match="critic_obs"):
        ac.evaluate(torch.zeros(2, CRITIC + 1))


def test_state_dict_carries_normalizers_and_round_trips():
    torch.manual_seed(0)
    a = HacActorCritic(small_config())
    history, critic_obs = random_inputs()
    a.update_normalizers(history, critic_obs)
    b = HacActorCritic(small_config())
    b.load_state_dict(a.state_dict())
    assert "obs_normalizer.mean" in a.state_dict() and "log_std" in a.state_dict()
    torch.testing.assert_close(b.act_inference(history), a.act_inference(history), rtol=0, atol=0)
    torch.testing.assert_close(b.evaluate(critic_obs), a.evaluate(critic_obs), rtol=0, atol=0)


def test_exportable_with_dynamic_batch():
    ac = HacActorCritic(small_config()).eval()
    history, _ = random_inputs()
    batch = torch.export.Dim("batch", min=2)
    exported = torch.export.export(ac, (history,), dynamic_shapes={"history": {0: batch}})
    torch.testing.assert_close(exported.module()(history), ac.act_inference(history))
    assert exported.module()(history[:3]).shape == (3, A)


# -- temporal-convolution encoder ----------------------------------------------------


def test_conv_output_length_hand_worked():
    """50 steps, kernels 8/5/5, strides 4/1/1: (50 - 8) // 4 + 1 = 11, 11 - 5 + 1 = 7,
    7 - 5 + 1 = 3; 10 steps leave (10 - 8) // 4 + 1 = 1, then -3 (too short)."""
    from hybrid_hac.policy.networks import conv_output_length

    assert conv_output_length(50, (8, 5, 5), (4, 1, 1)) == 3
    assert conv_output_length(50, (8,), (4,)) == 11
    assert conv_output_length(10, (8, 5, 5), (4, 1, 1)) < 1


def _conv_config(**overrides) -> ActorCriticConfig:
    base = dict(
        history_len=50,
        encoder_type="conv1d",
        conv_embed=8,
        conv_channels=(8, 8, 8),
        conv_kernels=(8, 5, 5),
        conv_strides=(4, 1, 1),
    )
    base.update(overrides)
    return small_config(**base)


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"history_len": 10}, "history_len"),
        ({"conv_kernels": (8, 5)}, "conv_kernels"),
        ({"encoder_type": "gru"}, "encoder_type"),
        ({"conv_embed": 0}, "conv_embed"),
    ],
)
def test_conv_config_errors_name_the_field(overrides, field):
    with pytest.raises(ConfigError, match=field):
        _conv_config(**overrides)


def test_conv_encoder_reads_the_whole_history_and_keeps_the_latent_layout():
    """z has latent_dim entries and depends on every one of the 50 steps but the two
    oldest: kernel 8 at stride 4 covers 48 of 50 steps, and the encoder drops the oldest
    two (an unpadded convolution would drop the two NEWEST)."""
    net = HacActorCritic(_conv_config())
    gen = torch.Generator().manual_seed(1)
    history = torch.randn(4, 50, OBS, generator=gen, requires_grad=True)
    out = net.estimator_forward(history)
    assert out.z.shape == (4, Z) and out.latent.shape == (4, Z + 6)
    out.z.sum().backward()
    per_step = history.grad.abs().sum(dim=(0, 2))  # [50]
    assert (per_step[2:] > 0).all(), per_step
    assert (per_step[:2] == 0).all(), per_step
    assert net.act_inference(history.detach()).shape == (4, A)


def test_conv_encoder_is_exportable_with_dynamic_batch(tmp_path):
    pytest.importorskip("onnx")
    from hybrid_hac.policy.export import onnx_export

    net = HacActorCritic(_conv_config()).eval()
    onnx_export(net, torch.zeros(1, 50, OBS), tmp_path / "conv.onnx", ["history"], ["a"])
    ort = pytest.importorskip("onnxruntime")
    sess = ort.InferenceSession(str(tmp_path / "conv.onnx"), providers=["CPUExecutionProvider"])
    x = torch.randn(3, 50, OBS)
    with torch.no_grad():
        ref = net(x).numpy()
    np.testing.assert_allclose(sess.run(None, {"history": x.numpy()})[0], ref, atol=1e-5)


def test_actor_critic_config_maps_a_stored_network_block():
    """The one mapping from a checkpoint's ``network`` dict: lists become tuples,
    the ablation switches the heads, an unknown field is an error naming it."""
    from hybrid_hac.policy.networks import actor_critic_config

    cfg = actor_critic_config(
        {"encoder_type": "conv1d", "encoder_hidden": [64], "conv_channels": [8, 8, 8]},
        "no-force",
        71,
        100,
        50,
        12,
    )
    assert cfg.encoder_hidden == (64,) and cfg.conv_channels == (8, 8, 8)
    assert cfg.use_velocity_head and not cfg.use_force_head
    with pytest.raises(ConfigError, match="bogus"):
        actor_critic_config({"bogus": 1}, "full", 71, 100, 10, 12)
