"""The baselines' model card: training on one budget, then Table II with every column.

    python -m hybrid_hac.experiments.baseline_card --runs runs/baselines \
        --num-envs 128 --out runs/baseline_card --card docs/model_card_baselines.md

Reads the runs of ``benchmarks/train_baselines.sh`` under ``--runs``
(``hac_low_scratch``, ``dcc``, ``paloco_teacher``, ``paloco_student``,
``paloco_residual``): each controller's samples per stage, wall time, last training
figures (disturbance level and command range included: a curriculum that moved less
trained on weaker disturbances) and its training curves on one sample axis
(:mod:`hybrid_hac.experiments.training_curves`). Then runs ``table2-instant`` and
``table2-constant`` with ``dcc``, ``pa-loco``, ``hac-low-scratch`` (the HAC low level on
the same budget), and the shipped ``hac-low`` and ``hac``, the same robots and seeds
for all, and writes the tables (the paper's columns beside them, 95 % intervals,
paired survival) into the card's generated block.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

__all__ = ["BASELINE_RUNS", "TAGS", "main"]

BASELINE_RUNS: dict[str, tuple[str, ...]] = {
    "hac-low-scratch": ("hac_low_scratch",),
    "dcc": ("dcc",),
    "pa-loco": ("paloco_teacher", "paloco_student", "paloco_residual"),
}
"""Controller -> its run folders under ``--runs``, stages in order."""

TAGS: tuple[str, ...] = (
    "train/mean_reward_per_s",
    "episode/tracking_lin",
    "episode/failure_rate",
    "episode/terrain_level",
    "episode/disturbance_level",
    "episode/max_command_vx",
)
"""The training figures of the card (the curves: the first four)."""

SCENARIOS: tuple[str, ...] = ("table2-instant", "table2-constant")
CONTROLLERS: tuple[str, ...] = ("dcc", "pa-loco", "hac-low-scratch", "hac-low", "hac")


def main(argv: list[str] | None = None) -> int:
    from hybrid_hac.eval import load_scenario, run_scenario
    from hybrid_hac.experiments.model_card import write_card
    from hybrid_hac.experiments.results_doc import render
    from hybrid_hac.experiments.training_curves import controller_curves, markdown, plot

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", default="runs/baselines", help="the training runs' folder")
    p.add_argument("--num-envs", type=int, default=128, help="robots per scenario")
    p.add_argument("--out", default="runs/baseline_card", help="evaluation output folder")
    p.add_argument("--card", help="write the card's generated block here")
    p.add_argument("--episode-length", type=float, help="[s] shorter episodes: a smoke run")
    args = p.parse_args(argv)
    runs, out = Path(args.runs), Path(args.out)
    curves = [
        controller_curves(label, [runs / d for d in dirs], TAGS)
        for label, dirs in BASELINE_RUNS.items()
    ]
    doc_dir = Path(args.card).parent if args.card else out
    picture = plot(curves, TAGS[:4], doc_dir / "img" / "baseline_training.png")
    baselines = {
        "dcc": runs / "dcc" / "checkpoint.pt",
        "pa-loco": runs / "paloco_residual" / "checkpoint.pt",
        "hac-low-scratch": runs / "hac_low_scratch" / "checkpoint.pt",
    }
    tables: list[str] = []
    for name in SCENARIOS:
        sc = load_scenario(name)
        if args.episode_length is not None:
            sc = dataclasses.replace(sc, episode_length=args.episode_length)
        run_scenario(
            sc,
            list(CONTROLLERS),
            out / name,
            num_envs=args.num_envs,
            plots=False,
            baselines=baselines,
        )
        tables += [f"### {name}", "", *render(name, out, doc_dir), ""]
    cmd = (
        f"python -m hybrid_hac.experiments.baseline_card --runs {runs} "
        f"--num-envs {args.num_envs} --out {out}"
        + (f" --card {args.card}" if args.card else "")
        + (f" --episode-length {args.episode_length:g}" if args.episode_length else "")
    )
    body = "\n".join(
        [
            f"`{cmd}`",
            "",
            "## Training (one budget, seed 1)",
            "",
            markdown(curves, TAGS).rstrip("\n"),
            "",
            f"![training curves on one sample axis](img/{picture.name})",
            "",
            "## Table II",
            "",
            *tables,
        ]
    )
    if args.card:
        write_card(Path(args.card), "# Model card: the Table II baselines", body)
    sys.stdout.write(body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
