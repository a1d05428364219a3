"""Training of the PA-LOCO-style baseline: teacher (PPO), student (distillation),
residual (PPO), each a resumable run of its own (:mod:`hybrid_hac.policy.paloco`).

::

    hybrid-hac train paloco --stage teacher --out runs/paloco_teacher
    hybrid-hac train paloco --stage student --init-from runs/paloco_teacher/checkpoint.pt \\
        --out runs/paloco_student
    hybrid-hac train paloco --stage residual --init-from runs/paloco_student/checkpoint.pt \\
        --out runs/paloco_residual

The budget ``budget`` (environment samples, robots x policy steps) is that of the whole
controller: the stages share it ``split`` (2 : 1 : 2, the source's ratio of its stage
lengths; :func:`stage_samples`), so the three runs together step the environment
``budget`` times; gradient steps cost no samples. A stage begins from the previous
stage's checkpoint (``--init-from``: its weights, the normalizers' statistics and the
curricula) and records the earlier stages' samples (``lineage``), so that the model
card states the total.

Stage two follows the source's DAgger-style loop: the student acts with its mean
action, the teacher is evaluated on the same states, and one Adam step on
``w_action * MSE(a_T, a_S) + w_latent * MSE(l_T, l_S)`` is taken per environment step
(24 per iteration), at a learning rate decaying from ``distill_lr`` by
``distill_lr_decay`` per ``1 / distill_decay_steps`` of the stage, so that the stage
ends at ``distill_lr_decay ** distill_decay_steps`` of it whatever its length (the
source: 0.995 every 10 of its 6000 iterations). Both normalizers' statistics are
frozen from stage two on, so that the student and the residual read what the teacher
read and the teacher's latent, the student's target, does not drift.

PPO settings are the HAC low level's (3 epochs, 4 mini-batches, the KL-adaptive rate;
:class:`~hybrid_hac.rl.ppo.PPOConfig`), so that both are trained at the same update
cost per sample; the source's 5 epochs and 6 mini-batches are recorded in
``docs/baselines.md``.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from torch.distributions import Normal

from hybrid_hac.config import from_dict, override, replace, to_dict
from hybrid_hac.errors import CheckpointError, ConfigError
from hybrid_hac.policy.checkpoint import (
    check_layout,
    code_version,
    from_storable,
    load_checkpoint,
    to_storable,
)
from hybrid_hac.policy.paloco import PALOCO_STAGES, PaLocoConfig, PaLocoNetworks
from hybrid_hac.rl.driver import drive, episode_metrics
from hybrid_hac.rl.ppo import (
    PPOConfig,
    PPOSteps,
    RolloutStorage,
    gaussian_kl,
    resolve_precision,
    surrogate_loss,
    value_loss,
)
from hybrid_hac.sim.config import EnvConfig
from hybrid_hac.sim.env import LocomotionEnv

__all__ = ["PaLocoPPO", "PaLocoTrainConfig", "stage_samples", "train_paloco"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PaLocoTrainConfig:
    """One PA-LOCO stage's configuration.

    Attributes:
        env: the environment (the HAC low level's, with the student's 50-step history;
            the critic's force history stays the HAC low level's 10 entries).
        network: network sizes (its ``critic_signature`` and ``history_len`` are set
            from ``env`` when the networks are built).
        ppo: PPO settings of the teacher and residual stages.
        stage: ``"teacher"``, ``"student"`` or ``"residual"``.
        budget: environment samples of all three stages together.
        split: the stages' shares of ``budget``.
        distill_lr, distill_lr_decay, distill_decay_steps: the student's rate (above).
        w_action, w_latent: the distillation loss's weights.
        num_steps_per_env: rollout length per iteration.
        seed: seed of the environment, torch and the mini-batches (each stage adds its
            index times 1000, so that its robots are not the previous stage's).
        checkpoint_interval_s: [s] wall time between checkpoints.
        torch_threads: torch intra-op threads.
        max_wall_time_s: stop (with a checkpoint) after this long; ``None`` = no limit.
    """

    env: EnvConfig = field(
        default_factory=lambda: EnvConfig(history_length=50, force_history_length=10)
    )
    network: PaLocoConfig = field(default_factory=lambda: PaLocoConfig(critic_signature=""))
    ppo: PPOConfig = field(default_factory=lambda: PPOConfig(num_learning_epochs=3))
    stage: Literal["teacher", "student", "residual"] = "teacher"
    budget: int = 60_000_000
    split: tuple[int, int, int] = (2, 1, 2)
    distill_lr: float = 1e-4
    distill_lr_decay: float = 0.995
    distill_decay_steps: int = 600
    w_action: float = 1.0
    w_latent: float = 1.0
    num_steps_per_env: int = 24
    seed: int = 1
    checkpoint_interval_s: float = 180.0
    torch_threads: int = 2
    max_wall_time_s: float | None = None

    def __post_init__(self) -> None:
        if self.stage not in PALOCO_STAGES:
            raise ConfigError(f"paloco.stage: expected one of {PALOCO_STAGES}, got {self.stage!r}")
        if len(self.split) != 3 or min(self.split) <= 0:
            raise ConfigError(f"paloco.split: expected 3 positive shares, got {self.split!r}")
        if self.budget < 1:
            raise ConfigError(f"paloco.budget: expected >= 1 sample, got {self.budget}")

    @property
    def total_samples(self) -> int:
        """This stage's samples (:func:`stage_samples`)."""
        return stage_samples(self.budget, self.split)[self.stage]


def stage_samples(budget: int, split: tuple[int, int, int] = (2, 1, 2)) -> dict[str, int]:
    """Each stage's share of ``budget`` (the residual takes the rounding: they sum to it)."""
    total = sum(split)
    teacher = round(budget * split[0] / total)
    student = round(budget * split[1] / total)
    return {"teacher": teacher, "student": student, "residual": budget - teacher - student}


def _torch(x: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))


class PaLocoPPO(PPOSteps):
    """PPO over the teacher (stage one) or the residual (stage three).

    The rollout storage's ``history`` holds the stage's actor input, one step: ``o_t``
    [B, 1, O] for the teacher, ``[o_t, l_S]`` [B, 1, O + 22] for the residual (the
    student is frozen, so its latent is computed once, at collection).
    """

    _KEYS = ("surrogate", "value", "entropy", "kl", "total")

    def __init__(self, net: PaLocoNetworks, config: PPOConfig, stage: str) -> None:
        if stage not in ("teacher", "residual"):
            raise ConfigError(f"PaLocoPPO: stage must be teacher or residual, got {stage!r}")
        self.net = net
        self.stage = stage
        self.config = config
        self.learning_rate = float(config.learning_rate)
        if stage == "teacher":
            modules = [net.terrain_encoder, net.extrinsic_encoder, net.force_encoder, net.actor]
            extra = [net.std]
        else:
            modules = [net.residual]
            extra = [net.residual_std]
        self.parameters = [p for m in (*modules, net.critic) for p in m.parameters()] + extra
        self.optimizer = torch.optim.Adam(self.parameters, lr=self.learning_rate)
        # as the HAC low level's update: bfloat16 networks where the CPU has AMX or AVX512-BF16
        self.precision = resolve_precision(config.update_precision, "cpu")

    def std(self) -> torch.Tensor:
        """The stage's action std [A] (floored at 0.01)."""
        s = self.net.std if self.stage == "teacher" else self.net.residual_std
        return s.clamp(min=0.01)

    def mean(self, actor_input: torch.Tensor, critic_obs: torch.Tensor) -> torch.Tensor:
        """The stage's action mean [B, A] from its stored actor input [B, 1, *]."""
        x = actor_input[:, -1]
        O = self.net.config.obs_dim
        if self.stage == "teacher":
            return self.net.teacher_mean(x, self.net.teacher_latent(critic_obs))
        return self.net.residual_mean(x[:, :O], x[:, O:])

    def minibatch_losses(self, mb) -> dict[str, torch.Tensor]:
        """Surrogate, value, entropy, KL (no gradient) and their PPO total."""
        cfg = self.config
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.precision == "bf16"):
            mean = self.mean(mb.history, mb.critic_obs)
            values = self.net.evaluate(mb.critic_obs)
        mean, values = mean.float(), values.float()
        dist = Normal(mean, self.std().expand_as(mean))
        log_probs = dist.log_prob(mb.actions).sum(-1)
        entropy = dist.entropy().sum(-1).mean()
        with torch.no_grad():
            kl = gaussian_kl(mb.old_mean, mb.old_std, dist.mean, dist.stddev).mean()
        surrogate = surrogate_loss(log_probs, mb.old_log_probs, mb.advantages, cfg.clip_param)
        v_loss = value_loss(
            values, mb.old_values, mb.returns, cfg.clip_param, cfg.use_clipped_value_loss
        )
        total = surrogate + cfg.value_loss_coef * v_loss - cfg.entropy_coef * entropy
        return {
            "surrogate": surrogate,
            "value": v_loss,
            "entropy": entropy,
            "kl": kl,
            "total": total,
        }

    def update(self, storage: RolloutStorage) -> dict[str, float]:
        """The epochs of mini-batch steps over a full storage with returns computed."""
        cfg = self.config
        return self.optimize(
            storage.mini_batch_generator(cfg.num_mini_batches, cfg.num_learning_epochs),
            self.minibatch_losses,
            self._KEYS,
        )

    def state_dict(self) -> dict:
        return {"optimizer": self.optimizer.state_dict(), "learning_rate": self.learning_rate}

    def load_state_dict(self, state: dict) -> None:
        self.optimizer.load_state_dict(state["optimizer"])
        self._set_learning_rate(float(state["learning_rate"]))


class _Run:
    """The state of one PA-LOCO stage run (everything its checkpoint holds)."""

    def __init__(self, cfg: PaLocoTrainConfig) -> None:
        self.cfg = cfg
        k = PALOCO_STAGES.index(cfg.stage)
        seed = cfg.seed + 1000 * k
        torch.manual_seed(seed)
        self.env = LocomotionEnv(cfg.env, seed=seed)
        net_cfg = replace(
            cfg.network,
            critic_signature=self.env.critic_obs_layout.signature(),
            obs_dim=self.env.obs_dim,
            history_len=self.env.history_length,
            num_actions=self.env.num_actions,
        )
        self.net = PaLocoNetworks(net_cfg)
        self.net.train()
        T, N = cfg.num_steps_per_env, self.env.num_envs
        O, C, A = self.env.obs_dim, self.env.critic_obs_dim, self.env.num_actions
        self.ppo: PaLocoPPO | None = None
        self.storage: RolloutStorage | None = None
        self.distill_opt: torch.optim.Adam | None = None
        if cfg.stage == "student":
            params = [*self.net.student_encoder.parameters(), *self.net.student_actor.parameters()]
            self.distill_opt = torch.optim.Adam(params, lr=cfg.distill_lr)
        else:
            self.ppo = PaLocoPPO(self.net, cfg.ppo, cfg.stage)
            width = O if cfg.stage == "teacher" else O + net_cfg.latent_dim
            self.storage = RolloutStorage(T, N, (1, width), C, A, seed=seed)
        if cfg.stage != "teacher":
            # the student and the residual read the teacher's input statistics, and
            # the teacher's latent (the student's target) must not drift
            self.net.obs_normalizer.eval()
            self.net.critic_obs_normalizer.eval()
        self.iteration = 0
        self.samples = 0
        self.wall_time = 0.0
        self.lineage: list[dict] = []
        self.obs = self.env.reset()
        self.last_metrics: dict[str, float] = {}

    def close(self) -> None:
        self.env.close()

    # ----------------------------------------------------------------- state
    def checkpoint(self) -> dict:
        opt = (
            self.ppo.state_dict()
            if self.ppo is not None
            else {"optimizer": self.distill_opt.state_dict()}
        )
        return {
            "stage": "paloco",
            "paloco_stage": self.cfg.stage,
            "config": to_dict(self.cfg),
            "network": to_dict(self.net.config),
            "layouts": {
                "policy": self.env.obs_layout.signature(),
                "critic": self.env.critic_obs_layout.signature(),
            },
            "model": self.net.state_dict(),
            "optim": opt,
            "storage": self.storage.state_dict() if self.storage is not None else {},
            "env": to_storable(self.env.state_dict()),
            "obs": to_storable(self.obs),
            "torch_rng": torch.get_rng_state(),
            "iteration": self.iteration,
            "samples": self.samples,
            "wall_time_s": self.wall_time,
            "lineage": list(self.lineage),
            "code_version": code_version(),
            "metrics": dict(self.last_metrics),
        }

    def restore(self, ckpt: dict, path: str) -> None:
        check_layout(ckpt, "policy", self.env.obs_layout.signature(), path)
        check_layout(ckpt, "critic", self.env.critic_obs_layout.signature(), path)
        self.net.load_state_dict(ckpt["model"])
        if self.ppo is not None:
            self.ppo.load_state_dict(ckpt["optim"])
            self.storage.load_state_dict(ckpt["storage"])
        else:
            self.distill_opt.load_state_dict(ckpt["optim"]["optimizer"])
        self.env.load_state_dict(from_storable(ckpt["env"]))
        self.obs = from_storable(ckpt["obs"])
        self.env.history = self.obs["history"].copy()
        self.obs["history"] = self.env.history
        torch.set_rng_state(ckpt["torch_rng"])
        self.iteration = int(ckpt["iteration"])
        self.samples = int(ckpt["samples"])
        self.wall_time = float(ckpt["wall_time_s"])
        self.lineage = list(ckpt.get("lineage", []))
        self.last_metrics = dict(ckpt.get("metrics", {}))

    def begin_from(self, ckpt: dict, path: str) -> None:
        """Start this stage from the previous stage's checkpoint: its weights and
        normalizer statistics, its curricula (the robots re-drawn on them)."""
        want = PALOCO_STAGES[PALOCO_STAGES.index(self.cfg.stage) - 1]
        have = ckpt.get("paloco_stage")
        if have != want:
            raise CheckpointError(
                f"{path}: the {self.cfg.stage} stage begins from a {want}-stage "
                f"checkpoint, got {have!r}"
            )
        check_layout(ckpt, "policy", self.env.obs_layout.signature(), path)
        check_layout(ckpt, "critic", self.env.critic_obs_layout.signature(), path)
        self.net.load_state_dict(ckpt["model"])
        if self.cfg.stage == "student":
            self.net.copy_actor_to_student()
        env_state = from_storable(ckpt["env"])
        self.env.vel_curriculum.load_state_dict(env_state["velocity_curriculum"])
        self.env.terrain_curriculum.load_state_dict(env_state["terrain_curriculum"])
        self.env.disturbances.level = float(env_state["disturbances"]["level"])
        self.obs = self.env.reset()
        self.lineage = [
            *ckpt.get("lineage", []),
            {
                "stage": have,
                "samples": int(ckpt["samples"]),
                "wall_time_s": float(ckpt["wall_time_s"]),
                "path": str(path),
                "code_version": str(ckpt.get("code_version", "")),
            },
        ]

    # ------------------------------------------------------------- iteration
    def iterate(self) -> dict[str, float]:
        t0 = time.perf_counter()
        if self.cfg.stage == "student":
            metrics = self._distill()
        else:
            metrics = self._ppo_iteration()
        dt = time.perf_counter() - t0
        n = self.cfg.num_steps_per_env * self.env.num_envs
        self.iteration += 1
        self.samples += n
        self.wall_time += dt
        metrics["perf/samples_per_s"] = n / dt
        self.last_metrics = metrics
        return metrics

    def _step_env(self, actions: torch.Tensor, metrics_acc: dict) -> tuple:
        t0 = time.perf_counter()
        obs, rew, done, info = self.env.step(actions.numpy())
        metrics_acc["env_s"] = metrics_acc.get("env_s", 0.0) + time.perf_counter() - t0
        if info["episode"]:
            metrics_acc.setdefault("episodes", []).append(info["episode"])
        metrics_acc["reward"] = metrics_acc.get("reward", 0.0) + float(rew.mean())
        return obs, rew, done, info

    def _episode_metrics(self, acc: dict) -> dict[str, float]:
        out = {
            "train/mean_reward_per_s": acc.get("reward", 0.0)
            / (self.cfg.num_steps_per_env * self.env.dt),
            "perf/env_s": acc.get("env_s", 0.0),
        }
        out.update(episode_metrics(acc.get("episodes", [])))
        return out

    def _ppo_iteration(self) -> dict[str, float]:
        net, st, ppo = self.net, self.storage, self.ppo
        acc: dict = {}
        teacher = self.cfg.stage == "teacher"
        for _ in range(self.cfg.num_steps_per_env):
            o = _torch(self.obs["policy"])
            critic = _torch(self.obs["critic"])
            with torch.no_grad():
                if teacher:
                    actor_input = o
                    base = torch.zeros(())
                else:
                    latent = net.student_latent(_torch(self.obs["history"]))
                    base = net.student_mean(o, latent)
                    actor_input = torch.cat([o, latent], dim=-1)
                mean = ppo.mean(actor_input[:, None], critic)
                std = ppo.std().expand_as(mean)
                dist = Normal(mean, std)
                actions = dist.sample()
                logp = dist.log_prob(actions).sum(-1)
                values = net.evaluate(critic)
            env_actions = actions if teacher else base + net.config.residual_scale * actions
            obs, rew, done, info = self._step_env(env_actions, acc)
            st.add(
                history=actor_input[:, None],
                critic_obs=critic,
                actions=actions,
                log_probs=logp,
                values=values,
                action_mean=mean,
                action_std=std,
                rewards=_torch(rew),
                dones=torch.from_numpy(done),
                time_outs=torch.from_numpy(info["time_outs"]),
                base_lin_vel_body=_torch(self.obs["base_lin_vel_body"]),
                force_body=_torch(self.obs["force_body"]),
                next_obs=torch.zeros(o.shape[0], actor_input.shape[1]),
            )
            if teacher:
                net.update_normalizers(o, critic)
            self.obs = obs
        with torch.no_grad():
            last = net.evaluate(_torch(self.obs["critic"]))
        st.compute_returns(last, ppo.config.gamma, ppo.config.lam, ppo.config.normalize_advantages)
        t_update = time.perf_counter()
        losses = ppo.update(st)
        st.clear()
        metrics = {f"loss/{k}": float(v) for k, v in losses.items()}
        metrics["perf/update_s"] = time.perf_counter() - t_update
        metrics["train/action_std"] = float(ppo.std().detach().mean())
        metrics.update(self._episode_metrics(acc))
        return metrics

    def distill_learning_rate(self) -> float:
        """The student's rate at this point of its stage."""
        cfg = self.cfg
        frac = min(self.samples / max(cfg.total_samples, 1), 1.0)
        return cfg.distill_lr * cfg.distill_lr_decay ** (cfg.distill_decay_steps * frac)

    def distill_step(
        self, history: torch.Tensor, critic: torch.Tensor
    ) -> tuple[torch.Tensor, dict[str, float]]:
        """One Adam step of the student on one batch; returns its action [B, A] (no
        gradient) and the two losses."""
        net, cfg = self.net, self.cfg
        o = history[:, -1]
        with torch.no_grad():
            l_t = net.teacher_latent(critic)
            a_t = net.teacher_mean(o, l_t)
        l_s = net.student_latent(history)
        a_s = net.student_mean(o, l_s)
        action_loss = torch.mean((a_s - a_t) ** 2)
        latent_loss = torch.mean((l_s - l_t) ** 2)
        loss = cfg.w_action * action_loss + cfg.w_latent * latent_loss
        for g in self.distill_opt.param_groups:
            g["lr"] = self.distill_learning_rate()
        self.distill_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.distill_opt.step()
        return a_s.detach(), {
            "action": float(action_loss.detach()),
            "latent": float(latent_loss.detach()),
        }

    def _distill(self) -> dict[str, float]:
        acc: dict = {}
        sums = {"action": 0.0, "latent": 0.0}
        T = self.cfg.num_steps_per_env
        for _ in range(T):
            critic = _torch(self.obs["critic"])
            action, losses = self.distill_step(_torch(self.obs["history"]), critic)
            for k, v in losses.items():
                sums[k] += v / T
            self.obs, *_ = self._step_env(action, acc)
        metrics = {
            "loss/distill_action": sums["action"],
            "loss/distill_latent": sums["latent"],
            "loss/lr": self.distill_learning_rate(),
        }
        metrics.update(self._episode_metrics(acc))
        return metrics


def train_paloco(
    cfg: PaLocoTrainConfig,
    out_dir: str | Path,
    resume: str | Path | None = None,
    init_from: str | Path | None = None,
    progress: bool = True,
    overrides: dict | None = None,
    expect_stage: str | None = None,
) -> Path:
    """Train (or continue) one PA-LOCO stage; returns its checkpoint path.

    Args:
        cfg: the stage's configuration (resuming: the checkpoint's, but for ``budget``
            and ``max_wall_time_s``, which extend or cap the run; ``overrides`` apply on
            top).
        out_dir: folder for ``checkpoint.pt`` and TensorBoard files.
        resume: this stage's checkpoint to continue.
        init_from: the previous stage's checkpoint (required for the student and the
            residual stages unless resuming).
        overrides: dotted config fields to set.
        expect_stage: when given, the stage asked for: a resumed checkpoint of another
            stage is an error (``--stage`` with ``--resume``).

    Raises:
        ConfigError: a student or residual stage without ``init_from`` or ``resume``;
            a teacher stage with ``init_from``; ``expect_stage`` not the resumed one.
        CheckpointError: a checkpoint of the wrong stage or layout.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ckpt = None
    if resume is not None:
        ckpt = load_checkpoint(resume, "paloco")
        if expect_stage is not None and ckpt.get("paloco_stage") != expect_stage:
            raise ConfigError(
                f"--resume {resume} is a {ckpt.get('paloco_stage')}-stage checkpoint, "
                f"--stage asks for {expect_stage}"
            )
        cfg = replace(
            from_dict(PaLocoTrainConfig, ckpt["config"]),
            budget=cfg.budget,
            max_wall_time_s=cfg.max_wall_time_s,
        )
    if overrides:
        cfg = override(cfg, overrides)
        log.info("config overrides: %s", overrides)
    if ckpt is None and init_from is not None and cfg.stage == "teacher":
        raise ConfigError("paloco --stage teacher: the first stage takes no --init-from")
    if ckpt is None and init_from is None and cfg.stage != "teacher":
        raise ConfigError(
            f"paloco --stage {cfg.stage}: give --init-from, the previous stage's checkpoint"
        )
    torch.set_num_threads(cfg.torch_threads)
    run = _Run(cfg)
    if ckpt is not None:
        run.restore(ckpt, str(resume))
        log.info("resumed %s at iteration %d, %d samples", resume, run.iteration, run.samples)
    elif init_from is not None:
        run.begin_from(load_checkpoint(init_from, "paloco"), str(init_from))
        log.info("%s stage begins from %s", cfg.stage, init_from)
    postfix = (
        {"lat": "loss/distill_latent", "act": "loss/distill_action"}
        if cfg.stage == "student"
        else {"terrain": "episode/terrain_level"}
    )
    log_state = ckpt.get("metric_log") if ckpt is not None else None
    return drive(
        run, cfg, out_dir, progress=progress, postfix=postfix, metric_log=log_state,
        resumed=ckpt is not None,
    )  # fmt: skip
