"""Data-parallel training with ``torch.distributed``: every rank steps its own robots
and computes its own returns; the ranks agree on everything that the update reads.

Launch with ``torchrun`` (it sets ``RANK``, ``WORLD_SIZE``, ``MASTER_ADDR`` and
``MASTER_PORT``)::

    torchrun --standalone --nproc-per-node 2 -m hybrid_hac.cli train low --out runs/low2
    hybrid-hac train low --nproc 2 --out runs/low2            # the same, launched for you

or across machines with ``torchrun --nnodes ... --rdzv-endpoint ...``. The backend is
gloo on CPU and NCCL on GPUs. What the ranks share, as RSL-RL's and Isaac Lab's
multi-GPU training do:

* the initial parameters (broadcast from rank 0);
* the gradient of every mini-batch (averaged over the ranks before clipping: with
  equal mini-batch sizes this is the gradient of the concatenated mini-batch; a loss
  that is a mean over a masked subset, the reconstruction's over the valid next
  observations, weighs the ranks equally, as RSL-RL does);
* the mini-batch's KL (averaged) and the KL-adaptive learning rate (rank 0's, broadcast);
* the advantages' standardization (the mean and standard deviation of all ranks'
  samples) and the observation normalizers' statistics (every rank merges all ranks'
  samples);
* the decision to stop (any rank's signal or wall-time limit stops all of them).

Each rank's environment has its own seed (the run's seed + rank) and its own
curricula. Rank 0 alone writes checkpoints and TensorBoard files; the sample count
is the sum over the ranks. A run resumes on any number of ranks: rank 0 restores the
robots it saved, the other ranks start their robots afresh, and every rank loads the
weights, optimizer and normalizers.

Outside a distributed launch every function here is a no-op (one process).
"""

from __future__ import annotations

import logging
import os

import torch
import torch.distributed as dist

__all__ = [
    "all_reduce_mean",
    "average_gradients",
    "broadcast_float",
    "broadcast_parameters",
    "global_mean_std",
    "is_distributed",
    "is_main",
    "rank",
    "setup",
    "teardown",
    "world_size",
    "any_true",
]

log = logging.getLogger(__name__)


def is_distributed() -> bool:
    """A process group with more than one rank is running."""
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def rank() -> int:
    """This process's rank (0 outside a distributed run)."""
    return dist.get_rank() if is_distributed() else 0


def world_size() -> int:
    """The number of ranks (1 outside a distributed run)."""
    return dist.get_world_size() if is_distributed() else 1


def is_main() -> bool:
    """Rank 0: the one that writes checkpoints and logs."""
    return rank() == 0


def setup(device: str | torch.device = "cpu") -> tuple[int, int]:
    """Join the process group a launcher describes (``WORLD_SIZE`` > 1), once.

    Returns:
        ``(rank, world_size)``; ``(0, 1)`` without a launcher.
    """
    if int(os.environ.get("WORLD_SIZE", "1")) <= 1 or not dist.is_available():
        return 0, 1
    if not dist.is_initialized():
        backend = "nccl" if torch.device(device).type == "cuda" else "gloo"
        dist.init_process_group(backend=backend)
        log.info("rank %d of %d (%s)", dist.get_rank(), dist.get_world_size(), backend)
    return rank(), world_size()


def teardown() -> None:
    """Leave the process group (if this process joined one)."""
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def all_reduce_mean(x: torch.Tensor) -> torch.Tensor:
    """The mean over the ranks of ``x`` (in place; ``x`` itself without a group)."""
    if is_distributed():
        dist.all_reduce(x, op=dist.ReduceOp.SUM)
        x /= dist.get_world_size()
    return x


def average_gradients(parameters: list[torch.Tensor]) -> None:
    """Replace every gradient by its mean over the ranks (one flat all-reduce)."""
    if not is_distributed():
        return
    grads = [p.grad for p in parameters if p.grad is not None]
    if not grads:
        return
    flat = torch.cat([g.reshape(-1) for g in grads])
    all_reduce_mean(flat)
    offset = 0
    for g in grads:
        n = g.numel()
        g.copy_(flat[offset : offset + n].view_as(g))
        offset += n


def broadcast_parameters(module: torch.nn.Module, src: int = 0) -> None:
    """Give every rank rank ``src``'s parameters and buffers."""
    if not is_distributed():
        return
    for t in list(module.parameters()) + list(module.buffers()):
        dist.broadcast(t.data, src)


def broadcast_float(value: float, src: int = 0) -> float:
    """Rank ``src``'s value of a float on every rank."""
    if not is_distributed():
        return float(value)
    t = torch.tensor([float(value)], dtype=torch.float64)
    dist.broadcast(t, src)
    return float(t.item())


def any_true(flag: bool) -> bool:
    """True on every rank when it is True on any rank (a collective stop decision)."""
    if not is_distributed():
        return bool(flag)
    t = torch.tensor([1.0 if flag else 0.0])
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return bool(t.item() > 0)


def global_mean_std(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and unbiased standard deviation of ``x``'s elements over all ranks (as
    ``x.mean()`` and ``x.std()`` of the ranks' samples concatenated; float64 sums)."""
    if not is_distributed():
        return x.mean(), x.std()
    x64 = x.detach().reshape(-1).to(torch.float64)
    s = torch.stack([torch.tensor(float(x64.numel()), dtype=torch.float64), x64.sum()])
    dist.all_reduce(s, op=dist.ReduceOp.SUM)
    n, total = s[0], s[1]
    mean = total / n
    sq = ((x64 - mean) ** 2).sum()
    dist.all_reduce(sq, op=dist.ReduceOp.SUM)
    std = torch.sqrt(sq / (n - 1))
    return mean.to(x.dtype), std.to(x.dtype)
