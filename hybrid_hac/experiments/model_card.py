"""Evaluate a low-level checkpoint for its model card (its figures against their targets).

    python benchmarks/model_card.py [--low go1_low] [--num-envs 256] [--out runs/model_card]
        [--card docs/model_card_go1_low.md] [--friction-cone elliptic|pyramidal]
        [--episode-length S] [--learned-force go1_force_net]

(``python -m hybrid_hac.experiments.model_card`` is the same.)

Runs, with the project's evaluation code and the ``hac-low`` controller, the shipped
scenarios ``model-card-flat`` (flat, no disturbances, 1 m/s, 20 s; and
``model-card-flat-nominal``, the same without randomization and noise),
``model-card-force`` (persistent forces up to 50 N re-drawn every 4 s),
``table2-instant``, ``table2-constant`` and ``compliance``; prints a table of every
figure against its target, and writes it with the checkpoint's training record into
the model card's generated block (the card's other text is kept). The learned force
is scored on all steps and "settled", outside the 0.3 s after each change of the true
force, per axis as RMSE and as mean absolute error (the published estimator's figures
are MAE). The last line printed is
``model_card force_hrmse=X force_rmse=Y vel_head_rmse=V vx_rmse=T flat_survival=S``
(the force figures settled, survival as a share).

With ``--learned-force NAME`` the learned force of the hybrid's cross-check is that
proprioceptive estimator's (``ControllerConfig(learned_force=NAME)``), not the policy
head's: it is scored on the same protocol (the force scenario's robots, the checkpoint
walking; :func:`hybrid_hac.experiments.force_net_train.collect` and ``score``), its
rows are added to the card beside the head's, and the force figures of the last line
are its own (the line before it names the estimator: ``model_card_force_source=NAME``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

# The published proprioceptive force estimator the learned head is compared with (a
# Go2, Isaac Lab, constant forces up to 30 N per axis): mean absolute error per axis [N].
PUBLISHED_MAE = {"x": 3.00, "y": 2.57, "z": 6.24}

_F = ("estimation", "learned", "force")
_FS = ("estimation", "learned", "force_settled")

TARGETS = [
    # (label, scenario, metric path, comparison, target): the low level's targets
    # (flat walking, the learned estimator outside the 0.3 s after each force change)
    ("survival, flat, no disturbances (%)", "model-card-flat", ("survival_rate",), ">=", 99.0),
    (
        "forward-velocity tracking RMSE at 1 m/s (m/s)",
        "model-card-flat",
        ("tracking", "vx_rmse"),
        "<=",
        0.10,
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
        0.10,
    ),
    ("force-head horizontal RMSE, settled (N)", "model-card-force", (*_FS, "rmse_xy"), "<=", 3.0),
    ("force-head 3-D RMSE, settled (N)", "model-card-force", (*_FS, "rmse"), "<=", 5.0),
    *[
        (
            f"force-head MAE {a}, settled (N)",
            "model-card-force",
            (*_FS, f"mae_{a}"),
            "<",
            PUBLISHED_MAE[a],
        )
        for a in "xyz"
    ],
    *[
        (f"force-head RMSE {a}, settled (N)", "model-card-force", (*_FS, f"rmse_{a}"), "", None)
        for a in "xyz"
    ],
    ("force-head horizontal RMSE, all steps (N)", "model-card-force", (*_F, "rmse_xy"), "", None),
    ("force-head 3-D RMSE, all steps (N)", "model-card-force", (*_F, "rmse"), "", None),
    *[
        (f"force-head MAE {a}, all steps (N)", "model-card-force", (*_F, f"mae_{a}"), "", None)
        for a in "xyz"
    ],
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
"""The card's rows. "Settled": outside the 0.3 s after each change of the true force
(:func:`hybrid_hac.eval.metrics.settled_mask`)."""

LAST_LINE = (
    ("force_hrmse", "model-card-force", (*_FS, "rmse_xy")),
    ("force_rmse", "model-card-force", (*_FS, "rmse")),
    ("vel_head_rmse", "model-card-flat", ("estimation", "learned", "velocity", "rmse")),
    ("vx_rmse", "model-card-flat", ("tracking", "vx_rmse")),
    ("flat_survival", "model-card-flat", ("survival_rate",)),
)
"""The figures of the printed last line ``model_card force_hrmse=... flat_survival=...``
(the force ones settled; survival as a share)."""

LEARNED_FORCE = "learned-force"
"""The results key of ``--learned-force``'s figures (laid out as a scenario's)."""

LEARNED_FORCE_ROWS = [
    ("{name}: horizontal RMSE, settled (N)", (*_FS, "rmse_xy"), "<=", 3.0),
    ("{name}: 3-D RMSE, settled (N)", (*_FS, "rmse"), "<=", 5.0),
    *[
        (f"{{name}}: MAE {a}, settled (N)", (*_FS, f"mae_{a}"), "<", PUBLISHED_MAE[a])
        for a in "xyz"
    ],
    ("{name}: horizontal RMSE, all steps (N)", (*_F, "rmse_xy"), "", None),
    ("{name}: 3-D RMSE, all steps (N)", (*_F, "rmse"), "", None),
]
"""The card's rows of a ``--learned-force`` estimator: the head's force targets."""


def learned_force_results(name: str, low: str, num_envs: int, episode_length=None) -> dict:
    """The proprioceptive estimator ``name``'s force figures with ``low`` walking the
    force scenario (its seed and robots): ``{"estimation": {"learned": {"force":
    all steps, "force_settled": settled}}}`` (:func:`~hybrid_hac.eval.metrics.estimation_rmse`)."""
    from hybrid_hac.estimation.proprio_force import ForceNet, resolve_force_net
    from hybrid_hac.eval.scenario import load_scenario
    from hybrid_hac.experiments.force_net_train import collect, score

    net, _ = ForceNet.load(resolve_force_net(name))
    sc = "model-card-force"
    run = collect(low, load_scenario(sc).seed, num_envs, False, None, episode_length, sc)
    got = score(net, run)
    return {"estimation": {"learned": {"force": got["all"], "force_settled": got["settled"]}}}


def last_line(results: dict) -> str:
    """``model_card force_hrmse=X force_rmse=Y vel_head_rmse=V vx_rmse=T flat_survival=S``
    (the force figures ``--learned-force``'s when ``results`` holds them)."""
    parts = []
    for key, sc, path in LAST_LINE:
        if key.startswith("force_") and LEARNED_FORCE in results:
            sc = LEARNED_FORCE
        v = _get(results.get(sc), path)
        parts.append(f"{key}={'nan' if v is None else f'{float(v):.3f}'}")
    return "model_card " + " ".join(parts)


def _row(label: str, v, cmp: str, target) -> tuple:
    """One card row ``(label, value, "cmp target", "met" / "not met" / "")``."""
    met = ""
    if target is not None and v is not None:
        met = "met" if _met(v, cmp, target) else "not met"
    return (label, v, f"{cmp} {target}" if target is not None else "", met)


def _met(v: float, cmp: str, target: float) -> bool:
    return {">=": v >= target, "<=": v <= target, "<": v < target}[cmp]


def _get(d: dict, path: tuple[str, ...]):
    for k in path:
        if d is None:
            return None
        d = d.get(k)
    return d


CARD_BLOCK = "model-card"
"""The generated block of a card: its training record and evaluation."""


def write_card(card: Path, title: str, body: str) -> None:
    """Put ``body`` in ``card``'s generated block (``<!-- begin generated: model-card -->``),
    leaving the text around it (the recipe, the reasons) as it is; a card without the
    block gets it appended; a new card is ``title`` and the block."""
    from hybrid_hac.experiments.results_doc import generated_block, replace_block

    if card.is_file():
        text = card.read_text()
        new = replace_block(text, CARD_BLOCK, body)
        if new is None:
            new = text.rstrip("\n") + "\n\n" + generated_block(CARD_BLOCK, body)
    else:
        new = f"{title}\n\n" + generated_block(CARD_BLOCK, body)
    card.write_text(new)


def main(argv: list[str] | None = None) -> None:
    from hybrid_hac.eval import load_scenario, run_scenario
    from hybrid_hac.policy.checkpoint import load_checkpoint
    from hybrid_hac.policy.checkpoint import resolve_checkpoint as _resolve
    from hybrid_hac.robot import FRICTION_CONES

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    from hybrid_hac.eval.controllers import DEFAULT_LOW

    ap.add_argument(
        "--low", default=DEFAULT_LOW, help=f"checkpoint (path or shipped name; {DEFAULT_LOW})"
    )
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
    ap.add_argument(
        "--episode-length",
        type=float,
        help="[s] every scenario's episode length (default theirs, 20 s; shorter: a smoke run)",
    )
    ap.add_argument(
        "--learned-force",
        metavar="NAME",
        help="a proprioceptive force estimator (shipped name or path, e.g. go1_force_net): "
        "scored beside the head, its figures the last line's force figures",
    )
    args = ap.parse_args(argv)
    path = _resolve(args.low)
    ckpt = load_checkpoint(path)
    out = Path(args.out)
    results = {}
    for name in dict.fromkeys(t[1] for t in TARGETS):
        sc = load_scenario(name)
        if args.friction_cone is not None:
            sc = dataclasses.replace(sc, friction_cone=args.friction_cone)
        if args.episode_length is not None:
            sc = dataclasses.replace(sc, episode_length=args.episode_length)
        rep = run_scenario(
            sc, ["hac-low"], out / name, num_envs=args.num_envs, low=path, plots=False
        )
        results[name] = rep["controllers"]["hac-low"]
    rows = []
    for label, sc, mpath, cmp, target in TARGETS:
        v = _get(results[sc], mpath)
        if v is not None and mpath == ("survival_rate",):
            v = 100.0 * v
        rows.append(_row(label, v, cmp, target))
    if args.learned_force is not None:
        results[LEARNED_FORCE] = learned_force_results(
            args.learned_force, str(path), args.num_envs, args.episode_length
        )
        for label, mpath, cmp, target in LEARNED_FORCE_ROWS:
            v = _get(results[LEARNED_FORCE], mpath)
            rows.append(_row(label.format(name=args.learned_force), v, cmp, target))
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
        "checkpoint": args.low,  # as given: a shipped name, or a path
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
            f"python benchmarks/model_card.py --low {args.low} "
            f"--num-envs {args.num_envs} --card {args.card}"
        )
        length = "20 s episodes"
        if args.episode_length is not None:
            cmd += f" --episode-length {args.episode_length:g}"
            length = f"{args.episode_length:g} s episodes"
        if args.learned_force is not None:
            cmd += f" --learned-force {args.learned_force}"
        text = [
            "## Training",
            "",
            *[f"- {k}: {v}" for k, v in training.items()],
            "",
            "## Evaluation",
            "",
            f"`{cmd}` ({args.num_envs} robots per scenario, {length}, hac-low). "
            "Settled: outside the 0.3 s after each change of the true force; the MAE "
            "targets are the published estimator's (3.00 / 2.57 / 6.24 N).",
            "",
            table,
            "",
            *source_line(args.learned_force),
            last_line(results),
        ]
        title = f"# Model card: `{path.name}` (Go1 low-level HAC policy)"
        write_card(Path(args.card), title, "\n".join(text) + "\n")
    for line in source_line(args.learned_force):
        print(line)
    print(last_line(results))


def source_line(learned_force: str | None) -> list[str]:
    """``["model_card_force_source=NAME"]`` with ``--learned-force``, else ``[]``."""
    return [] if learned_force is None else [f"model_card_force_source={learned_force}"]


if __name__ == "__main__":
    main()
