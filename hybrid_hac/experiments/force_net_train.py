"""Train the proprioceptive force estimator (:mod:`hybrid_hac.estimation.proprio_force`).

Supervised, on walks of frozen low-level policies: each run is the model card's force
protocol (``model-card-force``: flat ground, random commands, persistent forces up to
50 N with a vertical share up to 0.3, re-drawn every 4 s, Table III randomization) with
its own seed, optionally with the real-actuator randomization (joint damping, Coulomb
friction, armature, IMU offset and tilt) as well. Every physics sample the robots'
sensors give (``LocomotionEnv.proprio()``) gets sensor noise and per-robot errors
(:class:`SensorNoise`) before it is reduced to the step's features, so that the
estimator does not learn from readings a robot would never give. The label is the
true external force on the trunk, trunk frame, during the step the features end with.

    python -m hybrid_hac.experiments.force_net_train --low go1_low_v2 go1_low --seeds 100 101 102 \
        --num-envs 128 --out runs/force_net [--epochs 30] [--actuator-share 0.5] \
        [--history 20] [--memory-s S] [--memory-axes xyz|z] [--one-sample-share F]

Scores on the card's own seed (8, never trained on), per low level, the same figures
as the model card (outside the 0.3 s after each change of the force: ``settled``), and
writes ``OUT/force_net.pt`` (weights, normalization, config and the training record)
and ``OUT/force_net.json``. ``--evaluate NAME`` scores a trained estimator only (on
another scenario with random forces with ``--scenario``, e.g. ``held-force``; fed one
sample per step with ``--samples-per-step 1``):

    python -m hybrid_hac.experiments.force_net_train --evaluate go1_force_net --low go1_low_v2
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from hybrid_hac.errors import InputError
from hybrid_hac.estimation.proprio_force import (
    FEATURE_DIM,
    ForceNet,
    ForceNetConfig,
    feature_slices,
    resolve_force_net,
    running_mean,
    step_features,
)

logger = logging.getLogger(__name__)

CARD_SEED = 8  # the model card's scenario seed: scored, never trained on
TERRAIN_TYPES = ("flat", "smooth_slope", "rough_slope", "stairs_up", "stairs_down", "discrete")
"""The training's six terrain types (``--terrain-seeds`` runs walk them)."""
CARD_TERRAIN = "table2-constant-terrain"
"""The card's second protocol: another force profile on the terrains."""
TERRAIN_MAX_LEVEL = 6
"""Terrain runs draw each robot's level in [0, TERRAIN_MAX_LEVEL] of 0-9."""


@dataclass(frozen=True)
class SensorNoise:
    """Errors of a robot's proprioceptive readings, per physics sample unless noted.

    Uniform in +- the amplitude. The policy's own channels take Table III's levels.

    Attributes:
        joint_pos: [rad]. joint_vel: [rad/s]. gyro: [rad/s]. gravity: the projected
        gravity's components (on the step's feature). accel: [m/s^2].
        accel_bias: [m/s^2] per robot and axis, constant over the run.
        torque: [N m]. torque_scale: per robot and joint, the reading is the torque
        times ``1 + U(-torque_scale, torque_scale)`` (a motor constant off).
    """

    joint_pos: float = 0.01
    joint_vel: float = 0.075
    gyro: float = 0.05
    gravity: float = 0.05
    accel: float = 0.3
    accel_bias: float = 0.1
    torque: float = 0.3
    torque_scale: float = 0.05


def noisy_features(proprio: dict, noise: SensorNoise, errors: dict, rng) -> np.ndarray:
    """``[N, FEATURE_DIM]`` features of one policy step's samples, with sensor errors.

    ``proprio``: ``LocomotionEnv.proprio()`` (``[N, dec, *]`` arrays). ``errors``: the
    robots' constant errors (``accel_bias`` [N, 3], ``torque_scale`` [N, 12];
    :func:`draw_errors`)."""

    def u(shape, a):
        return rng.uniform(-a, a, size=shape) if a > 0 else 0.0

    q, dq, tau = proprio["joint_pos"], proprio["joint_vel"], proprio["joint_torque"]
    gyro, acc = proprio["gyro"], proprio["accel"]
    feat = step_features(
        joint_pos=q + u(q.shape, noise.joint_pos),
        joint_vel=dq + u(dq.shape, noise.joint_vel),
        joint_torque=tau * errors["torque_scale"][:, None] + u(tau.shape, noise.torque),
        gyro=gyro + u(gyro.shape, noise.gyro),
        accel=acc + errors["accel_bias"][:, None] + u(acc.shape, noise.accel),
        quat_wxyz=proprio["quat_wxyz"],
    )
    g = feature_slices()["gravity"]
    feat[:, g] += u(feat[:, g].shape, noise.gravity)
    return feat


def draw_errors(n: int, noise: SensorNoise, rng) -> dict[str, np.ndarray]:
    """Each robot's constant sensor errors for one run."""
    return {
        "accel_bias": rng.uniform(-noise.accel_bias, noise.accel_bias, (n, 3)),
        "torque_scale": 1.0 + rng.uniform(-noise.torque_scale, noise.torque_scale, (n, 12)),
    }


class _FeatureSpy:
    """A controller wrapper that keeps each step's noisy features and true force."""

    def __init__(
        self,
        inner,
        noise: SensorNoise,
        seed: int,
        samples: int | None = None,
        one_sample_share: float = 0.0,
    ):
        self.inner = inner
        self.samples = samples  # the newest this many physics samples per step (None: all)
        self.one_sample_share = one_sample_share
        self.one: np.ndarray | None = None  # [N] robots whose features read one sample
        self.modes = getattr(inner, "modes", ())
        self.history_length = inner.history_length
        self.noise = noise
        self.rng = np.random.default_rng(seed)
        self.features: list[np.ndarray] = []
        self.force: list[np.ndarray] = []
        self.velocity: list[np.ndarray] = []  # true, trunk frame, at the step's end
        self.head_velocity: list[np.ndarray] = []  # the policy head's estimate of it
        self.errors: dict | None = None

    def reset(self, env) -> None:
        self.inner.reset(env)
        self.errors = draw_errors(env.num_envs, self.noise, self.rng)
        self.one = self.rng.uniform(size=env.num_envs) < self.one_sample_share

    def act(self, obs, env):
        if self.features:  # the samples of the step just taken
            p = env.proprio()
            if self.samples is not None:
                p = {k: v[:, -self.samples :] for k, v in p.items()}
            feat = noisy_features(p, self.noise, self.errors, self.rng)
            if self.one.any():  # these robots' driver gives the last sample alone
                last = {k: v[:, -1:] for k, v in p.items()}
                one = noisy_features(last, self.noise, self.errors, self.rng)
                feat[self.one] = one[self.one]
        else:
            feat = np.zeros((env.num_envs, FEATURE_DIM), np.float32)
        self.features.append(feat)
        self.force.append(np.asarray(obs["force_body"], dtype=np.float32).copy())
        self.velocity.append(np.asarray(obs["base_lin_vel_body"], dtype=np.float32).copy())
        actions, info = self.inner.act(obs, env)
        head = info.get("velocity_learned_body")
        if head is None:
            head = np.full((env.num_envs, 3), np.nan)
        self.head_velocity.append(np.asarray(head, dtype=np.float32).copy())
        return actions, info


def collect(
    low: str,
    seed: int,
    num_envs: int,
    actuator: bool = False,
    noise: SensorNoise | None = None,
    episode_length: float | None = None,
    scenario: str = "model-card-force",
    terrain: bool = False,
    samples_per_step: int | None = None,
    one_sample_share: float = 0.0,
    require_forces: bool = True,
) -> dict[str, np.ndarray]:
    """One run of the force protocol (or another scenario with random forces) with
    ``low`` walking; with ``terrain``, on the training terrain mix instead of its ground
    (:data:`TERRAIN_TYPES`, a level in 0-:data:`TERRAIN_MAX_LEVEL` drawn per robot);
    ``samples_per_step``: the features of only the newest so many physics samples of
    each step (1: a driver at the policy rate), default all of them;
    ``one_sample_share``: the share of the robots whose features read the last sample
    alone (the rest all of them), so that one estimator serves both kinds of driver;
    ``require_forces=False``: a scenario without random forces is walked as well (every
    step of a robot alive is scored).

    Returns ``features`` [T, N, FEATURE_DIM], ``force`` [T, N, 3] (trunk frame, the
    step the features end with) [N], ``force_world`` [T, N, 3] (for the settled mask),
    ``velocity`` [T, N, 3] (the trunk's true linear velocity at the end of that step,
    trunk frame [m/s]) and ``head_velocity`` (the policy's velocity head's estimate of
    it), ``ok`` [T, N] (robot alive, disturbances started), ``dt`` (policy period [s]).
    """
    from hybrid_hac.eval.controllers import make_controller
    from hybrid_hac.eval.runner import record_controller
    from hybrid_hac.eval.scenario import load_scenario, scenario_env_config

    sc = load_scenario(scenario)
    if sc.disturbances.random is None and require_forces:
        raise ValueError(f"scenario {scenario!r}: expected random disturbances (forces)")
    sc = dataclasses.replace(sc, seed=int(seed))
    if terrain:
        ground = dataclasses.replace(
            sc.terrain, types=TERRAIN_TYPES, level=None, max_level=TERRAIN_MAX_LEVEL, size=10.0
        )
        sc = dataclasses.replace(sc, terrain=ground)
    if episode_length is not None:
        sc = dataclasses.replace(sc, episode_length=float(episode_length))
    cfg = scenario_env_config(sc, num_envs)
    if actuator:
        dr = cfg.domain_rand
        act = dataclasses.replace(dr.actuator, enabled=True)
        cfg = dataclasses.replace(cfg, domain_rand=dataclasses.replace(dr, actuator=act))
    spy = _FeatureSpy(
        make_controller("hac-low", sc, low=low),
        noise or SensorNoise(),
        seed,
        samples_per_step,
        one_sample_share,
    )
    rec = record_controller(sc, spy, num_envs, env_config=cfg)
    T = len(rec.time)
    start = 0.0 if sc.disturbances.random is None else sc.disturbances.random.start
    ok = rec.valid & ~rec.failures & (rec.time >= start)[:, None]
    return {
        "features": np.stack(spy.features[:T]),
        "force": np.stack(spy.force[:T]),
        "velocity": np.stack(spy.velocity[:T]),
        "head_velocity": np.stack(spy.head_velocity[:T]),
        "force_world": np.asarray(rec.force_world, np.float32),
        "ok": ok,
        "dt": float(rec.time[0]),
    }


def window_index(ok: np.ndarray, history: int) -> tuple[np.ndarray, np.ndarray]:
    """``(t, n)`` of the samples whose whole window lies in the scored part of the run."""
    good = ok.copy()
    good[: history - 1] = False
    t, n = np.nonzero(good)
    return t, n


def windows(features: np.ndarray, t: np.ndarray, n: np.ndarray, history: int) -> np.ndarray:
    """``[len(t), history, FEATURE_DIM]`` feature windows ending at step ``t`` of robot ``n``."""
    steps = t[:, None] + np.arange(-history + 1, 1)[None]
    return features[steps, n[:, None]]


def memory_of(run: dict, config: ForceNetConfig) -> np.ndarray | None:
    """``[T, N, FEATURE_DIM]`` the memory input of every step of ``run``, or None for a
    net without a memory. Row 0 of a collected run is a placeholder (no samples before
    the first step; never scored): each robot's running mean starts at row 1, the first
    step's samples, as a deployed estimator's starts at its first update after a reset.

    Raises:
        InputError: a feature that is not finite (the mean would carry it on).
    """
    if config.memory_s <= 0:
        return None
    f = run["features"]
    if not np.isfinite(f[1:]).all():
        raise InputError("features: a run holds NaN or inf; the memory would carry it")
    out = np.full(f.shape, np.nan, np.float32)
    out[1:] = running_mean(f[1:], config.memory_steps)
    return out


def fit(
    runs: list[dict],
    config: ForceNetConfig,
    epochs: int = 30,
    seed: int = 0,
    batch: int = 4096,
    lr: float = 1e-3,
    writer=None,
) -> ForceNet:
    """A :class:`ForceNet` fitted on ``runs`` (:func:`collect`'s): Adam, cosine schedule,
    squared error of force / force_scale. The layers run in bfloat16 where the CPU
    multiplies it in hardware (:func:`~hybrid_hac.rl.ppo.cpu_has_fast_bf16`; weights,
    Adam and the loss stay float32), as the policies' update does. ``writer``: a
    TensorBoard ``SummaryWriter`` that gets each epoch's training RMSE [N]
    (``force_net/train_rmse``)."""
    from hybrid_hac.rl.ppo import cpu_has_fast_bf16

    bf16 = cpu_has_fast_bf16()
    torch.manual_seed(seed)
    H = config.history
    idx = [window_index(r["ok"], H) for r in runs]
    net = ForceNet(config)
    mems = [memory_of(r, config) for r in runs]
    pairs = list(zip(runs, idx, mems, strict=True))
    sample = np.concatenate([windows(r["features"], t[::7], n[::7], H) for r, (t, n), _ in pairs])
    sample_mem = None
    if config.memory_s > 0:
        sample_mem = np.concatenate([m[t[::7], n[::7]] for _, (t, n), m in pairs])
    net.set_normalization(sample, sample_mem)
    sizes = np.array([len(t) for t, _ in idx])
    total = int(sizes.sum())
    run_of = np.repeat(np.arange(len(runs)), sizes)
    row_of = np.concatenate([np.arange(s) for s in sizes])
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    steps = epochs * -(-total // batch)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    rng = np.random.default_rng(seed)
    net.train()
    for epoch in range(epochs):
        perm = rng.permutation(total)
        loss_sum = 0.0
        for b in range(0, total, batch):
            sel = perm[b : b + batch]
            xs, ms, ys = [], [], []
            for k in np.unique(run_of[sel]):
                rows = row_of[sel[run_of[sel] == k]]
                t, n = idx[k][0][rows], idx[k][1][rows]
                xs.append(windows(runs[k]["features"], t, n, H))
                if mems[k] is not None:
                    ms.append(mems[k][t, n])
                ys.append(runs[k]["force"][t, n])
            x = torch.from_numpy(np.concatenate(xs))
            m = torch.from_numpy(np.concatenate(ms)) if ms else None
            y = torch.from_numpy(np.concatenate(ys)) / config.force_scale
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                pred = net(x, m).float() / config.force_scale
            loss = ((pred - y) ** 2).sum(-1).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            loss_sum += loss.item() * len(sel)
        logger.info("epoch %d: loss %.4f", epoch + 1, loss_sum / total)
        if writer is not None:  # the 3-D RMSE of the epoch's batches [N]
            rmse = config.force_scale * (loss_sum / total) ** 0.5
            writer.add_scalar("force_net/train_rmse", rmse, epoch + 1)
    return net.eval()


@torch.no_grad()
def predict(net: ForceNet, run: dict) -> np.ndarray:
    """``[T, N, 3]`` estimates [N] (NaN where the window is not scored)."""
    H = net.config.history
    t, n = window_index(run["ok"], H)
    mem = memory_of(run, net.config)
    out = np.full(run["force"].shape, np.nan, np.float32)
    for b in range(0, len(t), 16384):
        tb, nb = t[b : b + 16384], n[b : b + 16384]
        x = torch.from_numpy(windows(run["features"], tb, nb, H))
        m = None if mem is None else torch.from_numpy(mem[tb, nb])
        out[tb, nb] = net(x, m).numpy()
    return out


def score(net: ForceNet, run: dict) -> dict[str, dict[str, float]]:
    """The model card's force figures of ``net`` on ``run``: ``all`` steps and
    ``settled`` (outside the 0.3 s after each change of the true force)."""
    from hybrid_hac.eval import metrics as M

    est = predict(net, run)
    ok = run["ok"] & np.isfinite(est).all(-1)
    settled = ok & M.settled_mask(run["force_world"], run["dt"])
    return {
        "all": M.estimation_rmse(est, run["force"], ok),
        "settled": M.estimation_rmse(est, run["force"], settled),
    }


def evaluate(
    net: ForceNet,
    lows: list[str],
    num_envs: int,
    episode_length: float | None = None,
    scenario: str | None = None,
    samples_per_step: int | None = None,
) -> dict[str, dict]:
    """``net``'s figures (:func:`score`) on the card's seed for each low level, on the
    card's robots and with the real-actuator randomization as well; with
    ``scenario``, on that scenario (its own seed) instead; ``samples_per_step``: as
    :func:`collect`'s (1: a driver at the policy rate)."""
    scores = {}
    for low in lows:
        for actuator in (False, True):
            if scenario is None:
                run = collect(
                    low, CARD_SEED, num_envs, actuator, None, episode_length,
                    samples_per_step=samples_per_step,
                )  # fmt: skip
            else:
                from hybrid_hac.eval.scenario import load_scenario

                seed = load_scenario(scenario).seed
                run = collect(
                    low, seed, num_envs, actuator, None, episode_length, scenario,
                    samples_per_step=samples_per_step,
                )  # fmt: skip
            key = f"{low}{' +actuator' if actuator else ''}"
            scores[key] = score(net, run)
            s = scores[key]["settled"]
            logger.info(
                "%s settled: horizontal %.2f, 3-D %.2f, MAE x/y/z %.2f/%.2f/%.2f N",
                key, s["rmse_xy"], s["rmse"], s["mae_x"], s["mae_y"], s["mae_z"],
            )  # fmt: skip
    return scores


def report_table(scores: dict[str, dict]) -> str:
    """A markdown table of :func:`evaluate`'s figures [N]."""
    lines = [
        "| low level walking | steps | horizontal RMSE | 3-D RMSE | MAE x | MAE y | MAE z |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for key, sc in scores.items():
        for part in ("settled", "all"):
            r = sc[part]
            lines.append(
                f"| {key} | {part} | {r['rmse_xy']:.2f} | {r['rmse']:.2f} | {r['mae_x']:.2f} "
                f"| {r['mae_y']:.2f} | {r['mae_z']:.2f} |"
            )
    return "\n".join(lines)


def report(scores: dict[str, dict]) -> None:
    """:func:`report_table`, then the last line ``force_net force_hrmse=X
    force_rmse=Y mae_x= mae_y= mae_z=`` (settled, the first low level, card robots)."""
    print(report_table(scores))
    first = next(iter(scores.values()))["settled"]
    print(
        f"force_net force_hrmse={first['rmse_xy']:.2f} force_rmse={first['rmse']:.2f} "
        f"mae_x={first['mae_x']:.2f} mae_y={first['mae_y']:.2f} mae_z={first['mae_z']:.2f}"
    )


def card_body(
    name: str, meta: dict, scores: dict[str, dict], command: str, terrain: dict | None = None
) -> str:
    """The model card's generated block: the training record and the figures (on the
    card's protocol; with ``terrain``, those on :data:`CARD_TERRAIN` too)."""
    keys = ("version", "training_samples", "epochs", "runs", "collect_s", "fit_s", "code_version")
    rec = [
        f"- {k}: {meta[k]:.0f}" if isinstance(meta[k], float) else f"- {k}: {meta[k]}"
        for k in keys
        if k in meta
    ]
    if meta.get("config"):
        rec.append(f"- config: {meta['config']}")
    return (
        f"## Training record\n\n- checkpoint: {name}\n" + "\n".join(rec) + "\n\n"
        f"## Evaluation\n\n`{command}` (the model card's force protocol on its seed "
        f"{CARD_SEED}, never trained on; settled: outside the 0.3 s after each change of the "
        "true force; the published estimator's MAE: 3.00 / 2.57 / 6.24 N)\n\n"
        + report_table(scores)
        + "\n"
        + (
            ""
            if terrain is None
            else f"\nOn `{CARD_TERRAIN}` (Table II's constant forces, re-drawn every 3 s, on the "
            "six training terrains at level 4; its own seed, never trained on):\n\n"
            + report_table(terrain)
            + "\n"
        )
    )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--low", nargs="+", default=["go1_low_v2", "go1_low"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[100, 101, 102])
    ap.add_argument(
        "--terrain-seeds",
        type=int,
        nargs="*",
        default=[],
        help="also, per low level, a run on the terrain mix for each of these seeds",
    )
    ap.add_argument("--num-envs", type=int, default=128)
    ap.add_argument(
        "--one-sample-share",
        type=float,
        default=0.0,
        help="share of the training robots whose features read one sample per step",
    )
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--history", type=int, default=ForceNetConfig.history)
    ap.add_argument(
        "--memory-s",
        type=float,
        default=ForceNetConfig.memory_s,
        help="[s] horizon of the features' running mean the net reads (0: none)",
    )
    ap.add_argument(
        "--memory-axes",
        default=ForceNetConfig.memory_axes,
        choices=["xyz", "z"],
        help="the outputs that read the memory (z: the vertical force's own head)",
    )
    ap.add_argument("--hidden", type=int, nargs="+", default=list(ForceNetConfig.hidden))
    ap.add_argument(
        "--actuator-share",
        type=float,
        default=0.5,
        help="share of the training runs with the real-actuator randomization as well",
    )
    ap.add_argument("--episode-length", type=float, default=None, help="[s] (default 20)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads of the fit")
    ap.add_argument("--card", help="with --evaluate: write the figures into this model card")
    ap.add_argument(
        "--scenario",
        help="with --evaluate: score on this scenario (random forces; its own seed) instead "
        "of the card's protocol, e.g. table2-constant-terrain",
    )
    ap.add_argument(
        "--samples-per-step",
        type=int,
        default=None,
        help="with --evaluate: the features of only the newest so many samples of each step "
        "(1: a driver at the policy rate; default all four)",
    )
    ap.add_argument("--out", default="runs/force_net")
    ap.add_argument("--name", default="go1_force_net")
    ap.add_argument("--version", default="1.0.0")
    ap.add_argument(
        "--evaluate",
        metavar="NAME_OR_PATH",
        help="only score this estimator (shipped name or file) on the card's seed",
    )
    args = ap.parse_args(argv)
    if args.card and (args.scenario or args.samples_per_step):
        ap.error(
            "--card: the card's figures are the card's protocol; "
            "drop --scenario and --samples-per-step"
        )
    if args.seeds and CARD_SEED in args.seeds:
        ap.error(f"--seeds: {CARD_SEED} is the scored seed; train on others")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    torch.set_num_threads(args.threads)
    if args.evaluate:
        net, meta = ForceNet.load(resolve_force_net(args.evaluate))
        scores = evaluate(
            net, args.low, args.num_envs, args.episode_length, args.scenario,
            args.samples_per_step,
        )  # fmt: skip
        report(scores)
        if args.card:
            from hybrid_hac.experiments.model_card import write_card

            meta["config"] = dataclasses.asdict(net.config)
            command = (
                f"python -m hybrid_hac.experiments.force_net_train --evaluate {args.evaluate} "
                f"--low {' '.join(args.low)} --num-envs {args.num_envs} --card {args.card}"
            )
            terrain = evaluate(net, args.low, args.num_envs, args.episode_length, CARD_TERRAIN)
            body = card_body(str(args.evaluate), meta, scores, command, terrain)
            write_card(Path(args.card), f"# Model card: `{args.evaluate}`", body)
        return
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    runs, plan = [], []
    k = 0
    walks = [(seed, False) for seed in args.seeds] + [(s, True) for s in args.terrain_seeds]
    for low in args.low:
        for seed, terrain in walks:
            actuator = (
                (k % 2 == 1)
                if args.actuator_share == 0.5
                else (np.random.default_rng(seed).uniform() < args.actuator_share)
            )
            k += 1
            runs.append(
                collect(
                    low,
                    seed,
                    args.num_envs,
                    actuator,
                    None,
                    args.episode_length,
                    terrain=terrain,
                    one_sample_share=args.one_sample_share,
                )
            )
            plan.append({"low": low, "seed": seed, "actuator": bool(actuator)})
            if terrain:
                plan[-1]["terrain"] = True
            logger.info("collected %s", plan[-1])
    t_collect = time.perf_counter() - t0
    cfg = ForceNetConfig(
        history=args.history,
        hidden=tuple(args.hidden),
        memory_s=args.memory_s,
        memory_axes=args.memory_axes,
    )
    samples = int(sum(window_index(r["ok"], cfg.history)[0].size for r in runs))
    t0 = time.perf_counter()
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(out / "tb"))
    net = fit(runs, cfg, epochs=args.epochs, writer=writer)
    t_fit = time.perf_counter() - t0
    del runs
    scores = evaluate(net, args.low, args.num_envs, args.episode_length)
    for key, sc in scores.items():  # the held-out figures, settled [N]
        for fig in ("rmse_xy", "rmse", "mae_x", "mae_y", "mae_z"):
            writer.add_scalar(f"force_net_heldout/{key}/{fig}", sc["settled"][fig], args.epochs)
    writer.close()
    meta = {
        "name": args.name,
        "version": args.version,
        "runs": plan,
        "num_envs": args.num_envs,
        "training_samples": samples,
        "epochs": args.epochs,
        "collect_s": t_collect,
        "fit_s": t_fit,
        "noise": dataclasses.asdict(SensorNoise()),
        "config": dataclasses.asdict(cfg),
        "one_sample_share": args.one_sample_share,
        "scores": scores,
    }
    try:
        from hybrid_hac import __version__ as code_version
    except ImportError:  # pragma: no cover
        code_version = "unknown"
    meta["code_version"] = code_version
    net.save(out / "force_net.pt", meta)
    (out / "force_net.json").write_text(json.dumps(meta, indent=2))
    report(scores)


if __name__ == "__main__":
    main()
