"""Evaluate a low-level checkpoint for its model card (its figures against their targets).

    python -m hybrid_hac.experiments.model_card [--low go1_low] [--num-envs 256] \
        [--out runs/model_card]
                                    [--card docs/model_card_go1_low.md]
                                    [--friction-cone elliptic|pyramidal]

Runs, with the project's evaluation code and the ``hac-low`` controller, the shipped
scenarios ``model-card-flat`` (flat, no disturbances, 1 m/s, 20 s; and
``model-card-flat-nominal``, the same without randomization and noise),
``model-card-force`` (persistent forces up to 50 N re-drawn every 4 s),
``table2-instant``, ``table2-constant`` and ``compliance``; prints a table of every
figure against its target, and writes it with the checkpoint's training record into
the model card.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

TARGETS = [
    # (label, scenario, metric path, comparison, target)
    ("survival, flat, no disturbances (%)", "model-card-flat", ("survival_rate",), ">=", 99.0),
    (
        "forward-velocity tracking RMSE at 1 m/s (m/s)",
        "model-card-flat",
        ("tracking", "vx_rmse"),
        "<=",
        0.15,
    ),
    (
        "horizontal tracking RMSE at 1 m/s (m/s)",
        "model-card-flat",
        ("tracking", "lin_vel_rmse"),
        "",
        None,
    ),
    (
        "velocity-head RMSE, flat (m/s)",
        "model-card-flat",
        ("estimation", "learned", "velocity", "rmse"),
        "<=",
        0.15,
    ),
    (
        "force-head RMSE, forces <= 50 N (N)",
        "model-card-force",
        ("estimation", "learned", "force", "rmse"),
        "<=",
        5.0,
    ),
    (
        "velocity-head RMSE, forces <= 50 N (m/s)",
        "model-card-force",
        ("estimation", "learned", "velocity", "rmse"),
        "",
        None,
    ),
    (
        "survival, flat, nominal robot, no noise (%)",
        "model-card-flat-nominal",
        ("survival_rate",),
        "",
        None,
    ),
    (
        "forward-velocity tracking RMSE at 1 m/s, nominal robot (m/s)",
        "model-card-flat-nominal",
        ("tracking", "vx_rmse"),
        "",
        None,
    ),
    ("survival, Table II instant (%)", "table2-instant", ("survival_rate",), ">=", 89.0),
    ("survival, Table II constant (%)", "table2-constant", ("survival_rate",), ">=", 85.0),
    (
        "mean joint torque, Table II constant (N m)",
        "table2-constant",
        ("mean_joint_torque",),
        "",
        None,
    ),
    ("mean power, Table II constant (W)", "table2-constant", ("mean_power",), "", None),
    # What stage two stands on: walking and turning under 15 then 30 N (Section IV-D).
    ("survival, compliance scenario (%)", "compliance", ("survival_rate",), "", None),
]


def _get(d: dict, path: tuple[str, ...]):
    for k in path:
        if d is None:
            return None
        d = d.get(k)
    return d


def main() -> None:
    from hybrid_hac.eval import load_scenario, run_scenario
    from hybrid_hac.policy.checkpoint import load_checkpoint
    from hybrid_hac.policy.checkpoint import resolve_checkpoint as _resolve
    from hybrid_hac.robot import FRICTION_CONES

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--low", default="go1_low")
    ap.add_argument("--num-envs", type=int, default=256)
    ap.add_argument("--out", default="runs/model_card")
    ap.add_argument("--card", help="write the model card markdown here")
    ap.add_argument(
        "--friction-cone",
        choices=tuple(FRICTION_CONES),
        default=None,
        help="MuJoCo friction cone of every scenario (default: theirs, elliptic; "
        "pyramidal: the cards before 2026-12-18)",
    )
    args = ap.parse_args()
    path = _resolve(args.low)
    ckpt = load_checkpoint(path)
    out = Path(args.out)
    results = {}
    for name in dict.fromkeys(t[1] for t in TARGETS):
        sc = load_scenario(name)
        if args.friction_cone is not None:
            sc = dataclasses.replace(sc, friction_cone=args.friction_cone)
        rep = run_scenario(
            sc, ["hac-low"], out / name, num_envs=args.num_envs, low=path, plots=False
        )
        results[name] = rep["controllers"]["hac-low"]
    rows = []
    for label, sc, mpath, cmp, target in TARGETS:
        v = _get(results[sc], mpath)
        if v is not None and mpath == ("survival_rate",):
            v = 100.0 * v
        met = ""
        if target is not None and v is not None:
            met = "met" if (v >= target if cmp == ">=" else v <= target) else "not met"
        rows.append((label, v, f"{cmp} {target}" if target is not None else "", met))
    lines = [
        "| figure | value | target | |",
        "| --- | --- | --- | --- |",
        *[
            f"| {lab} | {'n/a' if v is None else f'{v:.3g}'} | {tgt} | {met} |"
            for lab, v, tgt, met in rows
        ],
    ]
    table = "\n".join(lines)
    print(table)
    m = ckpt.get("metrics", {})
    training = {
        "checkpoint": str(path),
        "samples": ckpt.get("samples"),
        "iterations": ckpt.get("iteration"),
        "wall_time_h": (ckpt.get("wall_time_s") or 0) / 3600,
        "code_version": ckpt.get("code_version"),
        "terrain_level_mean": m.get("episode/terrain_level"),
        "disturbance_level": m.get("episode/disturbance_level"),
        "max_command_vx": m.get("episode/max_command_vx"),
        "episode_failure_rate": m.get("episode/failure_rate"),
    }
    (out / "model_card.json").write_text(
        json.dumps({"training": training, "results": results, "rows": rows}, indent=2, default=str)
    )
    if args.card:
        cmd = (
            f"python -m hybrid_hac.experiments.model_card --low {args.low} "
            f"--num-envs {args.num_envs} --card {args.card}"
        )
        text = [
            f"# Model card: `{path.name}` (Go1 low-level HAC policy)",
            "",
            "## Training",
            "",
            *[f"- {k}: {v}" for k, v in training.items()],
            "",
            "## Evaluation",
            "",
            f"`{cmd}` ({args.num_envs} robots per scenario, 20 s episodes, hac-low):",
            "",
            table,
            "",
        ]
        Path(args.card).write_text("\n".join(text))


if __name__ == "__main__":
    main()
