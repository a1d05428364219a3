"""How well CAN a force head read the external force from the low level's 10-step history?

The model card's force figure (the learned head's RMSE under the ``model-card-force``
protocol: persistent forces up to 50 N, a vertical share up to 0.3, re-drawn every 4 s,
the training's noise and domain randomization) misses its 5 N target by a wide margin
(12 N). This probe asks whether that is the head's training or the information in its
input: it records the policy's own input (the observation history, ``[H, D]``) and the
true trunk-frame force while the shipped policy walks that protocol, fits estimators
from the history alone on other runs (``--train-seeds``, the scenario with only ``seed``
changed) and scores them, beside the policy's head, on another (the card's seed):

* ``head``: the policy's force head (what the card reports);
* ``ridge``: ridge regression on the flattened, standardized history (closed form);
* ``mlp``: an MLP trained offline with Adam on the same input (``--hidden``), i.e. the
  encoder and head's job with the supervised loss alone and far more passes over the
  data than PPO gives it;
* with ``--gru``: ``gru``, a recurrent estimator over the whole episode (a GRU on each
  step's observation o_t, its state carried from the episode's start: memory of
  seconds, not of the window), and ``gru_torque``, the same reading the motors' torques
  as well;
* with ``--imu``: ``mlp_torque_accel`` (and with ``--gru`` ``gru_torque_accel``), the
  torque estimators also reading the accelerometer (the trunk's specific force, each
  policy step's mean): the momentum-balance terms a model-based observer uses.

Per estimator: RMSE (norm of the 3D error) on the scored samples, per trunk axis, over
the horizontal axes alone, and by the time since the last re-draw. If an offline fit
from the same input does much better than the head, the head is under-trained; if not,
the figure is bounded by what the history carries (e.g. a vertical push against the
trunk-mass randomization, the first steps after a re-draw).

    python -m hybrid_hac.experiments.force_probe --low go1_low --num-envs 256 \
        [--train-seeds 100 ...]
        [--nominal] [--epochs 30] [--hidden 512 256 128] [--gru] [--json FILE]

``--nominal`` runs the protocol on the nominal robot (no domain randomization): what the
randomized parameters cost the estimate.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import numpy as np
import torch
from torch import nn

from hybrid_hac.eval.controllers import make_controller
from hybrid_hac.eval.runner import record_controller
from hybrid_hac.eval.scenario import load_scenario
from hybrid_hac.experiments.force_diagnosis import _rmse  # norm-of-the-3D-error RMSE, defined once

SINCE_BINS = ((0.0, 0.2), (0.2, 0.5), (0.5, 1.0), (1.0, 4.0))  # [s] after a re-draw
FORCE_SCALE = 20.0  # [N]: the fits learn force / FORCE_SCALE, O(1) targets


class _HistorySpy:
    """A controller wrapper that keeps every step's history and force label.

    ``history_length``: the history kept (the environment is built with it); the
    wrapped policy is given its own H, the newest entries.
    """

    def __init__(self, inner, history_length: int):
        self.inner = inner
        self.modes = getattr(inner, "modes", ())
        self.keep = history_length
        self.history_length = max(history_length, inner.history_length)
        self.history: list[np.ndarray] = []  # per step [N, H, D] float32
        self.force: list[np.ndarray] = []  # per step [N, 3] trunk frame [N]
        self.torque: list[np.ndarray] = []  # per step [N, 12] motor torque [N m]
        self.accel: list[np.ndarray] = []  # per step [N, 3] IMU specific force [m/s^2]
        self.params: list[np.ndarray] = []  # per step [N, P] the robot's d_t (privileged)

    def reset(self, env) -> None:
        self.inner.reset(_HistoryView(env, self.inner.history_length))

    def act(self, obs, env):
        h = np.asarray(obs["history"], dtype=np.float32)
        self.history.append(h[:, -self.keep :].copy())
        self.force.append(np.asarray(obs["force_body"], dtype=np.float32).copy())
        # what the motors report over the last physics step (a Go1's tau_est); zeros
        # before the first step
        p = env.proprio() if self.history[1:] else None
        tau = p["motor_torque"][:, -1] if p else np.zeros((h.shape[0], 12))
        self.torque.append(np.asarray(tau, dtype=np.float32).copy())
        # the accelerometer averaged over the policy step (trunk frame; standing: +g up)
        acc = p["accel"].mean(axis=1) if p else np.tile([0.0, 0.0, 9.81], (h.shape[0], 1))
        self.accel.append(np.asarray(acc, dtype=np.float32).copy())
        self.params.append(np.asarray(obs["critic"][:, _params_slice(env)], dtype=np.float32))
        own = dict(obs, history=h[:, -self.inner.history_length :])
        return self.inner.act(own, _HistoryView(env, self.inner.history_length))


def _params_slice(env) -> slice:
    """Where the environment properties (``env_params``, then ``actuator_params`` when
    present) lie in ``env``'s privileged observation."""
    lay = env.critic_obs_layout
    parts = [lay.slice(p) for p in ("env_params", "actuator_params") if p in lay.names]
    return slice(parts[0].start, parts[-1].stop)


class _HistoryView:
    """The environment as a policy of history ``h`` sees it (its history length)."""

    def __init__(self, env, h: int):
        self._env, self.history_length = env, h

    def __getattr__(self, name):
        return getattr(self._env, name)


def collect(sc, low: str, num_envs: int, history: int = 10) -> dict[str, np.ndarray]:
    """Scored samples of one run: ``x`` [S, H*D] (H = ``history``), ``tau`` [S, 10*12]
    (the motors' torque over the last 10 policy steps, oldest first), ``acc`` [S, 10*3]
    (the IMU's specific force, trunk frame, each policy step's mean), ``f`` [S, 3],
    ``head`` [S, 3], ``since`` [S] (time since the last re-draw [s]), ``params`` [S, P]
    (the robot's randomized properties, :data:`~hybrid_hac.policy.layouts.PRIVILEGED_PARAMS`
    then, with actuator randomization, :data:`~hybrid_hac.policy.layouts.ACTUATOR_PARAMS`);
    ``seq``: the episode per robot (``x`` [T, N, D] each step's o_t, ``tau`` [T, N, 12],
    ``acc`` [T, N, 3],
    ``f`` [T, N, 3], ``ok`` [T, N] the scored steps; the flat arrays are ``[ok]`` of
    these, in the same order)."""
    spy = _HistorySpy(make_controller("hac-low", sc, low=low), history)
    rec = record_controller(sc, spy, num_envs=num_envs)
    rnd = sc.disturbances.random
    ok = rec.valid & ~rec.failures & (rec.time >= rnd.start)[:, None]  # [T, N]
    hist = np.stack(spy.history[: len(rec.time)])  # [T, N, H, D]
    since = ((rec.time - rnd.start) % rnd.period)[:, None] * np.ones(ok.shape)
    tau = np.stack(spy.torque[: len(rec.time)])  # [T, N, 12]
    tau = np.concatenate([np.repeat(tau[:1], 9, axis=0), tau])  # the first step repeated
    windows = np.lib.stride_tricks.sliding_window_view(tau, 10, axis=0)  # [T, N, 12, 10]
    acc = np.stack(spy.accel[: len(rec.time)])  # [T, N, 3]
    acc = np.concatenate([np.repeat(acc[:1], 9, axis=0), acc])
    acc_windows = np.lib.stride_tricks.sliding_window_view(acc, 10, axis=0)  # [T, N, 3, 10]
    force = np.stack(spy.force[: len(rec.time)])  # [T, N, 3]
    seq = {"x": hist[:, :, -1], "tau": tau[9:], "acc": acc[9:], "f": force, "ok": ok}
    return {
        "seq": seq,
        "x": hist[ok].reshape(int(ok.sum()), -1),
        "tau": windows.transpose(0, 1, 3, 2)[ok].reshape(int(ok.sum()), -1),
        "acc": acc_windows.transpose(0, 1, 3, 2)[ok].reshape(int(ok.sum()), -1),
        "f": force[ok],
        "head": rec.est["force_learned_body"][ok],
        "since": since[ok],
        "params": np.stack(spy.params[: len(rec.time)])[ok],
    }


def scores(pred: np.ndarray, data: dict) -> dict:
    e = pred - data["f"]
    out = {
        "rmse": _rmse(e),
        "rmse_horizontal": _rmse(e[:, :2]),
        "rmse_axis": [float(np.sqrt(np.mean(e[:, k] ** 2))) for k in range(3)],
        "by_since": {},
    }
    for lo, hi in SINCE_BINS:
        m = (data["since"] >= lo) & (data["since"] < hi)
        out["by_since"][f"{lo:g}-{hi:g} s"] = {"share": float(m.mean()), "rmse": _rmse(e[m])}
    return out


def fit_ridge(train: dict, lam: float) -> callable:
    mu, sd = train["x"].mean(0), train["x"].std(0) + 1e-6
    xs = np.hstack([(train["x"] - mu) / sd, np.ones((len(train["x"]), 1))])
    a = xs.T @ xs + lam * np.eye(xs.shape[1])
    w = np.linalg.solve(a, xs.T @ train["f"])

    def predict(x: np.ndarray) -> np.ndarray:
        return np.hstack([(x - mu) / sd, np.ones((len(x), 1))]) @ w

    return predict


def _last(x: np.ndarray, steps: int, obs_dim: int) -> np.ndarray:
    """The newest ``steps`` entries of flattened histories ``[S, H * obs_dim]``."""
    return x[:, -steps * obs_dim :]


def fit_mlp(
    train: dict, hidden: list[int], epochs: int, seed: int, conv: dict | None = None
) -> callable:
    """An offline estimator on the standardized history: an MLP over the flattened
    history, or with ``conv`` (``{"history": H, "obs_dim": D, **sizes}``) the policy's
    temporal-convolution encoder (:class:`~hybrid_hac.policy.networks.TemporalConvEncoder`)
    followed by ``hidden``."""
    torch.manual_seed(seed)
    mu, sd = train["x"].mean(0), train["x"].std(0) + 1e-6
    x = torch.from_numpy(((train["x"] - mu) / sd).astype(np.float32))
    y = torch.from_numpy(train["f"].astype(np.float32)) / FORCE_SCALE
    if conv is None:
        layers, n_in = [], x.shape[1]
        for h in hidden:
            layers += [nn.Linear(n_in, h), nn.ELU()]
            n_in = h
        net = nn.Sequential(*layers, nn.Linear(n_in, 3))
    else:
        from hybrid_hac.policy.networks import TemporalConvEncoder

        h, d = conv["history"], conv["obs_dim"]
        enc = TemporalConvEncoder(
            d, h, conv["embed"], conv["channels"], conv["kernels"], conv["strides"], hidden, 3
        )
        net = nn.Sequential(nn.Unflatten(1, (h, d)), enc)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    steps = epochs * (len(x) // 4096 + 1)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    g = torch.Generator().manual_seed(seed)
    for _ in range(epochs):
        perm = torch.randperm(len(x), generator=g)
        for i in range(0, len(x), 4096):
            idx = perm[i : i + 4096]
            loss = ((net(x[idx]) - y[idx]) ** 2).sum(-1).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()

    def predict(xn: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            z = torch.from_numpy(((xn - mu) / sd).astype(np.float32))
            return (net(z) * FORCE_SCALE).numpy()

    return predict


class _GRUEstimator(nn.Module):
    """o_t (standardized) -> 128 (ELU) -> GRU(128) -> 64 (ELU) -> force / FORCE_SCALE."""

    def __init__(self, obs_dim: int, hidden: int = 128):
        super().__init__()
        self.inp = nn.Sequential(nn.Linear(obs_dim, 128), nn.ELU())
        self.gru = nn.GRU(128, hidden)
        self.out = nn.Sequential(nn.Linear(hidden, 64), nn.ELU(), nn.Linear(64, 3))

    def forward(self, x: torch.Tensor, h: torch.Tensor | None = None):
        y, h = self.gru(self.inp(x), h)
        return self.out(y), h


def fit_gru(
    train: list[dict],
    epochs: int,
    seed: int,
    torque: bool = False,
    chunk: int = 100,
    accel: bool = False,
) -> callable:
    """A recurrent estimator fitted on episodes (``collect``'s ``seq``): truncated
    back-propagation through time over ``chunk`` steps, the state carried across chunks
    from the episode's start, the loss on the scored steps, 32 robots per batch, Adam
    with a cosine schedule. ``torque`` / ``accel``: each step's input also has the motors'
    torques / the accelerometer. Returns ``predict(seq) -> [S, 3]``, the ``[ok]`` steps."""
    torch.manual_seed(seed)

    def inputs(q: dict) -> np.ndarray:
        parts = [q["x"]] + ([q["tau"]] if torque else []) + ([q["acc"]] if accel else [])
        return np.concatenate(parts, -1)

    x = np.concatenate([inputs(q) for q in train], 1).astype(np.float32)  # [T, N, D]
    f = np.concatenate([q["f"] for q in train], 1).astype(np.float32)
    ok = np.concatenate([q["ok"] for q in train], 1)
    flat = x.reshape(-1, x.shape[-1])  # every step (the state is built on all of them)
    mu, sd = flat.mean(0), flat.std(0) + 1e-6
    xt = torch.from_numpy((x - mu) / sd)
    ft = torch.from_numpy(f / FORCE_SCALE)
    mt = torch.from_numpy(ok.astype(np.float32))
    net = _GRUEstimator(x.shape[-1])
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    n_t, n = xt.shape[:2]
    batches = -(-n // 32) * -(-n_t // chunk)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, epochs * batches)
    g = torch.Generator().manual_seed(seed)
    for _ in range(epochs):
        perm = torch.randperm(n, generator=g)
        for b in range(0, n, 32):
            idx, h = perm[b : b + 32], None
            for c in range(0, n_t, chunk):
                m = mt[c : c + chunk, idx]
                p, h = net(xt[c : c + chunk, idx], h)
                h = h.detach()
                loss = (((p - ft[c : c + chunk, idx]) ** 2).sum(-1) * m).sum() / m.sum().clamp(
                    min=1.0
                )
                opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(net.parameters(), 1.0)
                opt.step()
                sched.step()

    def predict(q: dict) -> np.ndarray:
        with torch.no_grad():
            p, _ = net(torch.from_numpy(((inputs(q) - mu) / sd).astype(np.float32)))
        return (p.numpy() * FORCE_SCALE)[q["ok"]]

    return predict


def _param_names(data: dict) -> tuple[str, ...]:
    from hybrid_hac.policy.layouts import ACTUATOR_PARAMS, PRIVILEGED_PARAMS

    names = PRIVILEGED_PARAMS + ACTUATOR_PARAMS
    return names[: data["params"].shape[1]]


def permutation_importance(predict, x: np.ndarray, data: dict, names, seed: int = 0) -> dict:
    """The error of ``predict`` on ``[x, params]`` with each property's column shuffled
    across the scored samples (the others kept): how much of what the true properties
    give rests on each one. ``{name: {"rmse", "rmse_horizontal", "z"}}`` [N]."""
    rng = np.random.default_rng(seed)
    out = {}
    for j, name in enumerate(names):
        p = data["params"].copy()
        p[:, j] = rng.permutation(p[:, j])
        s = scores(predict(np.hstack([x, p])), data)
        out[name] = {"rmse": s["rmse"], "rmse_horizontal": s["rmse_horizontal"]}
        out[name]["z"] = s["rmse_axis"][2]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--low", default="go1_low")
    ap.add_argument("--num-envs", type=int, default=256)
    ap.add_argument(
        "--train-seeds",
        type=int,
        nargs="+",
        default=[100],
        help="scenario seeds of the runs the fits learn from (one run per seed)",
    )
    ap.add_argument(
        "--nominal",
        action="store_true",
        help="the protocol on the nominal robot (no domain randomization) in every run",
    )
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--hidden", type=int, nargs="+", default=[512, 256, 128])
    ap.add_argument("--ridge", type=float, default=10.0, help="ridge penalty (standardized)")
    ap.add_argument(
        "--history",
        type=int,
        default=10,
        help="history kept (steps); above the policy's own 10 the fits also read the "
        "longer history: an MLP over it (mlp_H) and a temporal-convolution encoder (conv_H)",
    )
    ap.add_argument(
        "--conv",
        type=int,
        nargs=2,
        default=[16, 16],
        metavar=("EMBED", "CHANNELS"),
        help="the conv_H fit's per-step embedding and channels (kernels 8/5/5, strides 4/1/1)",
    )
    ap.add_argument(
        "--params",
        action="store_true",
        help="also fit an MLP that reads the robot's true randomized properties beside the "
        "10-step history (mlp_params: what knowing the robot would give) and score each "
        "property by permutation (the error when its column is shuffled across robots)",
    )
    ap.add_argument(
        "--gru",
        action="store_true",
        help="also fit the recurrent estimators over whole episodes (gru, gru_torque)",
    )
    ap.add_argument(
        "--imu",
        action="store_true",
        help="also fit estimators that read the accelerometer beside the motors' torques "
        "(mlp_torque_accel over 10 steps; with --gru, gru_torque_accel)",
    )
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    sc = load_scenario("model-card-force")
    if args.nominal:
        sc = dataclasses.replace(sc, randomization=False)
    t0 = time.perf_counter()
    H = args.history
    test = collect(sc, args.low, args.num_envs, H)
    runs = [
        collect(dataclasses.replace(sc, seed=s), args.low, args.num_envs, H)
        for s in args.train_seeds
    ]
    train_seqs = [r.pop("seq") for r in runs]
    test_seq = test.pop("seq")
    train = {k: np.concatenate([r[k] for r in runs]) for k in runs[0]}
    del runs
    t_collect = time.perf_counter() - t0
    t0 = time.perf_counter()
    d = test["x"].shape[1] // H
    short = {k: (_last(v, 10, d) if k == "x" else v) for k, v in train.items()}
    x_short = _last(test["x"], 10, d)
    fits = {
        "head": (lambda x: test["head"], x_short),
        "ridge": (fit_ridge(short, args.ridge), x_short),
        "mlp": (fit_mlp(short, args.hidden, args.epochs, seed=0), x_short),
    }
    with_tau = {**short, "x": np.hstack([short["x"], train["tau"]])}
    x_tau = np.hstack([x_short, test["tau"]])
    fits["mlp_torque"] = (fit_mlp(with_tau, args.hidden, args.epochs, seed=0), x_tau)
    if args.imu:
        with_acc = {**short, "x": np.hstack([short["x"], train["tau"], train["acc"]])}
        x_acc = np.hstack([x_short, test["tau"], test["acc"]])
        f_a = fit_mlp(with_acc, args.hidden, args.epochs, seed=0)
        fits["mlp_torque_accel"] = (f_a, x_acc)
    if H > 10:
        fits[f"mlp_{H}"] = (fit_mlp(train, args.hidden, args.epochs, seed=0), test["x"])
        e, c = args.conv
        conv = {"history": H, "obs_dim": d, "embed": e, "channels": (c,) * 3}
        conv.update(kernels=(8, 5, 5), strides=(4, 1, 1))
        fits[f"conv_{H}"] = (fit_mlp(train, [128], args.epochs, 0, conv), test["x"])
    if args.gru:
        grus = [("gru", False, False), ("gru_torque", True, False)]
        grus += [("gru_torque_accel", True, True)] if args.imu else []
        for name, torque, accel in grus:
            f_g = fit_gru(train_seqs, args.epochs, seed=0, torque=torque, accel=accel)
            fits[name] = (lambda _x, f_g=f_g: f_g(test_seq), x_short)
    del train_seqs
    importance = {}
    if args.params:
        with_p = {**short, "x": np.hstack([short["x"], train["params"]])}
        f_p = fit_mlp(with_p, args.hidden, args.epochs, seed=0)
        fits["mlp_params"] = (f_p, np.hstack([x_short, test["params"]]))
        importance = permutation_importance(f_p, x_short, test, _param_names(test))
    t_fit = time.perf_counter() - t0
    res = {name: scores(f(x), test) for name, (f, x) in fits.items()}
    res["train_mlp"] = scores(fits["mlp"][0](short["x"]), train)  # its fit on its own data
    print(
        f"{args.low}: {len(train['x'])} training / {len(test['x'])} scored samples "
        f"(scenario seeds {args.train_seeds} / {sc.seed}"
        f"{', nominal robot' if args.nominal else ''}); collect {t_collect:.0f} s, "
        f"fit {t_fit:.0f} s"
    )
    print(
        "| estimator | RMSE (N) | horizontal | x | y | z | "
        + " | ".join(f"{k} after re-draw" for k in res["head"]["by_since"])
        + " |"
    )
    print("| --- |" + " ---: |" * (5 + len(SINCE_BINS)))
    for name, r in res.items():
        cells = [r["rmse"], r["rmse_horizontal"], *r["rmse_axis"]]
        cells += [b["rmse"] for b in r["by_since"].values()]
        print(f"| {name} | " + " | ".join(f"{c:.2f}" for c in cells) + " |")
    if importance:
        print("\n| property shuffled (mlp_params) | RMSE (N) | horizontal | z |")
        print("| --- | ---: | ---: | ---: |")
        for name, r in importance.items():
            print(f"| {name} | {r['rmse']:.2f} | {r['rmse_horizontal']:.2f} | {r['z']:.2f} |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                {
                    "args": vars(args),
                    "samples": [len(train["x"]), len(test["x"])],
                    "results": res,
                    "permutation": importance,
                },
                f,
                indent=2,
            )


if __name__ == "__main__":
    main()
