"""Stage two: the high-level residual-command policy against the admittance target.

The low-level policy is frozen and part of the environment (:class:`HighLevelEnv`):
each 50 Hz step the residual policy sees ``o'_t = [s_t, c_t, l_{t-1}, a'_{t-1},
a_{t-1}]`` (plus ``[alpha, beta]`` when impedance-conditioned), outputs ``a'_t``, the
low level tracks ``c*_t = c_t + a'_t`` (its deterministic action), and the reward is
the low-level table with the paper's modified tracking terms
(:data:`~hybrid_hac.sim.rewards.HIGH_LEVEL_TERMS`) plus ``w_comp * r_comp`` from
:func:`hybrid_hac.compliance.compliance_reward` on the TRUE trunk-frame force (the
admittance law is the target). Disturbances stay at the curriculum maximum.

With ``force_input="observer"`` the policy also reads the model-based observer's
trunk-frame force: in training a batched :class:`~hybrid_hac.estimation.surrogate.
ObserverSurrogate` of the true force (the observer's measured lag and error, drawn per
robot and episode), at run time the real observer (``hac`` and ``hac-hybrid``).

The impedance-conditioned policy draws (alpha, beta) per robot and episode from
``alpha_range`` x ``beta_range`` and sees them in its observation, so one checkpoint
serves any setting at run time.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from hybrid_hac import seeding
from hybrid_hac.compliance.admittance import AdmittanceLaw, residual_command
from hybrid_hac.compliance.residual_policy import (
    ForceInputFilter,
    HighLevelActorCritic,
    HighLevelConfig,
    LawPrior,
)
from hybrid_hac.config import to_dict
from hybrid_hac.errors import ConfigError
from hybrid_hac.estimation.surrogate import ObserverSurrogate, SurrogateConfig
from hybrid_hac.policy.checkpoint import (
    code_version,
    from_storable,
    resume_config,
    to_storable,
    weights_digest,
)
from hybrid_hac.policy.layouts import (
    high_level_critic_layout,
    high_level_layout,
    high_level_observation,
)
from hybrid_hac.rl import distributed
from hybrid_hac.rl.driver import drive, episode_metrics
from hybrid_hac.rl.ppo import (
    PPOConfig,
    PPOSteps,
    bootstrap_time_outs,
    compute_gae,
    gaussian_kl,
    standardize,
    surrogate_loss,
    value_loss,
)
from hybrid_hac.sim.config import DisturbanceConfig, EnvConfig
from hybrid_hac.sim.env import LocomotionEnv
from hybrid_hac.sim.rewards import HIGH_LEVEL_TERMS

__all__ = ["HighLevelEnv", "HighLevelPPO", "HighLevelTrainConfig", "train_high"]

log = logging.getLogger(__name__)


def _default_env() -> EnvConfig:
    return EnvConfig(disturbances=DisturbanceConfig(curriculum=False))


@dataclass(frozen=True)
class HighLevelTrainConfig:
    """Stage two configuration.

    Attributes:
        env: the environment (disturbances at their maxima: ``curriculum=False``).
        low_checkpoint: the frozen low-level policy (path or shipped name).
        law: the admittance law the compliance reward targets
            (:class:`~hybrid_hac.compliance.admittance.AdmittanceLaw`): threshold alpha
            [N] and impedance beta [N s/m] of a fixed-impedance policy (a conditioned
            one draws them), form, threshold norm; unbounded by default, as the
            paper's reward (a ``max_correction`` bounds the target). Stored in the
            checkpoint as its ``law`` block.
        force_input: ``"latent"`` (the paper's o'_t) or ``"observer"`` (o'_t plus the
            model-based observer's force; a surrogate of it in training).
        observer_surrogate: lag and error of that surrogate.
        force_filter_tau: [s] low-pass of the observer's force before o'_t
            (:class:`~hybrid_hac.compliance.residual_policy.ForceInputFilter`), stored with the
            network so that run time applies the same. Default 0 (none): with 0.2 s
            (beta = 10, 2 M samples) the compliance experiment's slope was 0.74 of the
            law's and R^2 0.58, against 0.94 and 0.81 unfiltered; the policy learned
            to lead the lagged input from other cues and over-corrected at 15 N.
        conditioned: draw (alpha, beta) per episode and observe them.
        alpha_range: [N] draw range of the conditioned policy.
        beta_range: [N s/m] draw range of the conditioned policy.
        beta_draw: ``"log_uniform"`` (default) or ``"uniform"`` over ``beta_range``.
            Uniform draws over [5, 50] give beta <= 10 to 11 % of the episodes, the
            half of the range's corrections that are large; the first conditioned policy
            (uniform, beta read as given) reached 0.39 of the dedicated beta = 10
            policy's slope and 0.97 of the beta = 30 one's. Log-uniform: 30 %.
        law_prior: the policy's mean is the admittance law (this config's ``law``,
            with the drawn alpha and beta of a conditioned policy) on its observer-force input plus
            the learned residual (:class:`~hybrid_hac.compliance.residual_policy.LawPrior`); needs
            ``force_input="observer"``. Default False (the residual alone, as the
            paper's).
        admittance_input: the conditioned networks read 1/beta in beta's place
            (:class:`~hybrid_hac.compliance.residual_policy.HighLevelConfig` ``beta_index``).
        actor_hidden: residual-policy hidden layers.
        critic_hidden: critic hidden layers.
        init_noise_std: initial residual std [m/s].
        max_residual: bound of the mean residual [m/s] (``max_residual * tanh``): 3 m/s,
            so that the law's 2 m/s at 30 N for beta = 10 is inside the tanh's
            linear-ish range rather than at its asymptote.
        warm_start_steps: policy steps per robot of the warm start (0: none): before
            PPO, on a fresh run, the residual policy is fitted (behaviour cloning,
            DAgger rounds: :func:`warm_start`) to the admittance law's output on the
            TRUE force, the reward's reference target; PPO with the paper's reward
            then takes over. The samples count in ``total_samples``. 500 steps
            (10 s): every robot starts its episode at once, and 100 steps (2 s) saw
            few forces (the first labels' mean square 0.01-0.07 (m/s)^2).
        warm_start_updates: Adam steps of that fit (mini-batches of 4096).
        warm_start_lr: its learning rate.
        ppo: PPO settings (the supervised weights are unused here).
        num_steps_per_env: rollout length per iteration.
        total_samples: stop after this many robot-steps (paper: about 2 M).
        seed: seed of everything.
        checkpoint_interval_s: [s] between checkpoints.
        torch_threads: torch intra-op threads.
        max_wall_time_s: stop after this long; ``None`` = no limit.
    """

    env: EnvConfig = field(default_factory=_default_env)
    low_checkpoint: str = "go1_low"
    law: AdmittanceLaw = field(default_factory=AdmittanceLaw)
    force_input: Literal["latent", "observer"] = "latent"
    observer_surrogate: SurrogateConfig = field(default_factory=SurrogateConfig)
    force_filter_tau: float = 0.0
    conditioned: bool = False
    alpha_range: tuple[float, float] = (5.0, 30.0)
    beta_range: tuple[float, float] = (5.0, 50.0)
    beta_draw: Literal["uniform", "log_uniform"] = "log_uniform"
    admittance_input: bool = True
    law_prior: bool = False
    actor_hidden: tuple[int, ...] = (128, 64)
    critic_hidden: tuple[int, ...] = (256, 128)
    init_noise_std: float = 0.3
    max_residual: float = 3.0
    warm_start_steps: int = 500
    warm_start_updates: int = 4000
    warm_start_lr: float = 1e-3
    ppo: PPOConfig = field(default_factory=lambda: PPOConfig(entropy_coef=0.005))
    num_steps_per_env: int = 24
    total_samples: int = 2_000_000
    seed: int = 1
    checkpoint_interval_s: float = 180.0
    torch_threads: int = 2
    max_wall_time_s: float | None = None

    def __post_init__(self) -> None:
        if self.beta_draw not in ("uniform", "log_uniform"):
            raise ConfigError(
                f"beta_draw: expected 'uniform' or 'log_uniform', got {self.beta_draw!r}"
            )
        for name in ("alpha_range", "beta_range"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ConfigError(f"{name}: expected 0 < low <= high, got ({lo}, {hi})")
        if self.law_prior and self.force_input != "observer":
            raise ConfigError(
                "law_prior: needs force_input='observer' (the law reads the observer's "
                f"force in o'_t), got force_input={self.force_input!r}"
            )


def _beta_indices(cfg: HighLevelTrainConfig, env: HighLevelEnv) -> dict:
    """``beta_index`` / ``critic_beta_index`` of the network config (see its docs)."""
    if not (cfg.conditioned and cfg.admittance_input):
        return {}
    i = env.obs_layout.slice("impedance").start + 1
    return {"beta_index": i, "critic_beta_index": env.critic_layout.slice("impedance").start + 1}


def _law_prior(cfg: HighLevelTrainConfig, env: HighLevelEnv) -> LawPrior | None:
    """The network's :class:`~hybrid_hac.compliance.residual_policy.LawPrior` (``cfg.law_prior``):
    the reward's own law (alpha, beta or the conditioned slot, form, threshold) on the
    ``force_observer`` part, cut at ``max_residual``."""
    if not cfg.law_prior:
        return None
    lay = env.obs_layout
    return LawPrior(
        force_index=lay.slice("force_observer").start,
        law=cfg.law.replace(max_correction=cfg.max_residual),
        impedance_index=lay.slice("impedance").start if cfg.conditioned else None,
    )


class HighLevelEnv:
    """The locomotion environment with the frozen low-level policy inside.

    ``reset() -> (obs' [N, D], critic' [N, C])``; ``step(a' [N, 3]) -> (obs', critic',
    reward [N], done [N], info)`` with ``info["compliance_reward"]`` [N] and the
    low-level env's info.
    """

    def __init__(self, cfg: HighLevelTrainConfig, low_policy, seed: int | None = None):
        self.cfg = cfg
        seed = cfg.seed if seed is None else seed
        self.env = LocomotionEnv(cfg.env, seed=seed)
        self.env.reward_terms = HIGH_LEVEL_TERMS
        self.low = low_policy.eval()
        for p in self.low.parameters():
            p.requires_grad_(False)
        n = self.env.num_envs
        self.num_envs = n
        lat = self.low.latent_size
        nj = self.env.num_actions
        self.obs_layout = high_level_layout(lat, cfg.conditioned, nj, cfg.force_input)
        self.critic_layout = high_level_critic_layout(
            lat,
            cfg.conditioned,
            nj,
            cfg.env.force_history_steps,
            cfg.env.num_height_samples,
            cfg.force_input,
            actuator_params=cfg.env.domain_rand.actuator.enabled,
        )
        crit = self.env.critic_obs_layout
        self._priv = slice(crit.slice("base_lin_vel").start, crit.size)
        self.rng = seeding.stream(seed, seeding.HIGH_LEVEL_IMPEDANCE)
        self.latent = np.zeros((n, lat), np.float32)
        self.residual = np.zeros((n, 3))
        self.alpha = np.full(n, cfg.law.alpha)
        self.beta = np.full(n, cfg.law.beta)
        surrogate_rng = seeding.stream(seed, seeding.OBSERVER_SURROGATE)
        self.surrogate = ObserverSurrogate(n, self.env.dt, cfg.observer_surrogate, surrogate_rng)
        self.force_filter = ForceInputFilter(n, cfg.force_filter_tau, self.env.dt)
        self.force_observer = np.zeros((n, 3))
        self._obs: dict | None = None

    # ------------------------------------------------------------------ API
    def reset(self) -> tuple[np.ndarray, np.ndarray]:
        self._obs = self.env.reset()
        ids = np.arange(self.num_envs)
        self._new_episodes(ids)
        return self.observe()

    def observe(self) -> tuple[np.ndarray, np.ndarray]:
        """o'_t and the privileged observation from the current state."""
        env, o = self.env, self._obs
        imp = np.stack([self.alpha, self.beta], axis=1) if self.cfg.conditioned else None
        f_obs = self.force_observer if self.cfg.force_input == "observer" else None
        obs = high_level_observation(
            o["policy"], env.commands, self.latent, self.residual, env.actions, imp, f_obs
        )
        critic = np.concatenate([obs, o["critic"][:, self._priv]], axis=1).astype(np.float32)
        return obs, critic

    def step(self, residual: np.ndarray):
        env = self.env
        cfg = self.cfg
        a = np.clip(np.asarray(residual, dtype=np.float64), -cfg.max_residual, cfg.max_residual)
        # The low level gets c*_t = c_t + a'_t inside the command ranges it was trained
        # on (as at run time); the compliance reward scores the policy's own a'_t.
        applied, _ = residual_command(env.commands, a, env.cfg.commands.ranges)
        env.set_command_offset(applied)
        with torch.inference_mode():
            h = torch.from_numpy(env.history)
            latent = self.low.latent(h)
            action = self.low.action_mean(h[:, -1], latent).numpy()
        self._obs, reward, done, info = env.step(action.astype(np.float64))
        force = info["truth"].force_body
        r_comp = cfg.law.reward(a, force, self.alpha, self.beta)
        reward = reward + env.cfg.rewards.compliance * r_comp * env.dt
        info["compliance_reward"] = r_comp
        self.force_observer = self.force_filter.update(self.surrogate.update(force))
        self.latent = latent.numpy().copy()
        self.residual = a
        if done.any():
            self._new_episodes(np.flatnonzero(done))
        return (*self.observe(), reward, done, info)

    def _new_episodes(self, ids: np.ndarray) -> None:
        with torch.inference_mode():
            h = torch.from_numpy(self.env.history[ids])
            self.latent[ids] = self.low.latent(h).numpy()
        self.residual[ids] = 0.0
        self.surrogate.reset(ids)
        self.force_filter.reset(ids)
        self.force_observer[ids] = 0.0
        if self.cfg.conditioned:
            self.alpha[ids] = self.rng.uniform(*self.cfg.alpha_range, len(ids))
            lo, hi = self.cfg.beta_range
            if self.cfg.beta_draw == "log_uniform":
                self.beta[ids] = np.exp(self.rng.uniform(np.log(lo), np.log(hi), len(ids)))
            else:
                self.beta[ids] = self.rng.uniform(lo, hi, len(ids))

    def state_dict(self) -> dict:
        return {
            "env": self.env.state_dict(),
            "obs": self._obs,
            "latent": self.latent.copy(),
            "residual": self.residual.copy(),
            "alpha": self.alpha.copy(),
            "beta": self.beta.copy(),
            "rng": self.rng.bit_generator.state,
            "surrogate": self.surrogate.state_dict(),
            "surrogate_rng": self.surrogate.rng.bit_generator.state,
            "force_observer": self.force_observer.copy(),
            "force_filter": self.force_filter.y.copy(),
        }

    def load_state_dict(self, s: dict) -> None:
        self.env.load_state_dict(s["env"])
        self._obs = s["obs"]
        self.env.history = self._obs["history"].copy()
        self._obs["history"] = self.env.history
        self.latent[:] = s["latent"]
        self.residual[:] = s["residual"]
        self.alpha[:] = s["alpha"]
        self.beta[:] = s["beta"]
        self.rng.bit_generator.state = s["rng"]
        self.surrogate.load_state_dict(s["surrogate"])
        self.surrogate.rng.bit_generator.state = s["surrogate_rng"]
        self.force_observer[:] = s["force_observer"]
        self.force_filter.y[:] = s["force_filter"]


class HighLevelPPO(PPOSteps):
    """Plain PPO (clipped surrogate, clipped value loss, entropy, adaptive KL) for
    :class:`HighLevelActorCritic`: its losses per mini-batch over the step both stages
    share (:class:`~hybrid_hac.rl.ppo.PPOSteps`)."""

    _LOSS_KEYS = ("surrogate", "value", "entropy", "kl")

    def __init__(self, net: HighLevelActorCritic, cfg: PPOConfig, seed: int = 0):
        self.net = net
        self.cfg = self.config = cfg
        self.learning_rate = cfg.learning_rate
        self.optimizer = torch.optim.Adam(net.parameters(), lr=self.learning_rate)
        self.parameters = list(net.parameters())
        self.generator = torch.Generator().manual_seed(seed)

    def mini_batches(self, flat: dict[str, torch.Tensor]) -> Iterator[dict[str, torch.Tensor]]:
        """``num_learning_epochs`` shuffled passes of ``num_mini_batches`` each over the
        flattened rollout (``[T * N, ...]`` tensors); a remainder is left out."""
        cfg = self.cfg
        total = flat["advantages"].shape[0]
        size = total // cfg.num_mini_batches
        for _ in range(cfg.num_learning_epochs):
            perm = torch.randperm(total, generator=self.generator)
            for i in range(cfg.num_mini_batches):
                idx = perm[i * size : (i + 1) * size]
                yield {k: v.index_select(0, idx) for k, v in flat.items()}

    def minibatch_losses(self, mb: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """``surrogate, value, entropy, kl`` and ``total`` of one mini-batch."""
        cfg = self.cfg
        dist = self.net.distribution(mb["obs"])
        logp = dist.log_prob(mb["actions"]).sum(-1)
        entropy = dist.entropy().sum(-1).mean()
        values = self.net.evaluate(mb["critic_obs"])
        with torch.no_grad():
            kl = gaussian_kl(mb["mean"], mb["std"], dist.mean, dist.stddev).mean()
        surr = surrogate_loss(logp, mb["log_probs"], mb["advantages"], cfg.clip_param)
        v_loss = value_loss(
            values, mb["values"], mb["returns"], cfg.clip_param, cfg.use_clipped_value_loss
        )
        total = surr + cfg.value_loss_coef * v_loss - cfg.entropy_coef * entropy
        return {"surrogate": surr, "value": v_loss, "entropy": entropy, "kl": kl, "total": total}

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        """One PPO update over a rollout ``batch`` of [T, N, ...] tensors."""
        cfg = self.cfg
        rewards = bootstrap_time_outs(
            batch["rewards"], batch["values"], batch["time_outs"], cfg.gamma
        )
        adv, ret = compute_gae(
            rewards, batch["values"], batch["dones"], batch["last_values"], cfg.gamma, cfg.lam
        )
        adv = standardize(adv)
        flat = {
            k: v.reshape(-1, *v.shape[2:]) for k, v in batch.items() if k not in ("last_values",)
        }
        flat["advantages"] = adv.reshape(-1)
        flat["returns"] = ret.reshape(-1)
        return self.optimize(self.mini_batches(flat), self.minibatch_losses, self._LOSS_KEYS)

    def state_dict(self) -> dict:
        return {
            "optimizer": self.optimizer.state_dict(),
            "learning_rate": self.learning_rate,
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, s: dict) -> None:
        self.optimizer.load_state_dict(s["optimizer"])
        self.learning_rate = float(s["learning_rate"])
        for g in self.optimizer.param_groups:
            g["lr"] = self.learning_rate
        self.generator.set_state(s["generator"])


def rollout_and_update(
    env: HighLevelEnv, net: HighLevelActorCritic, ppo: HighLevelPPO, obs, critic, steps: int
):
    """Collect ``steps`` high-level steps, update; returns (obs, critic, metrics)."""
    keys = (
        "obs",
        "critic_obs",
        "actions",
        "log_probs",
        "values",
        "rewards",
        "dones",
        "time_outs",
        "mean",
        "std",
    )
    buf: dict[str, list] = {k: [] for k in keys}
    comp, resid, ep = [], [], []
    net.train()
    for _ in range(steps):
        o = torch.from_numpy(obs)
        c = torch.from_numpy(critic)
        with torch.no_grad():
            a, logp, mean, std = net.act(o)
            v = net.evaluate(c)
        obs, critic, rew, done, info = env.step(a.numpy())
        net.update_normalizers(o, c)
        for k, x in zip(
            keys,
            (
                o,
                c,
                a,
                logp,
                v,
                torch.from_numpy(rew).float(),
                torch.from_numpy(done),
                torch.from_numpy(info["time_outs"]),
                mean,
                std,
            ),
        ):
            buf[k].append(x)
        comp.append(float(np.mean(info["compliance_reward"])))
        resid.append(float(np.mean(np.linalg.norm(env.residual[:, :2], axis=1))))
        if info["episode"]:
            ep.append(info["episode"])
    batch = {k: torch.stack(v) for k, v in buf.items()}
    with torch.no_grad():
        batch["last_values"] = net.evaluate(torch.from_numpy(critic))
    losses = ppo.update(batch)
    metrics = {f"loss/{k}": v for k, v in losses.items()}
    metrics["train/mean_reward_per_s"] = float(batch["rewards"].mean()) / env.env.dt
    metrics["train/compliance_reward"] = float(np.mean(comp))
    metrics["train/residual_xy"] = float(np.mean(resid))
    metrics.update(episode_metrics(ep))
    return obs, critic, metrics


def warm_start(
    env: HighLevelEnv,
    net: HighLevelActorCritic,
    steps: int,
    updates: int,
    lr: float,
    seed: int = 0,
    rounds: int = 4,
) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """Fit the residual policy's mean to the admittance law (behaviour cloning, DAgger).

    In each of ``rounds`` rounds the robots are rolled out for ``steps / rounds``
    policy steps with the CURRENT policy's residual (mean plus the initial
    exploration noise), each o'_t is labelled with the law's output on the true force
    of its own step (clipped to 0.95 ``max_residual``, the policy's bound), and the
    mean is fitted to every label so far (``updates / rounds`` Adam steps, mini-batches
    of 4096). Rolling out the policy itself, not the law, matters: o'_t holds
    a'_{t-1}, and under the law's own corrections a'_{t-1} already equals the next
    label, which a fit would copy instead of reading the force.

    Returns:
        ``(obs, critic, metrics)``: the environment's current observation and the
        fit's first and last mini-batch losses [(m/s)^2].
    """

    cfg = env.cfg
    bound = 0.95 * net.config.max_residual
    net.train()
    obs, critic = env.observe()
    opt = torch.optim.Adam(net.actor.parameters(), lr=lr)
    gen = torch.Generator().manual_seed(seed)
    xs: list[np.ndarray] = []
    ys: list[np.ndarray] = []
    losses: list[float] = []
    per_round = max(1, steps // rounds)
    for _ in range(rounds):
        for _ in range(per_round):
            o = torch.from_numpy(obs)
            net.update_normalizers(o)
            with torch.no_grad():
                a, _, _, _ = net.act(o)
            obs, critic, _, _, info = env.step(a.numpy())
            target = cfg.law.correction(info["truth"].force_body, env.alpha, env.beta)
            xs.append(o.numpy())
            ys.append(np.clip(target, -bound, bound))
        x = torch.from_numpy(np.concatenate(xs)).float()
        y = torch.from_numpy(np.concatenate(ys)).float()
        for _ in range(max(1, updates // rounds)):
            idx = torch.randint(0, x.shape[0], (min(4096, x.shape[0]),), generator=gen)
            loss = torch.mean((net.action_mean(x[idx]) - y[idx]) ** 2)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
    return obs, critic, {"warm_start/first_loss": losses[0], "warm_start/last_loss": losses[-1]}


def train_high(
    cfg: HighLevelTrainConfig,
    out_dir: str | Path,
    resume: str | Path | None = None,
    progress: bool = True,
    overrides: dict | None = None,
) -> Path:
    """Train (or continue) a high-level policy; returns ``out_dir/checkpoint.pt``.

    ``overrides``: dotted config fields set after loading (also on resume), e.g.
    ``{"max_residual": 3.0}``, as in :func:`hybrid_hac.rl.train.train_low`.
    """
    from hybrid_hac.config import override
    from hybrid_hac.policy.checkpoint import resolve_checkpoint as _resolve
    from hybrid_hac.rl.train import load_low_level_policy

    distributed.setup()  # joins the process group a launcher (torchrun) describes
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ckpt = None
    if resume is not None:
        ckpt, cfg = resume_config(resume, "high", HighLevelTrainConfig, cfg)
        if "admittance_input" not in ckpt.get("config", {}):  # from before the field
            cfg = replace(cfg, admittance_input=False, beta_draw="uniform")
    if overrides:
        cfg = override(cfg, overrides)
        log.info("config overrides: %s", overrides)
    torch.set_num_threads(cfg.torch_threads)
    torch.manual_seed(cfg.seed)
    low_path = _resolve(cfg.low_checkpoint)
    low, _, low_meta = load_low_level_policy(low_path)
    low_digest = weights_digest(low.state_dict())
    env = HighLevelEnv(cfg, low, seed=cfg.seed + distributed.rank())  # a rank's own robots
    net_cfg = HighLevelConfig(
        obs_dim=env.obs_layout.size,
        critic_obs_dim=env.critic_layout.size,
        actor_hidden=cfg.actor_hidden,
        critic_hidden=cfg.critic_hidden,
        init_noise_std=cfg.init_noise_std,
        max_residual=cfg.max_residual,
        force_input=cfg.force_input,
        force_filter_tau=cfg.force_filter_tau if cfg.force_input == "observer" else 0.0,
        law_prior=_law_prior(cfg, env),
        **_beta_indices(cfg, env),
    )
    net = HighLevelActorCritic(net_cfg)
    distributed.broadcast_parameters(net)
    ppo = HighLevelPPO(net, cfg.ppo, seed=cfg.seed)
    obs, critic = env.reset()
    iteration, samples, wall = 0, 0, 0.0
    if ckpt is not None:
        net.load_state_dict(ckpt["model"])
        ppo.load_state_dict(ckpt["ppo"])
        if distributed.is_main():  # rank 0's robots were saved; the others start afresh
            env.load_state_dict(from_storable(ckpt["env"]))
            obs, critic = env.observe()
            torch.set_rng_state(ckpt["torch_rng"])
        iteration, samples, wall = (
            int(ckpt["iteration"]),
            int(ckpt["samples"]),
            float(ckpt["wall_time_s"]),
        )
    warm: dict[str, float] = dict(ckpt.get("warm_start", {})) if ckpt is not None else {}
    if ckpt is None and cfg.warm_start_steps > 0:
        obs, critic, warm = warm_start(
            env, net, cfg.warm_start_steps, cfg.warm_start_updates, cfg.warm_start_lr, cfg.seed
        )
        distributed.broadcast_parameters(net)  # rank 0's warm start for every rank
        samples += cfg.warm_start_steps * env.num_envs * distributed.world_size()
        log.info(
            "warm start: %d samples, behaviour-cloning loss %.4f -> %.4f (m/s)^2",
            cfg.warm_start_steps * env.num_envs,
            warm["warm_start/first_loss"],
            warm["warm_start/last_loss"],
        )

    run = _HighRun(cfg, env, net, ppo, net_cfg, obs, critic, low_path, low_meta, low_digest)
    run.iteration, run.samples, run.wall, run.warm = iteration, samples, wall, warm
    return drive(
        run,
        cfg,
        out_dir,
        progress=progress,
        postfix={"comp": "train/compliance_reward"},
        metric_log=ckpt.get("metric_log") if ckpt is not None else None,
        resumed=ckpt is not None,
    )


class _HighRun:
    """Stage two's run for :func:`~hybrid_hac.rl.driver.drive`: its state, one
    iteration and the checkpoint holding all of it."""

    def __init__(self, cfg, env, net, ppo, net_cfg, obs, critic, low_path, low_meta, low_digest):
        self.cfg, self.env, self.net, self.ppo, self.net_cfg = cfg, env, net, ppo, net_cfg
        self.obs, self.critic = obs, critic
        self.low_path, self.low_meta, self.low_digest = low_path, low_meta, low_digest
        self.iteration, self.samples, self.wall = 0, 0, 0.0
        self.warm: dict[str, float] = {}
        self.metrics: dict[str, float] = {}

    def iterate(self) -> dict[str, float]:
        cfg = self.cfg
        t0 = time.perf_counter()
        self.obs, self.critic, metrics = rollout_and_update(
            self.env, self.net, self.ppo, self.obs, self.critic, cfg.num_steps_per_env
        )
        dt = time.perf_counter() - t0
        n = cfg.num_steps_per_env * self.env.num_envs * distributed.world_size()
        self.iteration += 1
        self.samples += n
        self.wall += dt
        metrics["perf/samples_per_s"] = n / dt
        self.metrics = metrics
        return metrics

    def checkpoint(self) -> dict:
        cfg, env = self.cfg, self.env
        return {
            "stage": "high",
            "warm_start": dict(self.warm),
            "config": to_dict(cfg),
            "network": to_dict(self.net_cfg),
            "layouts": {
                "policy": env.env.obs_layout.signature(),
                "high_level": env.obs_layout.signature(),
                "high_level_critic": env.critic_layout.signature(),
            },
            "impedance_conditioned": cfg.conditioned,
            "law": cfg.law.to_dict(),
            "low_level": {
                "path": str(self.low_path),
                "samples": self.low_meta.get("samples"),
                "code_version": self.low_meta.get("code_version"),
                "weights_digest": self.low_digest,
            },
            "model": self.net.state_dict(),
            "ppo": self.ppo.state_dict(),
            "env": to_storable(env.state_dict()),
            "torch_rng": torch.get_rng_state(),
            "iteration": self.iteration,
            "samples": self.samples,
            "wall_time_s": self.wall,
            "code_version": code_version(),
            "metrics": dict(self.metrics),
        }

    def close(self) -> None:
        self.env.env.close()
