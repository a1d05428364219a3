"""The training loop both stages run: progress bar, TensorBoard, a clean stop on a
signal, checkpoints on a cadence and at the end, and every iteration's metrics kept in
the checkpoint (:class:`MetricLog`).

A stage supplies a :class:`TrainingRun`: its state, one iteration (rollout and update)
and the checkpoint that holds all of it; :func:`drive` runs it to a sample budget::

    path = drive(run, cfg, out_dir)   # cfg: total_samples, checkpoint_interval_s, max_wall_time_s

Stopping: SIGTERM or SIGINT (``kill <pid>``, Ctrl-C) finishes the current iteration
and writes the checkpoint; so do the wall-time limit and the end of the budget. In a
data-parallel run (:mod:`hybrid_hac.rl.distributed`) the ranks stop together and rank
0 alone writes the checkpoint and TensorBoard files. The checkpoint is written
atomically (:func:`hybrid_hac.policy.checkpoint.save_checkpoint`), so an interruption
at any moment leaves the previous one intact.

The TensorBoard files stay on the machine that wrote them; a run resumed elsewhere
from its checkpoint alone would lose the curves of its earlier part. So the checkpoint
also carries every iteration's metrics (``metric_log``: float32 per tag, NaN where an
iteration did not log it, about 0.4 MB for 2,500 iterations of 40 tags), and
:mod:`hybrid_hac.experiments.training_curves` reads them where the event files miss
part of a run. A checkpoint from before the log, resumed in the folder whose ``tb/``
holds its events, begins its log from them.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Protocol

import torch
from tqdm import tqdm

from hybrid_hac.policy.checkpoint import save_checkpoint
from hybrid_hac.rl import distributed

__all__ = [
    "Budget",
    "MetricLog",
    "StopFlag",
    "TrainingRun",
    "drive",
    "episode_metrics",
    "read_event_scalars",
]

log = logging.getLogger(__name__)


class TrainingRun(Protocol):
    """What :func:`drive` needs of a stage's run."""

    samples: int
    """Environment samples so far (robots x policy steps)."""

    def iterate(self) -> dict[str, float]:
        """One rollout and update; advances :attr:`samples`; returns scalar metrics."""
        ...

    def checkpoint(self) -> dict:
        """Everything a resumed run needs (a :func:`save_checkpoint` mapping)."""
        ...

    def close(self) -> None:
        """Release the simulator."""
        ...


def read_event_scalars(
    tb_dir: str | Path, tags: tuple[str, ...] | None = None
) -> dict[str, dict[int, float]]:
    """``{tag: {step: value}}`` of the scalars in the TensorBoard files of ``tb_dir``
    (``tags``: only those; None: all). A step logged twice (a resumed run that re-logged
    it) keeps the value written last. A folder without event files gives ``{}``."""
    tb_dir = Path(tb_dir)
    if not tb_dir.is_dir() or not any(tb_dir.glob("events.out.tfevents.*")):
        return {}
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(tb_dir), size_guidance={"scalars": 0})
    acc.Reload()
    have = acc.Tags().get("scalars", [])
    out: dict[str, dict[int, float]] = {}
    for tag in have if tags is None else [t for t in tags if t in have]:
        by_step: dict[int, float] = {}
        for ev in acc.Scalars(tag):  # file order: the later of a re-logged step wins
            by_step[int(ev.step)] = float(ev.value)
        out[tag] = by_step
    return out


class MetricLog:
    """Every iteration's scalar metrics on the samples axis, for the checkpoint.

    Args:
        state: a :meth:`state_dict` to continue (a resumed run's ``metric_log``).
    """

    def __init__(self, state: dict | None = None):
        self.samples: list[int] = []
        self.values: dict[str, list[float]] = {}
        if state:
            self.samples = [int(x) for x in torch.as_tensor(state["samples"]).tolist()]
            n = len(self.samples)
            for tag, col in state["values"].items():
                vals = torch.as_tensor(col, dtype=torch.float32).tolist()
                if len(vals) != n:
                    raise ValueError(
                        f"metric_log[{tag!r}]: expected {n} values (one per iteration), "
                        f"got {len(vals)}"
                    )
                self.values[str(tag)] = vals

    @classmethod
    def from_events(cls, tb_dir: str | Path, upto: int) -> MetricLog:
        """A log begun from the TensorBoard files in ``tb_dir`` (steps <= ``upto``): for a
        checkpoint written before the log existed, resumed where its events are."""
        out = cls()
        rows: dict[int, dict[str, float]] = {}
        for tag, by_step in read_event_scalars(tb_dir).items():
            for step, value in by_step.items():
                if step <= upto:
                    rows.setdefault(step, {})[tag] = value
        for step in sorted(rows):
            out.append(step, rows[step])
        return out

    def append(self, samples: int, metrics: dict[str, float]) -> None:
        """One iteration's metrics at ``samples``; a tag new to the log gets NaN before."""
        n = len(self.samples)
        for tag in metrics:
            if tag not in self.values:
                self.values[tag] = [float("nan")] * n
        for tag, col in self.values.items():
            col.append(float(metrics.get(tag, float("nan"))))
        self.samples.append(int(samples))

    def series(self, tag: str) -> list[tuple[int, float]]:
        """``[(samples, value)]`` of the iterations that logged ``tag``."""
        if tag not in self.values:
            return []
        return [(s, v) for s, v in zip(self.samples, self.values[tag], strict=True) if v == v]

    def state_dict(self) -> dict:
        """Tensors only (``torch.load(weights_only=True)`` reads them)."""
        return {
            "samples": torch.tensor(self.samples, dtype=torch.int64),
            "values": {k: torch.tensor(v, dtype=torch.float32) for k, v in self.values.items()},
        }


class StopFlag:
    """SIGTERM/SIGINT ask the loop to stop after the current iteration (and checkpoint).

    A background job started with ``&`` ignores SIGINT, so SIGTERM is the way to stop
    it cleanly: ``kill <pid>``. Outside the main thread no handler is installed.
    """

    def __init__(self):
        import signal
        import threading

        self.requested = False
        self._old = {}
        if threading.current_thread() is not threading.main_thread():
            return
        for sig in (signal.SIGTERM, signal.SIGINT):
            self._old[sig] = signal.signal(sig, self._handle)

    def _handle(self, signum, frame) -> None:
        log.warning("signal %d: stopping after this iteration", signum)
        self.requested = True

    def restore(self) -> None:
        import signal

        for sig, old in self._old.items():
            signal.signal(sig, old)


class Budget(Protocol):
    """The three fields of a stage's config that the loop reads."""

    total_samples: int
    """The sample budget."""
    checkpoint_interval_s: float
    """Wall time between checkpoints [s]."""
    max_wall_time_s: float | None
    """Stop after this long [s], or ``None``."""


def episode_metrics(infos: list[dict]) -> dict[str, float]:
    """``{"episode/<key>": mean}`` over the ended-episode summaries of one iteration
    (each the ``info["episode"]`` of a step that ended some; a key only some of them
    have is averaged over those)."""
    out: dict[str, float] = {}
    for k in set().union(*infos) if infos else ():
        out[f"episode/{k}"] = sum(e[k] for e in infos if k in e) / sum(k in e for e in infos)
    return out


def _postfix(metrics: dict[str, float], extra: dict[str, str]) -> dict[str, str]:
    """The progress bar's fields: samples per second, reward per second, ``extra``."""
    out = {
        "sps": f"{metrics.get('perf/samples_per_s', float('nan')):.0f}",
        "rew": f"{metrics.get('train/mean_reward_per_s', float('nan')):.3f}",
    }
    for label, name in extra.items():
        digits = 2 if "level" in name else 3
        out[label] = f"{metrics.get(name, float('nan')):.{digits}f}"
    return out


def drive(
    run: TrainingRun,
    budget: Budget,
    out_dir: str | Path,
    *,
    progress: bool = True,
    postfix: dict[str, str] | None = None,
    metric_log: dict | None = None,
    resumed: bool = False,
) -> Path:
    """Run ``run`` until the budget's samples, a stop signal or its wall-time limit.

    Args:
        run: the stage's run (restored or fresh).
        budget: the stage's config (:class:`Budget`'s fields).
        out_dir: holds ``checkpoint.pt`` and the TensorBoard files (``tb/``).
        progress: show a tqdm bar.
        postfix: the bar's fields beyond throughput (``sps``) and reward per second
            (``rew``): ``{label: metric name}``, each shown with 3 decimals (2 for
            names holding "level").
        metric_log: the resumed checkpoint's ``metric_log`` (the log goes on from it).
        resumed: ``run`` was restored from a checkpoint (one without a ``metric_log``
            begins its log from the events in ``out_dir/tb``; a fresh run never does).

    Returns:
        ``out_dir / "checkpoint.pt"`` (written on every way out, exceptions included).
    """
    from torch.utils.tensorboard import SummaryWriter

    total_samples = budget.total_samples
    checkpoint_interval_s = budget.checkpoint_interval_s
    max_wall_time_s = budget.max_wall_time_s
    main = distributed.is_main()  # rank 0 writes; every rank steps
    out_dir = Path(out_dir)
    path = out_dir / "checkpoint.pt"
    writer = SummaryWriter(str(out_dir / "tb")) if main else None
    bar = tqdm(
        total=total_samples,
        initial=min(run.samples, total_samples),
        unit="sample",
        unit_scale=True,
        disable=not (progress and main),
        dynamic_ncols=True,
    )
    history = MetricLog(metric_log)
    if resumed and metric_log is None and main:  # a checkpoint from before the log
        history = MetricLog.from_events(out_dir / "tb", upto=run.samples)

    def state() -> dict:
        return {**run.checkpoint(), "metric_log": history.state_dict()}

    last_ckpt = start = time.monotonic()
    stop = StopFlag()
    try:
        while run.samples < total_samples:
            before = run.samples
            metrics = run.iterate()
            history.append(run.samples, metrics)
            if writer is not None:
                for k, v in metrics.items():
                    writer.add_scalar(k, v, run.samples)
            bar.update(run.samples - before)
            bar.set_postfix(**_postfix(metrics, postfix or {}))
            if main and time.monotonic() - last_ckpt > checkpoint_interval_s:
                save_checkpoint(state(), path)
                last_ckpt = time.monotonic()
            late = max_wall_time_s is not None and time.monotonic() - start > max_wall_time_s
            if distributed.any_true(late or stop.requested):  # all ranks stop together
                if late:
                    log.info("wall-time limit reached")
                break
    finally:
        if main:
            save_checkpoint(state(), path)
        stop.restore()
        bar.close()
        if writer is not None:
            writer.close()
        run.close()
    if stop.requested:
        log.info("stopped by signal at %d samples; checkpoint %s", run.samples, path)
    return path
