"""Networks of the HAC-LOCO low-level policy (paper Sec. III-A): estimator, actor, critic.

Data flow (``B`` = batch, ``H`` = ``history_len``, ``O`` = ``obs_dim``, ``A`` =
``num_actions``, ``Z`` = ``latent_dim``)::

    history [B, H, O] (raw) --obs normalizer--> [B, H, O] --encoder E--> z [B, Z]
        E = "mlp":    flatten [B, H*O] --MLP (encoder_hidden, ELU)--> z
        E = "conv1d": per-step linear embedding [B, H, conv_embed] --1-D temporal
                      convolutions over H (conv_channels / kernels / strides, ELU)
                      --> flatten --MLP (encoder_hidden)--> z   (RMA's adaptation
                      module; :class:`TemporalConvEncoder`)
    z --force head (head_hidden)-->    f_hat_scaled [B, 3]   (f_hat_body / force_scale)
    z --velocity head (head_hidden)--> v_hat_body   [B, 3]   [m/s], trunk frame
    l = [z, f_hat_scaled, v_hat_body]  [B, Z + 6]             (``latent_size``)
    l --decoder D (decoder_hidden)--> o_hat_{t+1} [B, O]      (NORMALIZED obs space)
    [normalized o_t, l] [B, O + Z + 6] --actor pi (actor_hidden)--> mean [B, A]
        with a learnable, state-independent std = exp(log_std) [A]
    critic_obs [B, C] (raw) --critic normalizer--> --critic (critic_hidden)--> value [B]

``o_t`` is always the LAST element of the history (``history[:, -1]``), so every
method that needs ``o_t`` takes it from the history unless it is passed explicitly.
All inputs are RAW (unnormalized) observations; the module normalizes them with its
own :class:`EmpiricalNormalizer` buffers, which live in ``state_dict()`` and are part
of an exported graph (:meth:`HacActorCritic.forward` is :meth:`act_inference`).

The latent ``l`` carries the force estimate in SCALED units (newtons divided by
``force_scale``) so that all entries are O(1); :meth:`HacActorCritic.estimate`
returns it in newtons. Gradients of the PPO loss flow through ``l`` into the heads
and the encoder, as in the paper (``L = L_sup + L_PPO``); nothing is detached.

Ablations (paper Sec. IV-B): ``use_force_head=False`` / ``use_velocity_head=False``
replace that head's output by exact zeros wherever it is used (``l`` and
:meth:`estimate`); the network shapes stay the same and PPO gives the head's loss a
zero weight.

With the default :class:`ActorCriticConfig` (``O`` = obs_dim, ``C`` = critic_obs_dim):
encoder ``10*O -> 256 -> 128 -> 16``; heads ``16 -> 64 -> 3``; decoder
``22 -> 64 -> 128 -> O``; actor ``O+22 -> 512 -> 256 -> 128 -> 12``; critic
``C -> 512 -> 256 -> 128 -> 1``.

Initialisation: orthogonal weights (gain sqrt(2) on hidden layers, 0.01 on the actor's
mean output so the first policy is close to the default pose, 1.0 on every other
output layer), zero biases.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Literal, NamedTuple

import torch
from torch import nn
from torch.distributions import Normal

from hybrid_hac.errors import ConfigError, InputError
from hybrid_hac.robot_params import NUM_JOINTS

__all__ = [
    "ABLATIONS",
    "ACTIVATIONS",
    "ENCODER_TYPES",
    "ActorCriticConfig",
    "EmpiricalNormalizer",
    "NetworkConfig",
    "EstimatorOutput",
    "HacActorCritic",
    "TemporalConvEncoder",
    "actor_critic_config",
    "build_mlp",
    "conv_output_length",
]

ENCODER_TYPES: tuple[str, ...] = ("mlp", "conv1d")
"""Encoder architectures :class:`ActorCriticConfig` accepts."""

ABLATIONS: dict[str, tuple[bool, bool]] = {
    "full": (True, True),
    "no-vel": (False, True),
    "no-force": (True, False),
    "no-both": (False, False),
}
"""Ablation name -> (use velocity head, use force head), the paper's Fig. 5 variants."""


ACTIVATIONS: dict[str, type[nn.Module]] = {
    "elu": nn.ELU,
    "relu": nn.ReLU,
    "leaky_relu": nn.LeakyReLU,
    "tanh": nn.Tanh,
    "silu": nn.SiLU,
    "gelu": nn.GELU,
}
"""Activation names accepted by :class:`ActorCriticConfig`."""


# ----------------------------------------------------------------------------------
# Normalizer
# ----------------------------------------------------------------------------------


class EmpiricalNormalizer(nn.Module):
    """Running mean/variance normalizer with clipping, exported with the policy.

    ``forward(x) = clamp((x - mean) / sqrt(var + eps), -clip, clip)``.

    Statistics are accumulated in float64 (buffers ``count``, ``mean64``, ``var64``)
    with Chan et al.'s parallel (batched Welford) update and copied into the float32
    buffers ``mean`` and ``std`` that :meth:`forward` uses (so an exported graph holds
    only float32 constants). ``var`` is the population variance (``ddof=0``). All
    buffers are persistent: they are saved in ``state_dict()``.

    :meth:`update` is a no-op in eval mode (``module.eval()``) and once ``count``
    has reached ``until`` samples.

    Args:
        dim: size of the last axis of the inputs.
        eps: added to the variance before the square root (guards constant
            features; 1e-2 means a feature with variance << 1e-2 is divided by ~0.1).
        until: stop updating after this many samples; ``None`` never stops.
        clip: normalized values are clamped to ``[-clip, clip]``. 5.0 keeps a rare
            outlier (a 5-sigma spike, e.g. an impulse disturbance) from saturating the
            first layer while leaving ordinary values untouched.
    """

    def __init__(
        self, dim: int, eps: float = 1e-2, until: int | None = None, clip: float = 5.0
    ) -> None:
        super().__init__()
        if not isinstance(dim, int) or dim < 1:
            raise ConfigError(f"EmpiricalNormalizer.dim must be a positive int, got {dim!r}")
        if not eps > 0.0:
            raise ConfigError(f"EmpiricalNormalizer.eps must be > 0, got {eps!r}")
        if until is not None and until < 1:
            raise ConfigError(f"EmpiricalNormalizer.until must be None or >= 1, got {until!r}")
        if not clip > 0.0:
            raise ConfigError(f"EmpiricalNormalizer.clip must be > 0, got {clip!r}")
        self.dim = dim
        self.eps = float(eps)
        self.until = until
        self.clip = float(clip)
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("mean64", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var64", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.full((dim,), math.sqrt(1.0 + self.eps)))

    def _check(self, x: torch.Tensor) -> None:
        if x.ndim < 1 or x.shape[-1] != self.dim:
            raise InputError(
                f"normalizer input must have last axis {self.dim}, got shape {tuple(x.shape)}"
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalize ``x`` ``[..., dim]`` (any leading shape); returns the same shape."""
        self._check(x)
        # One temporary, normalized and clamped in place (the inputs never need a
        # gradient; the buffers are constants).
        return (x - self.mean).div_(self.std).clamp_(-self.clip, self.clip)

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Merge the samples ``x`` ``[..., dim]`` (leading axes flattened) into the stats."""
        self._check(x)
        if not self.training:
            return
        if self.until is not None and self.count.item() >= self.until:
            return
        x64 = x.detach().reshape(-1, self.dim).to(torch.float64)
        n_b, mean_b, var_b = _batch_moments(x64)
        if n_b == 0:
            return
        n_a = self.count
        n = n_a + n_b
        delta = mean_b - self.mean64
        new_mean = self.mean64 + delta * (n_b / n)
        m2 = self.var64 * n_a + var_b * n_b + delta.square() * (n_a * n_b / n)
        self.mean64.copy_(new_mean)
        self.var64.copy_(m2 / n)
        self.count.copy_(n)
        self.mean.copy_(self.mean64.to(self.mean.dtype))
        self.std.copy_(torch.sqrt(self.var64 + self.eps).to(self.std.dtype))

    def extra_repr(self) -> str:
        return f"dim={self.dim}, eps={self.eps}, until={self.until}, clip={self.clip}"


def _batch_moments(x64: torch.Tensor) -> tuple[float, torch.Tensor, torch.Tensor]:
    """``(count, mean, population variance)`` of the rows of ``x64`` ``[n, dim]``; in a
    data-parallel training run, of every rank's rows (so that every rank's normalizer
    holds the same statistics)."""
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1:
        d = x64.shape[1]
        stats = torch.cat([torch.tensor([float(x64.shape[0])], dtype=torch.float64), x64.sum(0)])
        dist.all_reduce(stats, op=dist.ReduceOp.SUM)
        n = float(stats[0])
        if n == 0:
            return 0, stats[1:], stats[1:]
        mean = stats[1 : d + 1] / n
        sq = ((x64 - mean) ** 2).sum(0)
        dist.all_reduce(sq, op=dist.ReduceOp.SUM)
        return n, mean, sq / n
    n = x64.shape[0]
    if n == 0:
        return 0, x64.sum(0), x64.sum(0)
    return n, x64.mean(dim=0), x64.var(dim=0, unbiased=False)


# ----------------------------------------------------------------------------------
# Config
# ----------------------------------------------------------------------------------


def _check_positive_int(name: str, value: object) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(f"ActorCriticConfig.{name} must be a positive int, got {value!r}")


def _check_sizes(name: str, value: object, allow_empty: bool = True) -> None:
    ok = isinstance(value, tuple) and all(
        isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in value
    )
    if not ok or (not allow_empty and len(value) == 0):
        what = "a tuple" if allow_empty else "a non-empty tuple"
        raise ConfigError(
            f"ActorCriticConfig.{name} must be {what} of positive ints, got {value!r}"
        )


@dataclass(frozen=True, kw_only=True)
class NetworkConfig:
    """Sizes of the low-level networks: a training configuration's ``network`` block
    (:class:`~hybrid_hac.rl.train.LowLevelConfig`), stored in every checkpoint; the one
    place their defaults are declared (keyword-only).

    The actor and critic are half legged_gym's (512, 256, 128): on two CPU cores the
    PPO update is then about as long as the rollout instead of twice as long.
    """

    encoder_hidden: tuple[int, ...] = (256, 128)
    """Hidden layer widths of the encoder E's MLP (over the flattened H x 71 history for
    ``"mlp"``, over the flattened convolution features for ``"conv1d"``)."""
    encoder_type: Literal["mlp", "conv1d"] = "mlp"
    """One of :data:`ENCODER_TYPES`: ``"mlp"`` (the paper's) or ``"conv1d"`` (per-step
    embedding and temporal convolutions, for a long history:
    :class:`TemporalConvEncoder`)."""
    conv_embed: int = 32
    """``"conv1d"``: width of the per-step linear embedding of each observation."""
    conv_channels: tuple[int, ...] = (32, 32, 32)
    """``"conv1d"``: output channels of each temporal convolution."""
    conv_kernels: tuple[int, ...] = (8, 5, 5)
    """``"conv1d"``: kernel sizes [steps] (one per convolution)."""
    conv_strides: tuple[int, ...] = (4, 1, 1)
    """``"conv1d"``: strides [steps] (one per convolution)."""
    latent_dim: int = 16
    """Size of the encoder feature z_t."""
    head_hidden: tuple[int, ...] = (64,)
    """Hidden layer widths of each of the force and velocity heads."""
    decoder_hidden: tuple[int, ...] = (64, 128)
    """Hidden layer widths of the decoder D (l_t -> o_hat_{t+1})."""
    actor_hidden: tuple[int, ...] = (256, 128, 64)
    """Hidden layer widths of the actor pi(o_t, l_t)."""
    critic_hidden: tuple[int, ...] = (256, 128, 64)
    """Hidden layer widths of the asymmetric critic V(o_t^p)."""
    activation: str = "elu"
    """Activation of every hidden layer; one of ``ACTIVATIONS``."""
    init_noise_std: float = 1.0
    """Initial action standard deviation (in action units) of the Gaussian policy."""
    force_scale: float = 20.0
    """[N]; the force head works on force_body / force_scale, so its targets are O(1)."""


@dataclass(frozen=True, kw_only=True)
class ActorCriticConfig(NetworkConfig):
    """Everything :class:`HacActorCritic` is built from (keyword-only): the sizes
    (:class:`NetworkConfig`, their defaults), the dimensions the layouts give, and the
    ablation switches."""

    obs_dim: int
    """Size of one policy observation o_t (paper: [s_t, c_t, a_{t-1}])."""
    critic_obs_dim: int
    """Size of the privileged critic observation o_t^p = [o_t, v_t, d_t, f_t^H, h_t]."""
    history_len: int = 10
    """H, number of policy observations the encoder sees (paper: 10)."""
    num_actions: int = NUM_JOINTS
    """Size of the action (joint position targets, canonical joint order)."""
    use_velocity_head: bool = True
    """Ablation switch: False feeds zeros instead of v_hat into l (and PPO gives w1 = 0)."""
    use_force_head: bool = True
    """Ablation switch: False feeds zeros instead of f_hat into l (and PPO gives w2 = 0)."""

    def __post_init__(self) -> None:
        for name in ("obs_dim", "critic_obs_dim", "history_len", "num_actions", "latent_dim"):
            _check_positive_int(name, getattr(self, name))
        for name in ("encoder_hidden", "head_hidden", "decoder_hidden"):
            _check_sizes(name, getattr(self, name))
        for name in ("actor_hidden", "critic_hidden"):
            _check_sizes(name, getattr(self, name), allow_empty=False)
        if self.encoder_type not in ENCODER_TYPES:
            raise ConfigError(
                f"ActorCriticConfig.encoder_type must be one of {list(ENCODER_TYPES)}, "
                f"got {self.encoder_type!r}"
            )
        if self.encoder_type == "conv1d":
            _check_positive_int("conv_embed", self.conv_embed)
            for name in ("conv_channels", "conv_kernels", "conv_strides"):
                _check_sizes(name, getattr(self, name), allow_empty=False)
            if not len(self.conv_channels) == len(self.conv_kernels) == len(self.conv_strides):
                raise ConfigError(
                    "ActorCriticConfig.conv_channels, conv_kernels and conv_strides must "
                    f"have one entry per convolution, got {self.conv_channels}, "
                    f"{self.conv_kernels}, {self.conv_strides}"
                )
            length = conv_output_length(self.history_len, self.conv_kernels, self.conv_strides)
            if length < 1:
                raise ConfigError(
                    f"ActorCriticConfig.history_len = {self.history_len} is too short for "
                    f"conv_kernels {self.conv_kernels} with strides {self.conv_strides}: "
                    f"the convolutions leave {length} steps (expected >= 1)"
                )
        if self.activation not in ACTIVATIONS:
            raise ConfigError(
                f"ActorCriticConfig.activation must be one of {sorted(ACTIVATIONS)}, "
                f"got {self.activation!r}"
            )
        for name in ("init_noise_std", "force_scale"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
                raise ConfigError(f"ActorCriticConfig.{name} must be a number > 0, got {value!r}")
        for name in ("use_velocity_head", "use_force_head"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(
                    f"ActorCriticConfig.{name} must be True or False, got {getattr(self, name)!r}"
                )

    @property
    def latent_size(self) -> int:
        """Size of l_t = [z (latent_dim), f_hat_scaled (3), v_hat_body (3)]."""
        return self.latent_dim + 6


def _network_fields() -> tuple[str, ...]:
    """The fields of a training configuration's ``network`` block (:class:`NetworkConfig`)."""
    return tuple(f.name for f in fields(NetworkConfig))


def actor_critic_config(
    network: dict,
    ablation: str,
    obs_dim: int,
    critic_obs_dim: int,
    history_len: int,
    num_actions: int,
) -> ActorCriticConfig:
    """The :class:`ActorCriticConfig` of a training configuration's ``network`` block
    (a plain dict, as checkpoints store it; absent sizes take the defaults) and its
    ``ablation`` (a key of :data:`ABLATIONS`): the one mapping from stored
    configuration to network, used by training and by loading alike."""
    if ablation not in ABLATIONS:
        raise ConfigError(f"ablation: expected one of {sorted(ABLATIONS)}, got {ablation!r}")
    sizes_known = _network_fields()
    unknown = sorted(set(network) - set(sizes_known))
    if unknown:
        raise ConfigError(f"network: unknown fields {unknown}; expected some of {sizes_known}")
    use_vel, use_force = ABLATIONS[ablation]
    sizes = {k: tuple(v) if isinstance(v, list) else v for k, v in network.items()}
    return ActorCriticConfig(
        obs_dim=obs_dim,
        critic_obs_dim=critic_obs_dim,
        history_len=history_len,
        num_actions=num_actions,
        use_velocity_head=use_vel,
        use_force_head=use_force,
        **sizes,
    )


# ----------------------------------------------------------------------------------
# Modules
# ----------------------------------------------------------------------------------


def build_mlp(
    in_dim: int,
    hidden: Sequence[int],
    out_dim: int,
    activation: str = "elu",
    output_gain: float = 1.0,
) -> nn.Sequential:
    """``Linear -> act`` per hidden width, then a linear output layer (no activation).

    Weights orthogonal (gain sqrt(2) hidden, ``output_gain`` on the output), biases 0.
    """
    act = ACTIVATIONS[activation]
    layers: list[nn.Module] = []
    dims = [in_dim, *hidden]
    for d_in, d_out in itertools.pairwise(dims):
        linear = nn.Linear(d_in, d_out)
        nn.init.orthogonal_(linear.weight, gain=math.sqrt(2.0))
        nn.init.zeros_(linear.bias)
        layers += [linear, act()]
    out = nn.Linear(dims[-1], out_dim)
    nn.init.orthogonal_(out.weight, gain=output_gain)
    nn.init.zeros_(out.bias)
    layers.append(out)
    return nn.Sequential(*layers)


def conv_output_length(length: int, kernels: Sequence[int], strides: Sequence[int]) -> int:
    """Steps left after unpadded 1-D convolutions: ``L -> (L - k) // s + 1`` each
    (may be < 1: the history is too short)."""
    for k, s in zip(kernels, strides, strict=True):
        length = (length - k) // s + 1
        if length < 1:
            return length
    return length


class TemporalConvEncoder(nn.Module):
    """E over a long history: per-step embedding, 1-D convolutions in time, MLP.

    ``[B, H, O]`` (normalized) ``--Linear(O, E), act-->`` ``[B, H, E]`` ``--transpose-->``
    ``[B, E, H]`` ``--Conv1d(c_i, k_i, s_i), act (each)-->`` ``[B, C, L]``
    ``--flatten-->`` ``[B, C L]`` ``--MLP(hidden)-->`` ``z [B, Z]``, with ``L`` =
    :func:`conv_output_length`. The arrangement of RMA's adaptation module (a 50-step
    history: embed 32, kernels 8 / 5 / 5, strides 4 / 1 / 1). (PA-LOCO's configured
    student is an MLP over the flattened 50-step history: ``docs/baselines.md``.)

    Alignment: an unpadded strided convolution leaves the last ``(n - k) mod s`` of
    its ``n`` inputs out (at 50 steps, kernel 8, stride 4: the NEWEST two
    observations); here each convolution drops that many of the OLDEST instead, so the
    newest step always reaches z. Initialisation as :func:`build_mlp` (orthogonal,
    gain sqrt(2), zero bias).
    """

    def __init__(
        self,
        obs_dim: int,
        history_len: int,
        embed: int,
        channels: Sequence[int],
        kernels: Sequence[int],
        strides: Sequence[int],
        hidden: Sequence[int],
        out_dim: int,
        activation: str = "elu",
    ) -> None:
        super().__init__()
        act = ACTIVATIONS[activation]
        self.embed = nn.Linear(obs_dim, embed)
        self.embed_act = act()
        convs: list[nn.Module] = []
        self.crops: list[int] = []
        c_in, n = embed, history_len
        for c, k, s in zip(channels, kernels, strides, strict=True):
            self.crops.append((n - k) % s)
            n = (n - k) // s + 1
            convs.append(nn.Sequential(nn.Conv1d(c_in, c, kernel_size=k, stride=s), act()))
            c_in = c
        self.convs = nn.ModuleList(convs)
        self.out_length = conv_output_length(history_len, kernels, strides)
        self.mlp = build_mlp(c_in * self.out_length, hidden, out_dim, activation)
        for m in (self.embed, *[c[0] for c in convs]):
            nn.init.orthogonal_(m.weight, gain=math.sqrt(2.0))  # [out, in * k] flattened
            nn.init.zeros_(m.bias)

    def forward(self, history: torch.Tensor) -> torch.Tensor:
        """``history`` [B, H, O] (normalized) -> z [B, out_dim]."""
        x = self.embed_act(self.embed(history)).transpose(1, 2)
        for crop, conv in zip(self.crops, self.convs, strict=True):
            x = conv(x[..., crop:])
        return self.mlp(x.flatten(start_dim=1))


class EstimatorOutput(NamedTuple):
    """Everything the estimator computes from one history batch (``B`` = batch)."""

    z: torch.Tensor
    """[B, latent_dim] encoder feature."""
    force_scaled: torch.Tensor
    """[B, 3] force estimate in the trunk frame, divided by force_scale (zeros if ablated)."""
    velocity_body: torch.Tensor
    """[B, 3] trunk linear velocity estimate in the trunk frame [m/s] (zeros if ablated)."""
    latent: torch.Tensor
    """[B, latent_size] l = [z, force_scaled, velocity_body]."""


class HacActorCritic(nn.Module):
    """Estimator (E, heads, D), actor pi(o_t, l_t) and asymmetric critic of HAC-LOCO.

    See the module docstring for the data flow and sizes. Shapes: ``history``
    ``[B, H, obs_dim]``, ``obs`` ``[B, obs_dim]``, ``critic_obs`` ``[B, critic_obs_dim]``,
    all raw (the module normalizes them).

    Attributes:
        config: the :class:`ActorCriticConfig`.
        obs_normalizer: normalizer of policy observations (history entries, o_t, o_{t+1}).
        critic_obs_normalizer: normalizer of critic observations.
        log_std: ``[num_actions]`` learnable log standard deviation of the policy.
    """

    def __init__(self, config: ActorCriticConfig) -> None:
        super().__init__()
        if not isinstance(config, ActorCriticConfig):
            raise ConfigError(f"HacActorCritic needs an ActorCriticConfig, got {type(config)}")
        self.config = config
        c = config
        self.obs_normalizer = EmpiricalNormalizer(c.obs_dim)
        self.critic_obs_normalizer = EmpiricalNormalizer(c.critic_obs_dim)
        if c.encoder_type == "conv1d":
            self.encoder = TemporalConvEncoder(
                c.obs_dim,
                c.history_len,
                c.conv_embed,
                c.conv_channels,
                c.conv_kernels,
                c.conv_strides,
                c.encoder_hidden,
                c.latent_dim,
                c.activation,
            )
        else:
            self.encoder = build_mlp(
                c.history_len * c.obs_dim, c.encoder_hidden, c.latent_dim, c.activation
            )
        self.force_head = build_mlp(c.latent_dim, c.head_hidden, 3, c.activation)
        self.velocity_head = build_mlp(c.latent_dim, c.head_hidden, 3, c.activation)
        self.decoder = build_mlp(c.latent_size, c.decoder_hidden, c.obs_dim, c.activation)
        self.actor = build_mlp(
            c.obs_dim + c.latent_size, c.actor_hidden, c.num_actions, c.activation, output_gain=0.01
        )
        self.critic = build_mlp(c.critic_obs_dim, c.critic_hidden, 1, c.activation)
        self.log_std = nn.Parameter(torch.full((c.num_actions,), math.log(c.init_noise_std)))

    # -- sizes -----------------------------------------------------------------------

    @property
    def latent_size(self) -> int:
        """Size of l_t: ``latent_dim + 3 (force, scaled) + 3 (velocity, m/s)``."""
        return self.config.latent_size

    @property
    def history_shape(self) -> tuple[int, int]:
        """``(history_len, obs_dim)``, the per-env shape of a history."""
        return (self.config.history_len, self.config.obs_dim)

    # -- input checks ----------------------------------------------------------------

    def _check_history(self, history: torch.Tensor) -> None:
        if history.ndim != 3 or tuple(history.shape[1:]) != self.history_shape:
            raise InputError(
                f"history must have shape [B, {self.history_shape[0]}, {self.history_shape[1]}], "
                f"got {tuple(history.shape)}"
            )

    def _obs_from(self, history: torch.Tensor, obs: torch.Tensor | None) -> torch.Tensor:
        if obs is None:
            return history[:, -1]
        if obs.ndim != 2 or obs.shape[-1] != self.config.obs_dim:
            raise InputError(
                f"obs must have shape [B, {self.config.obs_dim}], got {tuple(obs.shape)}"
            )
        return obs

    # -- estimator -------------------------------------------------------------------

    def estimator_forward(self, history: torch.Tensor) -> EstimatorOutput:
        """Run E and both heads on raw ``history`` [B, H, obs_dim]; see :class:`EstimatorOutput`."""
        self._check_history(history)
        normalized = self.obs_normalizer(history)
        if self.config.encoder_type == "conv1d":
            z = self.encoder(normalized)
        else:
            z = self.encoder(normalized.flatten(start_dim=1))
        if self.config.use_force_head:
            force_scaled = self.force_head(z)
        else:
            force_scaled = torch.zeros(z.shape[0], 3, dtype=z.dtype, device=z.device)
        if self.config.use_velocity_head:
            velocity_body = self.velocity_head(z)
        else:
            velocity_body = torch.zeros(z.shape[0], 3, dtype=z.dtype, device=z.device)
        latent = torch.cat([z, force_scaled, velocity_body], dim=-1)
        return EstimatorOutput(z, force_scaled, velocity_body, latent)

    def estimate(self, history: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(z [B, latent_dim], f_hat_body [B, 3] [N], v_hat_body [B, 3] [m/s])``.

        Both estimates are in the trunk frame; an ablated head returns zeros.
        """
        out = self.estimator_forward(history)
        return out.z, out.force_scaled * self.config.force_scale, out.velocity_body

    def latent(self, history: torch.Tensor) -> torch.Tensor:
        """``l = [z, f_hat_body / force_scale, v_hat_body]`` [B, latent_size]."""
        return self.estimator_forward(history).latent

    def decode(self, latent: torch.Tensor) -> torch.Tensor:
        """Predicted next observation o_hat_{t+1} [B, obs_dim] in NORMALIZED obs space."""
        return self.decoder(latent)

    # -- actor -----------------------------------------------------------------------

    def action_mean(self, obs: torch.Tensor, latent: torch.Tensor) -> torch.Tensor:
        """Mean action [B, num_actions] from raw ``obs`` [B, obs_dim] and ``latent``."""
        return self.actor(torch.cat([self.obs_normalizer(obs), latent], dim=-1))

    @property
    def action_std(self) -> torch.Tensor:
        """[num_actions] policy standard deviation (state independent)."""
        return self.log_std.exp()

    def distribution(self, obs: torch.Tensor, latent: torch.Tensor) -> Normal:
        """Diagonal Gaussian pi(. | o_t, l_t), batch shape [B, num_actions]."""
        mean = self.action_mean(obs, latent)
        return Normal(mean, self.action_std.expand_as(mean))

    def act(
        self, history: torch.Tensor, obs: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Sample actions (uses torch's global RNG); call under ``torch.no_grad()`` in rollouts.

        Args:
            history: [B, H, obs_dim] raw policy observations, oldest first.
            obs: [B, obs_dim] raw o_t; defaults to ``history[:, -1]``.

        Returns:
            ``(actions [B, A], log_prob [B] (summed over actions), mean [B, A],
            std [B, A], latent [B, latent_size])``.
        """
        obs = self._obs_from(history, obs)
        latent = self.latent(history)
        dist = self.distribution(obs, latent)
        actions = dist.sample()
        return actions, dist.log_prob(actions).sum(-1), dist.mean, dist.stddev, latent

    def act_inference(self, history: torch.Tensor, obs: torch.Tensor | None = None) -> torch.Tensor:
        """Deterministic mean action [B, num_actions] (for deployment and export)."""
        obs = self._obs_from(history, obs)
        return self.action_mean(obs, self.latent(history))

    def forward(self, history: torch.Tensor) -> torch.Tensor:
        """Export entry point: ``act_inference(history)`` [B, num_actions]."""
        return self.act_inference(history)

    # -- critic ----------------------------------------------------------------------

    def evaluate(self, critic_obs: torch.Tensor) -> torch.Tensor:
        """Value estimate [B] of raw privileged ``critic_obs`` [B, critic_obs_dim]."""
        if critic_obs.ndim != 2 or critic_obs.shape[-1] != self.config.critic_obs_dim:
            raise InputError(
                f"critic_obs must have shape [B, {self.config.critic_obs_dim}], "
                f"got {tuple(critic_obs.shape)}"
            )
        return self.critic(self.critic_obs_normalizer(critic_obs)).squeeze(-1)

    # -- normalizers -----------------------------------------------------------------

    def update_normalizers(
        self, history_or_obs: torch.Tensor, critic_obs: torch.Tensor | None = None
    ) -> None:
        """Update the running statistics (no-op in eval mode).

        Args:
            history_or_obs: [B, H, obs_dim] history (only its newest entry
                ``[:, -1]`` is used, so each observation is counted once over a
                rollout) or [B, obs_dim] observations.
            critic_obs: [B, critic_obs_dim], or None to leave the critic's stats alone.
        """
        if history_or_obs.ndim == 3:
            self._check_history(history_or_obs)
            history_or_obs = history_or_obs[:, -1]
        self.obs_normalizer.update(history_or_obs)
        if critic_obs is not None:
            self.critic_obs_normalizer.update(critic_obs)
