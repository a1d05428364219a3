"""Data-parallel scaling on this machine: one training process against ``--nproc`` ranks.

Stage one with its defaults, the same total number of robots and samples per iteration
either way: one process stepping ``--num-envs`` robots with ``--threads`` torch and
MuJoCo threads, against ``--nproc`` ranks (``hybrid-hac train low --nproc``, gloo on
CPU) stepping ``num_envs / nproc`` robots each with ``threads / nproc`` threads (a rank
per core). Each runs ``--iterations`` iterations from scratch into a temporary folder;
the figure is the median of TensorBoard's ``perf/samples_per_s`` (all ranks' samples
over the iteration's wall time) after the first iteration, which compiles and warms up.

    python benchmarks/bench_ranks.py [--num-envs 1024] [--nproc 2] [--threads 2]
        [--iterations 6] [--json F]

Last line: ``ranks_scaling=<x>``, the ranks' samples/s over the single process's.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _samples_per_s(tb: Path) -> list[float]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    values = []
    for f in sorted(tb.glob("events.out.tfevents.*")):
        acc = EventAccumulator(str(f), size_guidance={"scalars": 0})
        acc.Reload()
        if "perf/samples_per_s" in acc.Tags()["scalars"]:
            values += [e.value for e in acc.Scalars("perf/samples_per_s")]
    return values


def _train(nproc: int, num_envs: int, threads: int, iterations: int) -> dict:
    out = Path(tempfile.mkdtemp(prefix=f"bench_ranks_{nproc}_"))
    per_rank = num_envs // nproc
    samples = per_rank * nproc * 24 * iterations
    cmd = [sys.executable, "-m", "hybrid_hac.cli", "train", "low", "--num-envs", str(per_rank),
           "--samples", str(samples), "--out", str(out), "--no-progress",
           "--set", f"torch_threads={max(1, threads // nproc)}",
           "--set", f"env.num_threads={max(1, threads // nproc)}"]  # fmt: skip
    if nproc > 1:
        cmd += ["--nproc", str(nproc)]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    sps = _samples_per_s(out / "tb")
    return {
        "nproc": nproc,
        "robots_per_rank": per_rank,
        "threads_per_rank": max(1, threads // nproc),
        "iterations": len(sps),
        "samples_per_s": sps,
        "median_after_first": statistics.median(sps[1:]) if len(sps) > 1 else float("nan"),
        "wall_s": wall,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--num-envs", type=int, default=1024, help="robots in all")
    ap.add_argument("--nproc", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2, help="threads in all")
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--json")
    args = ap.parse_args()
    one = _train(1, args.num_envs, args.threads, args.iterations)
    many = _train(args.nproc, args.num_envs, args.threads, args.iterations)
    ratio = many["median_after_first"] / one["median_after_first"]
    print(f"| processes | robots each | threads each | samples/s (median of {args.iterations - 1}) "
          "| wall s |")  # fmt: skip
    print("| ---: | ---: | ---: | ---: | ---: |")
    for r in (one, many):
        print(f"| {r['nproc']} | {r['robots_per_rank']} | {r['threads_per_rank']} "
              f"| {r['median_after_first']:,.0f} | {r['wall_s']:.0f} |")  # fmt: skip
    if args.json:
        Path(args.json).write_text(json.dumps({"args": vars(args), "runs": [one, many],
                                               "ranks_scaling": ratio}, indent=1))  # fmt: skip
    print(f"ranks_scaling={ratio:.3f}")


if __name__ == "__main__":
    main()
