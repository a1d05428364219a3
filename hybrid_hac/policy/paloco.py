"""The PA-LOCO-style baseline's networks (Xiao et al., IROS 2024), for inference and
training.

PA-LOCO trains in three stages (``docs/baselines.md`` gives the source of every size):

1. **teacher**: three encoders read privileged inputs, the terrain heights (-> 16),
   the "extrinsics" (trunk velocity and the robot's drawn parameters, -> 3) and the
   last 10 external forces (-> 3); their latent ``l_T`` (22) and ``o_t`` feed the actor;
   an MLP critic reads the whole privileged observation. PPO.
2. **student**: an MLP over the flattened 50-step proprioceptive history predicts the
   teacher's latent (``l_S``); the teacher's actor is copied into a student actor and
   both are fitted on the student's own rollouts to ``MSE(a_T, a_S) + MSE(l_T, l_S)``.
3. **residual**: a small actor on ``[o_t, l_S]`` adds ``residual_scale / action_scale``
   times its output to the student's action; the student is frozen and the residual
   and the critic are trained by PPO.

Every input is normalized by an :class:`~hybrid_hac.policy.networks.EmpiricalNormalizer`
(their statistics are fixed after stage one, so that the student and the residual
read what the teacher read). Shapes: ``B`` batch, ``H`` history,
``O`` = 71 (:func:`~hybrid_hac.policy.layouts.policy_layout`), ``C`` the critic
observation (:func:`~hybrid_hac.policy.layouts.critic_layout`), ``A`` = 12.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
from torch import nn

from hybrid_hac.errors import CheckpointError, ConfigError, InputError
from hybrid_hac.policy.layouts import ObsLayout
from hybrid_hac.policy.networks import EmpiricalNormalizer, build_mlp

__all__ = ["PALOCO_STAGES", "PaLocoConfig", "PaLocoNetworks", "load_paloco"]

PALOCO_STAGES: tuple[str, ...] = ("teacher", "student", "residual")
"""The training stages, in order."""

EXTRINSIC_PARTS: tuple[str, ...] = ("base_lin_vel", "env_params", "actuator_params")
"""Critic parts the extrinsic encoder reads (those the layout has)."""


@dataclass(frozen=True)
class PaLocoConfig:
    """Sizes of the PA-LOCO networks (defaults: the source's, ``docs/baselines.md``).

    Attributes:
        critic_signature: the privileged observation's layout
            (:meth:`~hybrid_hac.policy.layouts.ObsLayout.signature`); the encoders'
            inputs are its parts ``height_scan``, :data:`EXTRINSIC_PARTS` and the newest
            ``force_steps`` entries of ``force_history``. Empty in a training config
            (the trainer sets it from the environment); networks need it.
        obs_dim: O.
        history_len: H of the student's history.
        num_actions: A.
        force_steps: external-force entries the force encoder reads.
        terrain_hidden, terrain_latent: the terrain encoder.
        extrinsic_hidden, extrinsic_latent: the extrinsic encoder.
        force_hidden, force_latent: the force encoder.
        actor_hidden: the teacher's (and student's) actor.
        critic_hidden: the critic.
        student_hidden: the student encoder (an MLP over the ``H * O`` history).
        residual_hidden: the residual actor.
        residual_output_gain: gain of its output layer's orthogonal init (small, so
            that stage three starts at the student's behaviour).
        residual_scale: ratio of the residual's action scale to the base action's
            (the source: 0.1 / 0.25).
        init_noise_std: initial action std of the teacher and of the residual.
    """

    critic_signature: str
    obs_dim: int = 71
    history_len: int = 50
    num_actions: int = 12
    force_steps: int = 10
    terrain_hidden: tuple[int, ...] = (256, 128)
    terrain_latent: int = 16
    extrinsic_hidden: tuple[int, ...] = (64, 32)
    extrinsic_latent: int = 3
    force_hidden: tuple[int, ...] = (64, 32)
    force_latent: int = 3
    actor_hidden: tuple[int, ...] = (512, 256, 128)
    critic_hidden: tuple[int, ...] = (512, 256, 128)
    student_hidden: tuple[int, ...] = (1024, 512, 256)
    residual_hidden: tuple[int, ...] = (256, 128, 64)
    residual_output_gain: float = 0.01
    residual_scale: float = 0.4
    init_noise_std: float = 1.0

    def __post_init__(self) -> None:
        for name in ("obs_dim", "history_len", "num_actions", "force_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"paloco.{name}: expected a positive int, got {v!r}")
        if not self.critic_signature:
            return  # a training config's sizes: the layout is set from its env
        layout = self.critic_layout
        sizes = dict(layout.parts)
        if "height_scan" not in sizes or "force_history" not in sizes:
            raise ConfigError(
                f"paloco.critic_signature: needs parts height_scan and force_history, "
                f"got {layout.names}"
            )
        if sizes["force_history"] < 3 * self.force_steps:
            raise ConfigError(
                f"paloco.force_steps: expected <= {sizes['force_history'] // 3} (the "
                f"critic's force history), got {self.force_steps}"
            )

    @property
    def critic_layout(self) -> ObsLayout:
        """The privileged observation's layout."""
        return ObsLayout.from_signature(self.critic_signature)

    @property
    def latent_dim(self) -> int:
        """Size of ``l_T`` and ``l_S`` (22 by default)."""
        return self.terrain_latent + self.extrinsic_latent + self.force_latent


def _index(layout: ObsLayout, parts: tuple[str, ...]) -> torch.Tensor:
    idx: list[int] = []
    for part in parts:
        if part in layout.names:
            s = layout.slice(part)
            idx.extend(range(s.start, s.stop))
    return torch.tensor(idx, dtype=torch.long)


class PaLocoNetworks(nn.Module):
    """All of PA-LOCO's networks; each stage trains some of them.

    Buffers ``terrain_index``, ``extrinsic_index``, ``force_index`` pick the encoders'
    inputs from the (normalized) critic observation. Which stages have been trained is
    the checkpoint's ``paloco_stage``, not the module's.
    """

    def __init__(self, config: PaLocoConfig) -> None:
        super().__init__()
        if not config.critic_signature:
            raise ConfigError("PaLocoNetworks: PaLocoConfig.critic_signature is empty")
        self.config = c = config
        layout = c.critic_layout
        fh = layout.slice("force_history")
        self.register_buffer("terrain_index", _index(layout, ("height_scan",)), persistent=False)
        self.register_buffer("extrinsic_index", _index(layout, EXTRINSIC_PARTS), persistent=False)
        self.register_buffer(
            "force_index",
            torch.arange(fh.stop - 3 * c.force_steps, fh.stop, dtype=torch.long),
            persistent=False,
        )
        self.obs_normalizer = EmpiricalNormalizer(c.obs_dim)
        self.critic_obs_normalizer = EmpiricalNormalizer(layout.size)
        self.terrain_encoder = build_mlp(
            len(self.terrain_index), c.terrain_hidden, c.terrain_latent
        )
        self.extrinsic_encoder = build_mlp(
            len(self.extrinsic_index), c.extrinsic_hidden, c.extrinsic_latent
        )
        self.force_encoder = build_mlp(3 * c.force_steps, c.force_hidden, c.force_latent)
        self.actor = build_mlp(
            c.obs_dim + c.latent_dim, c.actor_hidden, c.num_actions, output_gain=0.01
        )
        self.std = nn.Parameter(torch.full((c.num_actions,), float(c.init_noise_std)))
        self.critic = build_mlp(layout.size, c.critic_hidden, 1)
        self.student_encoder = build_mlp(c.history_len * c.obs_dim, c.student_hidden, c.latent_dim)
        self.student_actor = build_mlp(
            c.obs_dim + c.latent_dim, c.actor_hidden, c.num_actions, output_gain=0.01
        )
        self.residual = build_mlp(
            c.obs_dim + c.latent_dim,
            c.residual_hidden,
            c.num_actions,
            output_gain=c.residual_output_gain,
        )
        self.residual_std = nn.Parameter(torch.full((c.num_actions,), float(c.init_noise_std)))

    # --------------------------------------------------------------- inputs
    def _check(self, name: str, x: torch.Tensor, shape: tuple[int, ...]) -> None:
        if tuple(x.shape[1:]) != shape:
            raise InputError(f"PA-LOCO {name}: expected shape [B, {shape}], got {tuple(x.shape)}")

    def teacher_latent(self, critic_obs: torch.Tensor) -> torch.Tensor:
        """``l_T`` [B, 22] from the raw privileged observation [B, C]."""
        self._check("critic_obs", critic_obs, (self.config.critic_layout.size,))
        x = self.critic_obs_normalizer(critic_obs)
        return torch.cat(
            [
                self.terrain_encoder(x[:, self.terrain_index]),
                self.extrinsic_encoder(x[:, self.extrinsic_index]),
                self.force_encoder(x[:, self.force_index]),
            ],
            dim=-1,
        )

    def student_latent(self, history: torch.Tensor) -> torch.Tensor:
        """``l_S`` [B, 22] from the raw history [B, H, O]."""
        c = self.config
        self._check("history", history, (c.history_len, c.obs_dim))
        return self.student_encoder(self.obs_normalizer(history).flatten(start_dim=1))

    def _input(self, obs: torch.Tensor, latent: torch.Tensor) -> torch.Tensor:
        return torch.cat([self.obs_normalizer(obs), latent], dim=-1)

    # --------------------------------------------------------------- heads
    def teacher_mean(self, obs: torch.Tensor, latent: torch.Tensor) -> torch.Tensor:
        """The teacher actor's mean [B, A] from raw ``o_t`` [B, O] and ``l_T``."""
        return self.actor(self._input(obs, latent))

    def student_mean(self, obs: torch.Tensor, latent: torch.Tensor) -> torch.Tensor:
        """The student actor's mean [B, A] from raw ``o_t`` and ``l_S``."""
        return self.student_actor(self._input(obs, latent))

    def residual_mean(self, obs: torch.Tensor, latent: torch.Tensor) -> torch.Tensor:
        """The residual actor's mean [B, A] (in its own units: the env gets
        ``residual_scale`` times it) from raw ``o_t`` and ``l_S``."""
        return self.residual(self._input(obs, latent))

    def evaluate(self, critic_obs: torch.Tensor) -> torch.Tensor:
        """V [B] of the raw privileged observation."""
        return self.critic(self.critic_obs_normalizer(critic_obs)).squeeze(-1)

    @torch.no_grad()
    def update_normalizers(
        self, obs: torch.Tensor | None = None, critic_obs: torch.Tensor | None = None
    ) -> None:
        """Merge a batch into the statistics (in train mode; ``None`` skips one)."""
        if obs is not None:
            self.obs_normalizer.update(obs)
        if critic_obs is not None:
            self.critic_obs_normalizer.update(critic_obs)

    def copy_actor_to_student(self) -> None:
        """Start the student's actor as the teacher's (stage two's initialisation)."""
        self.student_actor.load_state_dict(self.actor.state_dict())

    @torch.no_grad()
    def act_inference(
        self,
        history: torch.Tensor,
        use_residual: bool = True,
        critic_obs: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """The deterministic action [B, A].

        Args:
            history: [B, H, O] raw history (``o_t = history[:, -1]``).
            use_residual: add the residual actor (``pa-loco``); ``False`` is the
                student alone.
            critic_obs: given, the teacher acts instead (it reads privileged inputs:
                simulation only).
        """
        obs = history[:, -1]
        if critic_obs is not None:
            return self.teacher_mean(obs, self.teacher_latent(critic_obs))
        latent = self.student_latent(history)
        action = self.student_mean(obs, latent)
        if use_residual:
            action = action + self.config.residual_scale * self.residual_mean(obs, latent)
        return action


def load_paloco(
    path, stage: Literal["teacher", "student", "residual"] | None = None
) -> tuple[PaLocoNetworks, dict]:
    """Load a PA-LOCO checkpoint (eval mode) and its metadata.

    Args:
        stage: when given, the checkpoint must have completed at least this stage
            (a student-stage checkpoint has no trained residual).

    Raises:
        CheckpointError: not a PA-LOCO checkpoint, or an earlier stage than ``stage``.
    """
    from hybrid_hac.config import from_dict
    from hybrid_hac.policy.checkpoint import load_checkpoint

    ckpt = load_checkpoint(path, "paloco")
    cfg = from_dict(PaLocoConfig, ckpt["network"])
    net = PaLocoNetworks(cfg)
    net.load_state_dict(ckpt["model"])
    have = str(ckpt.get("paloco_stage", ""))
    if have not in PALOCO_STAGES:
        raise CheckpointError(f"{path}: unknown PA-LOCO stage {have!r}")
    if stage is not None and PALOCO_STAGES.index(have) < PALOCO_STAGES.index(stage):
        raise CheckpointError(
            f"{path} is a PA-LOCO {have}-stage checkpoint; {stage!r} needs the {stage} "
            f"stage trained (hybrid-hac train paloco --stage {stage})"
        )
    return net.eval(), {k: v for k, v in ckpt.items() if k != "model"}
