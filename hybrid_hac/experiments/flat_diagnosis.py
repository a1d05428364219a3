"""Where a low-level policy loses the flat-ground model-card figures: falls and speed
against the randomized parameters.

Runs the ``model-card-flat`` scenario (flat ground, no disturbances, 1 m/s forward,
20 s, the training's noise and domain randomization) with ``hac-low`` and prints the
survival, the steady forward speed (per robot, mean after 5 s, robots that have not
fallen), the velocity head's bias, the correlation of falls and of speed with each
randomized parameter (``hybrid_hac.policy.layouts.PRIVILEGED_PARAMS``), the steady
forward-tracking RMSE split into its bias, the spread of the robots' mean speeds and
the speed's swing about each robot's mean over the stride, and, for
every robot that fell, its ground friction, when it fell and its speed just before.

    python -m hybrid_hac.experiments.flat_diagnosis --low go1_low --num-envs 256 [--command 1.0] \
        [--scenario model-card-flat-nominal]

``--friction LO HI`` draws every robot's ground friction uniformly from ``[LO, HI]``
instead of the training's range (an icy-ground study: all robots in the slippery band
instead of the tenth of them that the card's draw puts there); ``--seed`` changes the
scenario's seed (other robots, other draws); ``--cone pyramidal`` runs MuJoCo's
pyramidal friction cone (the figures before 2026-12-18) instead of the elliptic one.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json

import numpy as np

from hybrid_hac.eval.controllers import make_controller
from hybrid_hac.eval.runner import record_controller
from hybrid_hac.eval.scenario import load_scenario
from hybrid_hac.policy.layouts import PRIVILEGED_PARAMS
from hybrid_hac.robot import FRICTION_CONES

STEADY_AFTER = 5.0  # [s]


class _ParamsSpy:
    """A controller wrapper that keeps the environment's randomized parameters."""

    def __init__(self, inner):
        self.inner = inner
        self.modes = getattr(inner, "modes", ())
        self.params: np.ndarray | None = None

    def reset(self, env) -> None:
        self.params = env.params.copy()
        self.inner.reset(env)

    def act(self, obs, env):
        return self.inner.act(obs, env)


def _corr(x: np.ndarray, y: np.ndarray) -> float:
    if x.std() < 1e-12 or y.std() < 1e-12:
        return float("nan")
    return float(np.corrcoef(x, y)[0, 1])


def _tracking_parts(
    vx_all: np.ndarray, vx_mean: np.ndarray, steady: np.ndarray, command: float
) -> dict[str, float]:
    """The steady forward-tracking error and its three parts [m/s]: ``rmse**2 = bias**2
    + robot_spread**2 + within_robot**2`` over the steady samples (each robot's samples
    weighted by their count), ``vx_all`` ``[T, N]``, ``vx_mean`` ``[N]`` each robot's
    steady mean, ``steady`` ``[T, N]``."""
    e = np.where(steady, vx_all - command, 0.0)
    k = steady.sum()
    if k == 0:
        return {"rmse": float("nan"), "bias": float("nan"), "robot_spread": float("nan"),
                "within_robot": float("nan")}  # fmt: skip
    n_r = steady.sum(axis=0)
    bias = e.sum() / k
    robot = np.where(n_r > 0, vx_mean - command - bias, 0.0)
    within = np.where(steady, vx_all - vx_mean[None], 0.0)
    return {
        "rmse": float(np.sqrt((e**2).sum() / k)),
        "bias": float(bias),
        "robot_spread": float(np.sqrt((n_r * robot**2).sum() / k)),
        "within_robot": float(np.sqrt((within**2).sum() / k)),
    }


FRICTION_BANDS = (0.0, 0.3, 0.5, 0.8, float("inf"))


def _by_band(friction: np.ndarray, fell: np.ndarray) -> list[dict]:
    """Robots and survival per ground-friction band (``FRICTION_BANDS``)."""
    out = []
    for lo, hi in itertools.pairwise(FRICTION_BANDS):
        m = (friction >= lo) & (friction < hi)
        surv = float(1.0 - fell[m].mean()) if m.any() else None
        out.append({"friction": [lo, hi], "robots": int(m.sum()), "survival": surv})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--low", default="go1_low")
    ap.add_argument("--num-envs", type=int, default=256)
    ap.add_argument("--command", type=float, default=1.0, help="forward command [m/s]")
    ap.add_argument(
        "--friction",
        type=float,
        nargs=2,
        default=None,
        metavar=("LO", "HI"),
        help="ground friction range drawn uniformly (default: the training's range)",
    )
    ap.add_argument("--seed", type=int, default=None, help="scenario seed (default: the card's)")
    ap.add_argument(
        "--scenario",
        default="model-card-flat",
        choices=["model-card-flat", "model-card-flat-nominal"],
        help="the card's flat scenario, or its nominal robot without noise",
    )
    ap.add_argument(
        "--cone",
        choices=tuple(FRICTION_CONES),
        default=None,
        help="MuJoCo friction cone (default: the scenario's, elliptic)",
    )
    ap.add_argument("--json", default=None, help="also write the figures here")
    args = ap.parse_args()

    sc = load_scenario(args.scenario)
    cmds = tuple(dataclasses.replace(c, command=(args.command, 0.0, 0.0)) for c in sc.commands)
    sc = dataclasses.replace(
        sc,
        commands=cmds,
        friction=None if args.friction is None else tuple(args.friction),
        seed=sc.seed if args.seed is None else args.seed,
        friction_cone=args.cone or sc.friction_cone,
    )
    spy = _ParamsSpy(make_controller("hac-low", sc, low=args.low))
    rec = record_controller(sc, spy, num_envs=args.num_envs)
    valid = rec.valid
    fell = (rec.failures & valid).any(axis=0)
    steady = (rec.time > STEADY_AFTER)[:, None] & valid & ~rec.failures
    n_steady = steady.sum(axis=0)
    vx = np.where(steady, rec.velocity_body[..., 0], 0.0).sum(axis=0) / np.maximum(n_steady, 1)
    has = n_steady > 0
    v_head = rec.est["velocity_learned_body"][..., 0] - rec.velocity_body_prev[..., 0]
    bias = float(np.nanmean(np.where(steady, v_head, np.nan)))
    params = spy.params
    friction = params[:, PRIVILEGED_PARAMS.index("friction")]
    before = max(round(1.0 / float(rec.time[1] - rec.time[0])), 1)  # steps in 1 s
    out = {
        "low": args.low,
        "num_robots": len(fell),
        "command": args.command,
        "friction_range": sc.friction,
        "seed": sc.seed,
        "friction_cone": sc.friction_cone,
        "survival": float(1.0 - fell.mean()),
        "steady_vx": {
            "median": float(np.median(vx[has])),
            "p10": float(np.percentile(vx[has], 10)),
            "p90": float(np.percentile(vx[has], 90)),
        },
        "velocity_head_bias_x": bias,
        "tracking": _tracking_parts(rec.velocity_body[..., 0], vx, steady, args.command),
        "correlation": {
            name: {
                "fell": _corr(params[:, j], fell.astype(float)),
                "vx": _corr(params[has, j], vx[has]),
            }
            for j, name in enumerate(PRIVILEGED_PARAMS)
        },
        "friction_of_fallen": np.sort(friction[fell]).tolist(),
        "survival_by_friction": _by_band(friction, fell),
        # per fallen robot, by friction: when [s] and how fast it went in the 1 s before
        "falls": [
            {
                "friction": float(friction[i]),
                "time": float(rec.time[t]),
                "vx_before": float(rec.velocity_body[max(t - before, 0) : t, i, 0].mean()),
            }
            for i, t in sorted(
                (
                    (i, int(np.argmax(rec.failures[:, i] & valid[:, i])))
                    for i in np.flatnonzero(fell)
                ),
                key=lambda it: friction[it[0]],
            )
        ],
    }
    print(f"{args.low}: survival {out['survival']:.3f} of {out['num_robots']} robots")
    s = out["steady_vx"]
    print(
        f"steady forward speed at {args.command} m/s: median {s['median']:.3f} "
        f"(p10 {s['p10']:.3f}, p90 {s['p90']:.3f}); velocity-head bias {bias:+.3f} m/s"
    )
    tr = out["tracking"]
    print(
        f"forward tracking RMSE after {STEADY_AFTER:.0f} s {tr['rmse']:.3f} m/s = bias "
        f"{tr['bias']:+.3f}, spread of the robots' mean speeds {tr['robot_spread']:.3f}, "
        f"speed about each robot's mean (the gait's) {tr['within_robot']:.3f}"
    )
    for name, c in out["correlation"].items():
        print(f"  {name:18s} corr(fell) {c['fell']:+.2f}  corr(vx) {c['vx']:+.2f}")
    for b in out["survival_by_friction"]:
        lo, hi = b["friction"]
        surv = "n/a" if b["survival"] is None else f"{100 * b['survival']:.1f} %"
        print(f"  friction [{lo:.1f}, {hi:.1f}): {b['robots']:4d} robots, survival {surv}")
    print("robots that fell (friction, time [s], forward speed in the second before [m/s]):")
    for f in out["falls"]:
        print(f"  {f['friction']:.2f}  {f['time']:5.2f}  {f['vx_before']:+.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
