"""Tiny-budget learning regression: a few PPO iterations must raise the return.

The environment is a batch of 2-D point masses that must move to a target given in
the observation, pushed by a hidden per-episode "wind" (the external force that the
force head has to estimate from the history). It is written here, in torch, so the
test exercises only the learning core (networks, storage, GAE, PPO, L_sup).

The second test flips the sign of the clipped surrogate (gradient ascent on the PPO
loss) and asserts that the return then does NOT rise: the first test fails if the
learning signal is broken.
"""

from __future__ import annotations

import torch

import hybrid_hac.rl.ppo as ppo_module
from hybrid_hac.policy.networks import ActorCriticConfig, HacActorCritic
from hybrid_hac.rl.ppo import PPO, PPOConfig, RolloutStorage

NUM_ENVS, EPISODE_LEN, HISTORY, STEPS, ITERATIONS = 64, 20, 4, 20, 25
FORCE_SCALE = 20.0


class PointMassEnv:
    """N point masses: p <- p + dt * (clip(a, -1, 1) + wind), reward -|p - g|.

    Policy obs [N, 4] = [p, g]; critic obs [N, 8] = [p, g, g - p, wind]; wind is an
    unobserved per-episode drift, reported as the "force" [N, 3] = FORCE_SCALE * wind;
    the "body velocity" target [N, 3] is the realized velocity. Episodes last
    EPISODE_LEN steps (time-outs), with staggered start times.
    """

    obs_dim, critic_obs_dim, num_actions, dt = 4, 8, 2, 0.1

    def __init__(self, num_envs: int, seed: int) -> None:
        self.n = num_envs
        self.gen = torch.Generator().manual_seed(seed)
        self.pos = torch.zeros(num_envs, 2)
        self.goal = torch.zeros(num_envs, 2)
        self.wind = torch.zeros(num_envs, 2)
        self.vel = torch.zeros(num_envs, 2)
        self.history = torch.zeros(num_envs, HISTORY, self.obs_dim)
        self.t = torch.randint(0, EPISODE_LEN, (num_envs,), generator=self.gen)
        self._reset(torch.ones(num_envs, dtype=torch.bool))

    def _uniform(self, k: int, scale: float) -> torch.Tensor:
        return scale * (2.0 * torch.rand(k, 2, generator=self.gen) - 1.0)

    def obs(self) -> torch.Tensor:
        return torch.cat([self.pos, self.goal], dim=-1)

    def critic_obs(self) -> torch.Tensor:
        return torch.cat([self.pos, self.goal, self.goal - self.pos, self.wind], dim=-1)

    def targets(self) -> tuple[torch.Tensor, torch.Tensor]:
        zeros = torch.zeros(self.n, 1)
        return (
            torch.cat([self.vel, zeros], dim=-1),
            torch.cat([FORCE_SCALE * self.wind, zeros], dim=-1),
        )

    def _reset(self, mask: torch.Tensor) -> None:
        k = int(mask.sum())
        self.pos[mask] = self._uniform(k, 1.0)
        self.goal[mask] = self._uniform(k, 1.0)
        self.wind[mask] = self._uniform(k, 0.3)
        self.vel[mask] = 0.0
        self.history[mask] = self.obs()[mask].unsqueeze(1).expand(-1, HISTORY, -1)

    def step(self, actions: torch.Tensor):
        self.vel = actions.clamp(-1.0, 1.0) + self.wind
        self.pos = self.pos + self.dt * self.vel
        reward = -(self.pos - self.goal).norm(dim=-1)
        next_obs = self.obs()
        self.history = torch.cat([self.history[:, 1:], next_obs.unsqueeze(1)], dim=1)
        self.t += 1
        time_outs = self.t >= EPISODE_LEN
        self.t[time_outs] = 0
        self._reset(time_outs)
        return next_obs, reward, time_outs.clone(), time_outs


def train(iterations: int = ITERATIONS, seed: int = 0) -> tuple[list[float], list[dict]]:
    """Run PPO on the point masses.

    Returns the mean reward per step of each rollout and the stats of each update.
    This loop is the reference for the order of calls in a training loop.
    """
    torch.manual_seed(seed)
    env = PointMassEnv(NUM_ENVS, seed)
    ac = HacActorCritic(
        ActorCriticConfig(
            obs_dim=env.obs_dim,
            critic_obs_dim=env.critic_obs_dim,
            history_len=HISTORY,
            num_actions=env.num_actions,
            encoder_hidden=(32,),
            latent_dim=4,
            head_hidden=(16,),
            decoder_hidden=(16,),
            actor_hidden=(64, 64),
            critic_hidden=(64, 64),
            init_noise_std=0.5,
            force_scale=FORCE_SCALE,
        )
    )
    ppo = PPO(ac, PPOConfig(num_learning_epochs=5, num_mini_batches=4))
    storage = RolloutStorage(
        STEPS, NUM_ENVS, ac.history_shape, env.critic_obs_dim, env.num_actions, seed=seed
    )
    curve, stats = [], []
    for _ in range(iterations):
        ac.train()
        for _ in range(STEPS):
            history, critic_obs = env.history.clone(), env.critic_obs()
            base_lin_vel_body, force_body = env.targets()  # at t, before stepping
            with torch.no_grad():
                ac.update_normalizers(history, critic_obs)
                actions, log_probs, mean, std, _ = ac.act(history)
                values = ac.evaluate(critic_obs)
            next_obs, rewards, dones, time_outs = env.step(actions)
            storage.add(
                history=history,
                critic_obs=critic_obs,
                actions=actions,
                log_probs=log_probs,
                values=values,
                action_mean=mean,
                action_std=std,
                rewards=rewards,
                dones=dones,
                time_outs=time_outs,
                base_lin_vel_body=base_lin_vel_body,
                force_body=force_body,
                next_obs=next_obs,
            )
        curve.append(storage.rewards.mean().item())
        ppo.compute_returns(storage, env.critic_obs())
        stats.append(ppo.update(storage))
        storage.clear()
    return curve, stats


def test_ppo_raises_the_return_on_point_masses():
    # Seeds 0-3 go from about -1.07 to about -0.39 mean reward per step (a random
    # policy sits near -1.05); the flipped-loss run below falls to about -2.2.
    curve, stats = train()
    start, end = sum(curve[:3]) / 3, sum(curve[-3:]) / 3
    assert end > start + 0.25, curve
    # L_sup trains too: the decoder and the force head fit their targets.
    assert stats[-1]["reconstruction_loss"] < 0.25 * stats[0]["reconstruction_loss"]
    assert stats[-1]["force_loss"] < 0.5 * stats[0]["force_loss"]
    assert stats[-1]["velocity_loss"] < stats[0]["velocity_loss"]


def test_flipped_surrogate_does_not_learn(monkeypatch):
    original = ppo_module.surrogate_loss
    monkeypatch.setattr(ppo_module, "surrogate_loss", lambda *a, **k: -original(*a, **k))
    curve, _ = train()
    start, end = sum(curve[:3]) / 3, sum(curve[-3:]) / 3
    assert end < start + 0.05, curve
