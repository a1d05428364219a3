"""Stage one training: the HAC-LOCO low-level policy with PPO + the supervised loss.

``train_low(config, out_dir, resume=...)`` runs rollouts of ``num_steps_per_env``
policy steps on the :class:`~hybrid_hac.sim.LocomotionEnv`, then one PPO update, until
``total_samples`` (robot-steps) are collected. Every ``checkpoint_interval_s`` it
writes ``checkpoint.pt`` atomically, holding everything needed to continue the SAME
run: network and normalizers, optimizer and learning rate, mini-batch RNG, torch RNG,
the environment's per-robot state, curricula and RNG, and the last observation.
``--resume`` continues from it; the continued run's next iteration is the one the
uninterrupted run would have made (tested).

Changes from the usual legged-robot PPO settings (clip 0.2, gamma 0.99, lambda 0.95,
5 epochs, 4 mini-batches, 24 steps per robot, entropy 0.01, lr 1e-3, KL 0.01): 3
learning epochs instead of 5. On two CPU cores the physics caps the rollout at about
8 300 samples/s with 1024 robots, and the 5-epoch update took 2.7 s per 24 576-sample
iteration against 2.9 s of rollout; 3 epochs take 1.4 s, which raises end-to-end
throughput by about 1.5x for a small loss of sample efficiency (the adaptive KL
schedule keeps the step size in check either way). The supervised weights are
w1 = w2 = 1 (velocity in m/s, force in units of ``force_scale`` = 20 N) and
w3 = 0.02 for the reconstruction term: |o_{t+1} - o_hat_{t+1}|^2 sums 71
normalized components and starts near 45, and with the global gradient-norm clip
at 1.0 it would otherwise drown the PPO gradient; 0.02 makes it about 1.4 x the
per-component mean squared error. The estimator (encoder, heads, decoder) and the
policy share one KL-adaptive learning rate, as in the paper's joint loss. (A first run
gave the estimator a fixed 1e-3 of its own: its updates move the latent the actor
reads, so the measured KL stayed above target whatever the policy's rate, the schedule
drove that rate to its 1e-5 floor, and the policy stopped improving; on the 23 M-sample
checkpoint one update at a policy rate of 1e-4 gave KL 0.059 with the separate rate
and 0.007 with the shared one.) ``torch_threads`` is 2 (the two cores alternate
between MuJoCo's rollout threads and torch). The update's networks run in bfloat16
where the CPU has AMX or AVX512-BF16 (``PPOConfig.update_precision = "auto"``, from
measured: the update 1.5x faster, the gradient's cosine to float32 0.9999 on a real
rollout; ``docs/benchmarks.md``). The shipped run was resumed at 65.7 M samples with
``--set ppo.entropy_coef=0.003`` (the default stays the usual 0.01): at 0.01 its action
std had risen from 0.69 to 0.76 over 40 M samples while the KL-adapted rate sat near
1e-4.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from hybrid_hac.config import from_dict, override, to_dict
from hybrid_hac.errors import CheckpointError
from hybrid_hac.policy.checkpoint import (
    TRAINING_STATE,
    check_layout,
    code_version,
    deploy_info,
    from_storable,
    load_checkpoint,
    resume_config,
    save_checkpoint,
    to_storable,
)
from hybrid_hac.policy.layouts import ObsLayout
from hybrid_hac.policy.networks import (
    ABLATIONS,
    HacActorCritic,
    NetworkConfig,
    actor_critic_config,
)
from hybrid_hac.rl import distributed
from hybrid_hac.rl.driver import drive, episode_metrics
from hybrid_hac.rl.ppo import PPO, PPOConfig, RolloutStorage
from hybrid_hac.sim.config import EnvConfig
from hybrid_hac.sim.env import LocomotionEnv

__all__ = [
    "ABLATIONS",
    "LowLevelConfig",
    "NetworkConfig",
    "build_actor_critic",
    "load_low_level_policy",
    "policy_checkpoint",
    "switch_ablation",
    "train_low",
]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LowLevelConfig:
    """Stage one configuration.

    Attributes:
        env: the environment.
        network: network sizes.
        ppo: PPO and supervised-loss settings.
        ablation: ``"full"``, ``"no-vel"``, ``"no-force"`` or ``"no-both"``.
        num_steps_per_env: rollout length per iteration.
        total_samples: stop after this many robot-steps.
        seed: seed of the environment, torch and the mini-batch order.
        checkpoint_interval_s: [s] wall time between checkpoints.
        torch_threads: torch intra-op threads.
        max_wall_time_s: stop (with a checkpoint) after this long; ``None`` = no limit.
    """

    env: EnvConfig = field(default_factory=EnvConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    ppo: PPOConfig = field(
        default_factory=lambda: PPOConfig(num_learning_epochs=3, w_reconstruction=0.02)
    )
    ablation: Literal["full", "no-vel", "no-force", "no-both"] = "full"
    num_steps_per_env: int = 24
    total_samples: int = 200_000_000
    seed: int = 1
    checkpoint_interval_s: float = 180.0
    torch_threads: int = 2
    max_wall_time_s: float | None = None


def build_actor_critic(cfg: LowLevelConfig, env_or_dims) -> HacActorCritic:
    """The policy for ``cfg`` and an env (or ``(obs_dim, critic_obs_dim, H, A)``)."""
    if isinstance(env_or_dims, tuple):
        obs_dim, critic_dim, hist, act = env_or_dims
    else:
        obs_dim = env_or_dims.obs_dim
        critic_dim = env_or_dims.critic_obs_dim
        hist = env_or_dims.history_length
        act = env_or_dims.num_actions
    net = actor_critic_config(to_dict(cfg.network), cfg.ablation, obs_dim, critic_dim, hist, act)
    return HacActorCritic(net)


def transfer_critic_inputs(
    source: dict,
    ac: HacActorCritic,
    src_layout: ObsLayout,
    dst_layout: ObsLayout,
    first_obs: np.ndarray,
) -> list[str]:
    """Load ``source`` (a state dict) into ``ac``; the critic's input side part by part.

    Every tensor of equal shape is copied. The critic's first layer (weight
    ``[hidden, C]``) and its normalizer's per-input buffers are rebuilt in
    ``dst_layout`` order: each part the source has keeps its columns; a part it lacks
    gets zero weights (the value is unchanged at the start) and the mean and variance
    of ``first_obs`` ``[N, C]`` (this run's first critic observations). Any other
    shape mismatch is an error.

    Returns:
        the names of the parts the source lacked.

    Raises:
        CheckpointError: a tensor outside the critic's input side differs in shape, or a
            part present in both layouts differs in size.
    """
    state = ac.state_dict()
    first = "critic.0.weight"
    norm = ("critic_obs_normalizer.mean64", "critic_obs_normalizer.var64")
    for key, value in state.items():
        if key in source and source[key].shape == value.shape:
            state[key] = source[key].clone()
        elif key not in (first, *norm, "critic_obs_normalizer.mean", "critic_obs_normalizer.std"):
            raise CheckpointError(
                f"warm start: {key} has shape {tuple(source[key].shape) if key in source else None}"
                f" in the source, {tuple(value.shape)} here"
            )
    src_parts = dict(src_layout.parts)
    new_parts = []
    batch = torch.from_numpy(np.asarray(first_obs, dtype=np.float64))
    for part, size in dst_layout.parts:
        dst = dst_layout.slice(part)
        if part not in src_parts:
            new_parts.append(part)
            state[first][:, dst] = 0.0
            state[norm[0]][dst] = batch[:, dst].mean(0)
            state[norm[1]][dst] = batch[:, dst].var(0, unbiased=False)
            continue
        if src_parts[part] != size:
            raise CheckpointError(
                f"warm start: critic part {part!r} has size {src_parts[part]} in the source, "
                f"{size} here"
            )
        src = src_layout.slice(part)
        state[first][:, dst] = source[first][:, src]
        for key in norm:
            state[key][dst] = source[key][src]
    n = ac.critic_obs_normalizer
    state["critic_obs_normalizer.mean"] = state[norm[0]].to(torch.float32)
    state["critic_obs_normalizer.std"] = torch.sqrt(state[norm[1]] + n.eps).to(torch.float32)
    ac.load_state_dict(state)
    return new_parts


def _torch(x: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))


class _Run:
    """The state of one training run (so that checkpointing sees all of it)."""

    def __init__(self, cfg: LowLevelConfig, out_dir: Path):
        self.cfg = cfg
        self.out_dir = out_dir
        torch.manual_seed(cfg.seed)
        # each rank of a data-parallel run walks its own robots
        self.env = LocomotionEnv(cfg.env, seed=cfg.seed + distributed.rank())
        self.ac = build_actor_critic(cfg, self.env)
        distributed.broadcast_parameters(self.ac)
        self.ppo = PPO(self.ac, cfg.ppo)
        self.storage = RolloutStorage(
            cfg.num_steps_per_env,
            self.env.num_envs,
            (self.env.history_length, self.env.obs_dim),
            self.env.critic_obs_dim,
            self.env.num_actions,
            seed=cfg.seed,
        )
        self.iteration = 0
        self.samples = 0
        self.wall_time = 0.0
        self.obs = self.env.reset()
        self.last_metrics: dict[str, float] = {}
        self.warm_started: dict | None = None

    def close(self) -> None:
        """Release the simulator."""
        self.env.close()

    # ---------------------------------------------------------------- checkpoint
    def checkpoint(self) -> dict:
        return {
            "stage": "low",
            "config": to_dict(self.cfg),
            "layouts": {
                "policy": self.env.obs_layout.signature(),
                "critic": self.env.critic_obs_layout.signature(),
            },
            "model": self.ac.state_dict(),
            "ppo": self.ppo.state_dict(),
            "storage": self.storage.state_dict(),
            "env": to_storable(self.env.state_dict()),
            "obs": to_storable(self.obs),
            "torch_rng": torch.get_rng_state(),
            "iteration": self.iteration,
            "samples": self.samples,
            "wall_time_s": self.wall_time,
            "code_version": code_version(),
            "metrics": dict(self.last_metrics),
            **({"warm_start": self.warm_started} if self.warm_started else {}),
        }

    def warm_start(self, ckpt: dict, path: str) -> dict:
        """Begin this run from another run's trained state (its sample count stays 0).

        Taken: every weight and normalizer statistic whose shape matches; the critic's
        input layer and normalizer part by part (:func:`transfer_critic_inputs`: parts
        the source lacks, e.g. ``actuator_params``, get zero weights and the statistics
        of this run's first observation); the source's learning rate; its velocity,
        terrain and disturbance curricula. Not taken: the optimizer's moments (fresh),
        the robots' states (a fresh reset on the curricula), the RNG.

        Returns:
            the provenance ``{"path", "samples", "iteration", "code_version",
            "new_critic_parts"}`` (stored in this run's checkpoints as ``warm_start``).

        Raises:
            CheckpointError: the source's policy layout differs from this run's (the
                encoder and actor read it: they could not be reused).
        """
        check_layout(ckpt, "policy", self.env.obs_layout.signature(), path)
        missing = [k for k in ("model", "ppo", "env", "layouts") if k not in ckpt]
        if missing:
            raise CheckpointError(f"{path} is not a training state: it lacks {missing}")
        src_critic = ObsLayout.from_signature(ckpt["layouts"]["critic"])
        new_parts = transfer_critic_inputs(
            ckpt["model"], self.ac, src_critic, self.env.critic_obs_layout, self.obs["critic"]
        )
        self.ppo.learning_rate = float(ckpt["ppo"]["learning_rate"])
        for group in self.ppo.optimizer.param_groups:
            if group.get("adaptive", True):
                group["lr"] = self.ppo.learning_rate
        env_state = from_storable(ckpt["env"])
        self.env.vel_curriculum.load_state_dict(env_state["velocity_curriculum"])
        self.env.terrain_curriculum.load_state_dict(env_state["terrain_curriculum"])
        self.env.disturbances.level = float(env_state["disturbances"]["level"])
        self.obs = self.env.reset()  # the robots re-drawn on the trained curricula
        self.warm_started = {
            "path": str(path),
            "samples": int(ckpt.get("samples", 0)),
            "iteration": int(ckpt.get("iteration", 0)),
            "code_version": str(ckpt.get("code_version", "")),
            "new_critic_parts": new_parts,
        }
        return self.warm_started

    def restore(self, ckpt: dict, path: str) -> None:
        check_layout(ckpt, "policy", self.env.obs_layout.signature(), path)
        check_layout(ckpt, "critic", self.env.critic_obs_layout.signature(), path)
        self.ac.load_state_dict(ckpt["model"])
        self.ppo.load_state_dict(ckpt["ppo"])
        if distributed.is_main():
            # rank 0's robots are the ones saved; another rank's start afresh
            self.storage.load_state_dict(ckpt["storage"])
            self.env.load_state_dict(from_storable(ckpt["env"]))
            self.obs = from_storable(ckpt["obs"])
            self.env.history = self.obs["history"].copy()
            self.obs["history"] = self.env.history
            torch.set_rng_state(ckpt["torch_rng"])
        self.iteration = int(ckpt["iteration"])
        self.samples = int(ckpt["samples"])
        self.wall_time = float(ckpt["wall_time_s"])
        self.last_metrics = dict(ckpt.get("metrics", {}))
        self.warm_started = ckpt.get("warm_start")

    # ------------------------------------------------------------------ iteration
    def iterate(self) -> dict[str, float]:
        env, ac, st = self.env, self.ac, self.storage
        t0 = time.perf_counter()
        ep_infos: list[dict] = []
        vel_err = []
        force_err = []
        terms: dict[str, float] = {}
        sim_time = 0.0
        ac.train()
        for _ in range(self.cfg.num_steps_per_env):
            hist = _torch(self.obs["history"])
            critic = _torch(self.obs["critic"])
            with torch.no_grad():
                actions, logp, mean, std, latent = ac.act(hist)
                values = ac.evaluate(critic)
            z = ac.config.latent_dim
            f_hat = latent[:, z : z + 3] * ac.config.force_scale
            v_hat = latent[:, z + 3 : z + 6]
            vel_t = _torch(self.obs["base_lin_vel_body"])
            force_t = _torch(self.obs["force_body"])
            vel_err.append(float(((v_hat - vel_t) ** 2).sum(-1).mean()))
            force_err.append(float(((f_hat - force_t) ** 2).sum(-1).mean()))
            ts = time.perf_counter()
            obs, rew, done, info = env.step(actions.numpy())
            sim_time += time.perf_counter() - ts
            st.add(
                history=hist,
                critic_obs=critic,
                actions=actions,
                log_probs=logp,
                values=values,
                action_mean=mean,
                action_std=std,
                rewards=_torch(rew),
                dones=torch.from_numpy(done),
                time_outs=torch.from_numpy(info["time_outs"]),
                base_lin_vel_body=vel_t,
                force_body=force_t,
                next_obs=_torch(obs["policy"]),
                next_obs_valid=torch.from_numpy(info["next_obs_valid"]),
            )
            ac.update_normalizers(hist, critic)
            if info["episode"]:
                ep_infos.append(info["episode"])
            for k, v in info["reward_terms"].items():
                terms[k] = terms.get(k, 0.0) + v / self.cfg.num_steps_per_env
            self.obs = obs
        self.ppo.compute_returns(st, _torch(self.obs["critic"]))
        t_roll = time.perf_counter() - t0
        mean_reward = float(st.rewards.mean()) / env.dt
        losses = self.ppo.update(st)
        st.clear()
        dt = time.perf_counter() - t0
        n = self.cfg.num_steps_per_env * env.num_envs
        self.iteration += 1
        self.samples += n * distributed.world_size()  # every rank's robots
        self.wall_time += dt
        metrics = {f"loss/{k}": float(v) for k, v in losses.items()}
        metrics.update({f"reward_step/{k}": v / env.dt for k, v in terms.items()})
        metrics["perf/samples_per_s"] = n * distributed.world_size() / dt  # all ranks
        metrics["perf/env_samples_per_s"] = n / max(sim_time, 1e-9)
        metrics["perf/rollout_s"] = t_roll
        metrics["perf/update_s"] = dt - t_roll
        metrics["train/mean_reward_per_s"] = mean_reward
        metrics["estimation/velocity_rmse"] = float(np.sqrt(np.mean(vel_err)))
        metrics["estimation/force_rmse"] = float(np.sqrt(np.mean(force_err)))
        metrics["train/action_std"] = float(ac.action_std.detach().mean())
        metrics.update(episode_metrics(ep_infos))
        self.last_metrics = metrics
        return metrics


def train_low(
    cfg: LowLevelConfig,
    out_dir: str | Path,
    resume: str | Path | None = None,
    progress: bool = True,
    overrides: dict | None = None,
    init_from: str | Path | None = None,
) -> Path:
    """Train (or continue) a low-level policy; returns the checkpoint path.

    Args:
        cfg: the configuration (ignored when resuming: the checkpoint's is used,
            except ``total_samples`` and ``max_wall_time_s``, which extend the run).
        overrides: dotted config fields to set, also on resume (``{"ppo.num_learning_epochs":
            3, "env.disturbances.promote_tracking": 0.5}``: schedule and curriculum
            changes; the networks' sizes are fixed by the checkpoint). Logged.
        out_dir: folder for ``checkpoint.pt`` and TensorBoard event files.
        resume: a checkpoint to continue from.
        init_from: a training state of another run to begin this one from
            (:meth:`_Run.warm_start`: weights, learning rate, curricula; this run's
            config and sample count). Ignored with ``resume`` (the resumed run keeps
            its own record of it).
    """
    distributed.setup()  # joins the process group a launcher (torchrun) describes
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ckpt = None
    if resume is not None:
        ckpt, cfg = resume_config(resume, "low", LowLevelConfig, cfg)
    if overrides:
        cfg = override(cfg, overrides)
        log.info("config overrides: %s", overrides)
    torch.set_num_threads(cfg.torch_threads)
    run = _Run(cfg, out_dir)
    if ckpt is not None:
        run.restore(ckpt, str(resume))
        log.info("resumed %s at iteration %d, %d samples", resume, run.iteration, run.samples)
    elif init_from is not None:
        prov = run.warm_start(load_checkpoint(init_from, "low"), str(init_from))
        log.info(
            "warm start from %s (%d samples); new critic inputs: %s",
            init_from,
            prov["samples"],
            prov["new_critic_parts"] or "none",
        )
    return drive(
        run,
        cfg,
        out_dir,
        progress=progress,
        postfix={"terrain": "episode/terrain_level", "vx": "episode/max_command_vx"},
        metric_log=ckpt.get("metric_log") if ckpt is not None else None,
        resumed=ckpt is not None,
    )


def load_low_level_policy(path: str | Path) -> tuple[HacActorCritic, LowLevelConfig, dict]:
    """Load a low-level checkpoint's policy (eval mode), its full training config and
    metadata (deployment needs only :func:`hybrid_hac.policy.checkpoint.load_low_level`).

    Raises:
        CheckpointError: as ``load_low_level``, and a critic layout other than the
            one this code derives from the checkpoint's config.
    """
    from hybrid_hac.policy.checkpoint import load_low_level

    policy, _, meta = load_low_level(path)
    cfg = from_dict(LowLevelConfig, meta["config"])
    check_layout(meta, "critic", cfg.env.critic_layout().signature(), str(path))
    return policy, cfg, meta


def policy_checkpoint(
    src: str | Path, dst: str | Path, extra: dict | None = None, version: str = "0.0.0.dev0"
) -> Path:
    """Write the deployable part of a training checkpoint to ``dst``: everything but
    the optimizer, rollout, simulator and random-generator state (weights, config,
    layouts, provenance, last metrics; for stage two also its network sizes, force
    input, impedance and low-level record). Works for either stage.

    The result carries a ``release`` block ``{"version", "date", "code_version"}``
    (``version``: the checkpoint's semantic version; its model card names it) and,
    for stage one, the ``deploy`` block that :func:`hybrid_hac.policy.checkpoint.
    load_low_level` reads."""
    import datetime

    ckpt = load_checkpoint(src)
    out = {k: v for k, v in ckpt.items() if k not in ("format_version", *TRAINING_STATE)}
    out.setdefault("code_version", "")
    out.setdefault("metrics", {})
    if out.get("stage") == "low":
        out["deploy"] = deploy_info(out, str(src)).to_dict()
    out["release"] = {
        "version": version,
        "date": datetime.date.today().isoformat(),
        "code_version": code_version(),
    }
    out.update(extra or {})
    return save_checkpoint(out, dst)


def switch_ablation(src: str | Path, variant: str, dst: str | Path) -> dict:
    """Write the stage-one training state ``src`` as ``dst`` with ``variant`` switched on.

    Resuming ``dst`` (``train_low(..., resume=dst)``, ``hybrid-hac train low --resume``)
    continues the same run (weights, optimizer, normalizer, curriculum, simulator and
    RNG state, sample count) with that head's output replaced by zeros and its loss
    weight zero from the next iteration on: the network's shapes do not depend on the
    ablation, only the config's ``ablation`` field changes. This is the fine-tuning
    form of the paper's Fig. 5 study (every variant from one common state, the same
    further budget and seed); an ablated head's weights stay as they were (no
    gradient reaches them).

    Args:
        src: a stage-one training checkpoint (not a deployable policy: it needs the
            optimizer and simulator state).
        variant: a key of :data:`ABLATIONS`.
        dst: where to write it (atomically).

    Returns:
        The provenance ``{"path", "samples", "iteration", "from_ablation"}`` of ``src``.
    """
    if variant not in ABLATIONS:
        raise ValueError(f"variant must be one of {sorted(ABLATIONS)}, got {variant!r}")
    ckpt = load_checkpoint(src, "low")
    missing = [k for k in ("config", "model", "ppo", "env", "obs") if k not in ckpt]
    if missing:
        raise CheckpointError(f"{src} is not a training state: it lacks {missing}")
    prov = {
        "path": str(src),
        "samples": int(ckpt["samples"]),
        "iteration": int(ckpt["iteration"]),
        "from_ablation": ckpt["config"].get("ablation", "full"),
    }
    ckpt["config"]["ablation"] = variant
    save_checkpoint(ckpt, dst)
    return prov
