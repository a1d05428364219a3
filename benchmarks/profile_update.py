"""Where stage one's PPO update spends its time: one update of the default networks on a
synthetic rollout (24 steps x 1024 robots), timed, then profiled by torch operator.

    python benchmarks/profile_update.py [THREADS]     # torch threads, default 2

Prints ``update_s=`` (the timed update), the multiply-accumulates per sample of all
linear layers, and the operator table (self CPU time).
"""

import sys
import time

import torch
from torch.profiler import ProfilerActivity, profile

from hybrid_hac.rl.ppo import PPO, RolloutStorage
from hybrid_hac.rl.train import LowLevelConfig, build_actor_critic


def main() -> None:
    torch.set_num_threads(int(sys.argv[1]) if len(sys.argv) > 1 else 2)
    torch.manual_seed(0)
    cfg = LowLevelConfig()
    ac = build_actor_critic(cfg, (71, 192, 10, 12))
    ppo = PPO(ac, cfg.ppo)
    T, N = 24, 1024
    st = RolloutStorage(T, N, (10, 71), 192, 12)
    for _ in range(T):
        h, c = torch.randn(N, 10, 71), torch.randn(N, 192)
        with torch.no_grad():
            a, lp, m, s, _ = ac.act(h)
            v = ac.evaluate(c)
        st.add(
            history=h,
            critic_obs=c,
            actions=a,
            log_probs=lp,
            values=v,
            action_mean=m,
            action_std=s,
            rewards=torch.randn(N),
            dones=torch.zeros(N, dtype=torch.bool),
            time_outs=torch.zeros(N, dtype=torch.bool),
            base_lin_vel_body=torch.randn(N, 3),
            force_body=torch.randn(N, 3),
            next_obs=torch.randn(N, 71),
        )
    ppo.compute_returns(st, torch.randn(N, 192))
    ppo.update(st)  # warm-up
    t0 = time.perf_counter()
    ppo.update(st)
    sys.stdout.write(f"update_s={time.perf_counter() - t0:.3f}\n")
    macs = sum(
        m.in_features * m.out_features for m in ac.modules() if isinstance(m, torch.nn.Linear)
    )
    sys.stdout.write(f"linear_macs_per_sample={macs}\n")
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        ppo.update(st)
    sys.stdout.write(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=12))


if __name__ == "__main__":
    main()
