"""Which part of the training's randomization costs the learned force head its accuracy.

The model card's force protocol (``model-card-force``: flat ground, random commands,
persistent forces up to 50 N re-drawn every 4 s, the training's sensor noise and
Table III randomization) is run once as it is and once per variant, each variant
taking ONE source of variation away (its range collapsed to the nominal value, or its
noise set to zero) or all of them; the same seed, robots and force draws every time.
Per variant: the policy's force head's error outside the 0.3 s after each change of
the true force (``settled``, as on the model card), horizontal and 3-D RMSE and per
axis, and its survival. The drop from the protocol's error is what that source costs
the head (sources interact: the drops need not add up to the nominal's).

    python -m hybrid_hac.experiments.force_ablation --low go1_low_v2 --num-envs 64 \
        [--variants protocol nominal trunk_mass ...] [--json FILE]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import time

from hybrid_hac.eval import metrics as M
from hybrid_hac.eval.controllers import make_controller
from hybrid_hac.eval.runner import record_controller
from hybrid_hac.eval.scenario import load_scenario, scenario_env_config
from hybrid_hac.sim.config import EnvConfig

logger = logging.getLogger(__name__)

# Table III's ranges collapsed to the value the unrandomized robot has
# (:func:`hybrid_hac.sim.randomization.nominal_params`).
_NOMINAL_RANGE = {
    "trunk_mass": (0.0, 0.0),
    "inertia_scale": (1.0, 1.0),
    "com_displacement": (0.0, 0.0),
    "friction": (1.0, 1.0),
    "restitution": (0.0, 0.0),
    "kp_factor": (1.0, 1.0),
    "kd_factor": (1.0, 1.0),
    "motor_strength": (1.0, 1.0),
    "action_delay": (0.0, 0.0),
}
_NOISE = ("ang_vel", "gravity", "joint_pos", "joint_vel")
VARIANTS = (
    "protocol",
    "nominal",
    "no_noise",
    "no_randomization",
    *_NOMINAL_RANGE,
    *(f"noise_{n}" for n in _NOISE),
)


def variant_config(base: EnvConfig, variant: str) -> EnvConfig:
    """``base`` with the one source of variation named by ``variant`` taken away.

    ``protocol``: unchanged; ``nominal``: no randomization and no noise;
    ``no_noise`` / ``no_randomization``: one of the two switched off; a Table III
    range name (``trunk_mass``, ``friction``, ...): that range collapsed to the nominal
    value; ``noise_<channel>`` (``noise_joint_vel``, ...): that channel's noise zero.
    """
    dr, noise = base.domain_rand, base.noise
    if variant == "protocol":
        return base
    if variant == "nominal":
        return dataclasses.replace(
            base,
            domain_rand=dataclasses.replace(dr, enabled=False),
            noise=dataclasses.replace(noise, enabled=False),
        )
    if variant == "no_noise":
        return dataclasses.replace(base, noise=dataclasses.replace(noise, enabled=False))
    if variant == "no_randomization":
        return dataclasses.replace(base, domain_rand=dataclasses.replace(dr, enabled=False))
    if variant in _NOMINAL_RANGE:
        dr = dataclasses.replace(dr, **{variant: _NOMINAL_RANGE[variant]})
        return dataclasses.replace(base, domain_rand=dr)
    if variant.startswith("noise_") and variant[6:] in _NOISE:
        noise = dataclasses.replace(noise, **{variant[6:]: 0.0})
        return dataclasses.replace(base, noise=noise)
    raise ValueError(f"variant: expected one of {VARIANTS}, got {variant!r}")


def score(rec, start: float) -> dict[str, float]:
    """The force head's settled error [N] and the survival of one recording."""
    dt = float(rec.time[0])
    ok = rec.valid & ~rec.failures & (rec.time >= start)[:, None]
    settled = ok & M.settled_mask(rec.force_world, dt)
    err = M.estimation_rmse(rec.est["force_learned_body"], rec.force_body_prev, settled)
    alive = ~rec.failures.any(axis=0)
    return {
        "force_hrmse": err["rmse_xy"],
        "force_rmse": err["rmse"],
        "rmse_x": err["rmse_x"],
        "rmse_y": err["rmse_y"],
        "rmse_z": err["rmse_z"],
        "survival": float(alive.mean()),
        "samples": int(settled.sum()),
    }


def run(low: str, num_envs: int, variants: tuple[str, ...]) -> dict[str, dict]:
    """``{variant: score}`` for the ``low`` checkpoint (path or shipped name)."""
    sc = load_scenario("model-card-force")
    base = scenario_env_config(sc, num_envs)
    out = {}
    for v in variants:
        t0 = time.perf_counter()
        ctrl = make_controller("hac-low", sc, low=low)
        rec = record_controller(sc, ctrl, num_envs, env_config=variant_config(base, v))
        out[v] = score(rec, sc.disturbances.random.start)
        logger.info("%s: %s (%.0f s)", v, out[v], time.perf_counter() - t0)
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--low", default="go1_low_v2")
    ap.add_argument("--num-envs", type=int, default=64)
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS)
    ap.add_argument("--json", default=None, help="also write the figures here")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    res = run(args.low, args.num_envs, tuple(args.variants))
    ref = res.get("protocol", {}).get("force_hrmse", float("nan"))
    print(
        f"| variant ({args.low}, {args.num_envs} robots) | horizontal | 3-D | x | y | z "
        "| vs protocol (horizontal) | survival |"
    )
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for v, r in res.items():
        print(
            f"| {v} | {r['force_hrmse']:.2f} | {r['force_rmse']:.2f} | {r['rmse_x']:.2f} "
            f"| {r['rmse_y']:.2f} | {r['rmse_z']:.2f} | {r['force_hrmse'] - ref:+.2f} "
            f"| {100 * r['survival']:.0f} % |"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"low": args.low, "num_envs": args.num_envs, "variants": res}, f, indent=2)
    best = min(res, key=lambda v: res[v]["force_hrmse"])
    print(
        f"force_ablation protocol_hrmse={ref:.2f} best={best} best_hrmse="
        f"{res[best]['force_hrmse']:.2f}"
    )


if __name__ == "__main__":
    main()
