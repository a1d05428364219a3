"""Training curves of several controllers on one sample axis, from their TensorBoard
files and their checkpoints' metric logs.

A controller is one run folder (``--run dcc=runs/dcc``) or the folders of its stages
in order (``--run pa-loco=runs/paloco_teacher,runs/paloco_student,runs/paloco_residual``):
each stage's samples are shifted by the samples of the stages before it (read from
the stage checkpoints), so that the axis is the environment samples the controller
has used in all. Writes one PNG with a panel per metric and prints a table of each
controller's samples, wall time and last values::

    python -m hybrid_hac.experiments.training_curves \\
        --run hac-low=runs/hac_low_scratch --run dcc=runs/dcc \\
        --run pa-loco=runs/paloco_teacher,runs/paloco_student,runs/paloco_residual \\
        --out docs/img/baseline_training.png

A metric a stage does not log (the student's distillation stage has no PPO losses)
is a gap in that controller's line, not a zero. A stage's curve is the union of its
TensorBoard events (where the folder has them: they stay on the machine that wrote them)
and its checkpoint's ``metric_log`` (:class:`~hybrid_hac.rl.driver.MetricLog`, every
iteration since the log was added to the checkpoints, wherever the run was resumed).
"""

from __future__ import annotations

import argparse
import logging
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["DEFAULT_TAGS", "Curve", "controller_curves", "main", "read_scalars", "stage_scalars"]

log = logging.getLogger(__name__)

DEFAULT_TAGS: tuple[str, ...] = (
    "train/mean_reward_per_s",
    "episode/tracking_lin",
    "episode/failure_rate",
    "episode/terrain_level",
)
"""Metrics both stages of every controller log (``hybrid_hac.rl``'s names)."""


def read_scalars(run_dir: str | Path, tags: tuple[str, ...]) -> dict[str, np.ndarray]:
    """``{tag: [K, 2] (samples, value)}`` from ``run_dir/tb``, sorted by samples (a
    resumed run that re-logged a step keeps the later value); absent tags are left out.

    Raises:
        FileNotFoundError: ``run_dir/tb`` holds no event file.
    """
    from hybrid_hac.rl.driver import read_event_scalars

    tb = Path(run_dir) / "tb"
    if not tb.is_dir() or not any(tb.glob("events.out.tfevents.*")):
        raise FileNotFoundError(f"{tb}: no TensorBoard event files")
    out: dict[str, np.ndarray] = {}
    for tag, by_step in read_event_scalars(tb, tags).items():
        steps = sorted(by_step)
        out[tag] = np.array([[s, by_step[s]] for s in steps], dtype=np.float64).reshape(-1, 2)
    return out


def stage_scalars(run_dir: str | Path, ckpt: dict, tags: tuple[str, ...]) -> dict[str, np.ndarray]:
    """:func:`read_scalars` of ``run_dir`` merged with ``ckpt``'s ``metric_log``: ``{tag:
    [K, 2] (samples, value)}`` over the union of their iterations, sorted.

    Raises:
        FileNotFoundError: neither event files nor a metric log.
    """
    from hybrid_hac.rl.driver import MetricLog

    try:
        events = read_scalars(run_dir, tags)
    except FileNotFoundError:
        if "metric_log" not in ckpt:
            raise
        events = {}
    history = MetricLog(ckpt.get("metric_log"))
    out: dict[str, np.ndarray] = {}
    for tag in tags:
        by_step = {s: v for s, v in history.series(tag)}
        if tag in events:
            by_step.update((int(s), float(v)) for s, v in events[tag])
        if by_step:
            steps = sorted(by_step)
            out[tag] = np.array([[s, by_step[s]] for s in steps], dtype=np.float64)
    return out


@dataclass(frozen=True)
class Curve:
    """One controller's training record.

    Attributes:
        label: the controller's name.
        scalars: ``{tag: [K, 2] (samples in all stages, value)}``.
        stage_samples: samples of each stage, in order (from its checkpoint).
        wall_time_s: [s] wall time of all stages.
    """

    label: str
    scalars: dict[str, np.ndarray]
    stage_samples: tuple[int, ...]
    wall_time_s: float

    @property
    def samples(self) -> int:
        """Environment samples of all stages."""
        return int(sum(self.stage_samples))

    def last(self, tag: str) -> float:
        """The last logged value of ``tag`` (``nan`` if never logged)."""
        s = self.scalars.get(tag)
        return float(s[-1, 1]) if s is not None and len(s) else float("nan")


def controller_curves(label: str, stage_dirs: list[str | Path], tags: tuple[str, ...]) -> Curve:
    """Read a controller's stages (``checkpoint.pt`` and, where kept, ``tb/`` in each
    folder: :func:`stage_scalars`)."""
    from hybrid_hac.policy.checkpoint import load_checkpoint

    offset = 0
    merged: dict[str, list[np.ndarray]] = {}
    stage_samples: list[int] = []
    wall = 0.0
    for d in stage_dirs:
        ckpt = load_checkpoint(Path(d) / "checkpoint.pt")
        for tag, arr in stage_scalars(d, ckpt, tags).items():
            shifted = arr.copy()
            shifted[:, 0] += offset
            merged.setdefault(tag, []).append(shifted)
        n = int(ckpt["samples"])
        stage_samples.append(n)
        wall += float(ckpt.get("wall_time_s", 0.0))
        offset += n
    scalars = {tag: np.concatenate(parts, axis=0) for tag, parts in merged.items()}
    return Curve(label, scalars, tuple(stage_samples), wall)


def plot(curves: list[Curve], tags: tuple[str, ...], out: str | Path) -> Path:
    """One panel per tag, a line per controller, stage boundaries dotted."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(tags), figsize=(4.2 * len(tags), 3.4), squeeze=False)
    for ax, tag in zip(axes[0], tags, strict=True):
        for c in curves:
            s = c.scalars.get(tag)
            if s is None:
                continue
            (line,) = ax.plot(s[:, 0] / 1e6, s[:, 1], lw=1.2, label=c.label)
            for b in np.cumsum(c.stage_samples)[:-1]:
                ax.axvline(b / 1e6, color=line.get_color(), ls=":", lw=0.8)
        ax.set_title(tag, fontsize=9)
        ax.set_xlabel("environment samples (M)")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def markdown(curves: list[Curve], tags: tuple[str, ...]) -> str:
    """A table: controller, samples per stage and in all, wall time, last values."""
    head = ["controller", "samples (M)", "per stage (M)", "wall time (h)", *tags]
    rows = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for c in curves:
        cells = [
            c.label,
            f"{c.samples / 1e6:.2f}",
            " + ".join(f"{n / 1e6:.2f}" for n in c.stage_samples),
            f"{c.wall_time_s / 3600:.2f}",
            *[f"{c.last(t):.3f}" for t in tags],
        ]
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--run",
        action="append",
        required=True,
        metavar="LABEL=DIR[,DIR...]",
        help="a controller and its run folder(s), stages in order",
    )
    p.add_argument("--tags", nargs="+", default=list(DEFAULT_TAGS), help="metrics to plot")
    p.add_argument("--out", required=True, help="PNG to write")
    args = p.parse_args(argv)
    curves = []
    for item in args.run:
        label, sep, dirs = item.partition("=")
        if not sep or not dirs:
            p.error(f"--run: expected LABEL=DIR[,DIR...], got {item!r}")
        curves.append(controller_curves(label, dirs.split(","), tuple(args.tags)))
    path = plot(curves, tuple(args.tags), args.out)
    sys.stdout.write(markdown(curves, tuple(args.tags)))
    sys.stdout.write(f"plot: {path}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
