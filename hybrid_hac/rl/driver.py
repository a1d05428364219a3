"""The training loop both stages run: progress bar, TensorBoard, a clean stop on a
signal, checkpoints on a cadence and at the end.

A stage supplies a :class:`TrainingRun`: its state, one iteration (rollout and update)
and the checkpoint that holds all of it; :func:`drive` runs it to a sample budget::

    path = drive(run, cfg, out_dir)   # cfg: total_samples, checkpoint_interval_s, max_wall_time_s

Stopping: SIGTERM or SIGINT (``kill <pid>``, Ctrl-C) finishes the current iteration
and writes the checkpoint; so do the wall-time limit and the end of the budget. In a
data-parallel run (:mod:`hybrid_hac.rl.distributed`) the ranks stop together and rank
0 alone writes the checkpoint and TensorBoard files. The checkpoint is written
atomically (:func:`hybrid_hac.policy.checkpoint.save_checkpoint`), so an interruption
at any moment leaves the previous one intact.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Protocol

from tqdm import tqdm

from hybrid_hac.policy.checkpoint import save_checkpoint
from hybrid_hac.rl import distributed

__all__ = ["Budget", "StopFlag", "TrainingRun", "drive", "episode_metrics"]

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
    last_ckpt = start = time.monotonic()
    stop = StopFlag()
    try:
        while run.samples < total_samples:
            before = run.samples
            metrics = run.iterate()
            if writer is not None:
                for k, v in metrics.items():
                    writer.add_scalar(k, v, run.samples)
            bar.update(run.samples - before)
            bar.set_postfix(**_postfix(metrics, postfix or {}))
            if main and time.monotonic() - last_ckpt > checkpoint_interval_s:
                save_checkpoint(run.checkpoint(), path)
                last_ckpt = time.monotonic()
            late = max_wall_time_s is not None and time.monotonic() - start > max_wall_time_s
            if distributed.any_true(late or stop.requested):  # all ranks stop together
                if late:
                    log.info("wall-time limit reached")
                break
    finally:
        if main:
            save_checkpoint(run.checkpoint(), path)
        stop.restore()
        bar.close()
        if writer is not None:
            writer.close()
        run.close()
    if stop.requested:
        log.info("stopped by signal at %d samples; checkpoint %s", run.samples, path)
    return path
