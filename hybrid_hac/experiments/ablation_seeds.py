"""Pool ``tracking_ablation.py --json`` results of several scenario seeds into one table.

    python -m hybrid_hac.experiments.ablation_seeds RESULT.json [RESULT.json ...] [--md FILE]

Each file is one evaluation of the four variants (the same checkpoints) on one
terrain seed of the ``tracking-ablation`` scenario, or several (``tracking_ablation.py
--seeds``, which pools them itself with :func:`pool`). One seed is one terrain tile, and
the figures move with it by more than the variants differ, so the table gives, per
variant, the mean over the seeds and the range ``[min, max]`` (tracking RMSE and the
learned heads' errors per phase, "n/a" where a head is ablated or no robot is up;
survival); the paper's ordering is judged on the mean whole-episode tracking RMSE and,
seed by seed, counted (how many seeds have the full policy best, and
both estimates removed worst).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from hybrid_hac.experiments.tracking_ablation import LABELS, REACH_ROWS, VARIANTS, head_rmse


def _cell(vals: list[float | None], nd: int) -> str:
    """``mean [min, max]`` over the seeds with a figure, ``(k/n seeds)`` appended when
    only k of the n have one (no robot up in the phase on the others)."""
    xs = [v for v in vals if v is not None]
    if not xs:
        return "n/a"
    mean = sum(xs) / len(xs)
    cell = f"{mean:.{nd}f} [{min(xs):.{nd}f}, {max(xs):.{nd}f}]"
    return cell if len(xs) == len(vals) else f"{cell} ({len(xs)}/{len(vals)} seeds)"


def pool(runs: list[dict]) -> tuple[str, dict]:
    """``(Markdown table, ordering)`` of the runs (``tracking_ablation.py`` JSON dicts)."""
    for r in runs:
        missing = [v for v in VARIANTS if v not in r["results"]]
        if missing:
            raise SystemExit(f"a result lacks the variants {missing}")
    phases = runs[0]["results"]["full"]["phases"]
    lines = [
        "| mean [min, max] over seeds | " + " | ".join(LABELS[v] for v in VARIANTS) + " |",
        "| --- |" + " ---: |" * len(VARIANTS),
    ]
    rows = (
        ("tracking RMSE (m/s)", lambda m, v: m.get("lin_vel_rmse"), 3),
        ("force-head RMSE (N)", lambda m, v: head_rmse(m, "force", v), 2),
        ("velocity-head RMSE (m/s)", lambda m, v: head_rmse(m, "velocity", v), 3),
    )
    for k, ph in enumerate(phases):
        for label, get, nd in rows:
            vals = {v: [get(r["results"][v]["phases"][k], v) for r in runs] for v in VARIANTS}
            row = " | ".join(_cell(vals[v], nd) for v in VARIANTS)
            lines.append(f"| {ph['start']:g}-{ph['end']:g} s {label} | {row} |")
    whole = {v: [r["results"][v]["tracking"]["lin_vel_rmse"] for r in runs] for v in VARIANTS}
    surv = {v: [100.0 * r["results"][v]["survival_rate"] for r in runs] for v in VARIANTS}
    lines.append(
        "| whole episode tracking RMSE (m/s) | "
        + " | ".join(_cell(whole[v], 3) for v in VARIANTS)
        + " |"
    )
    for label, get, nd in rows[1:]:
        vals = {v: [get(r["results"][v], v) for r in runs] for v in VARIANTS}
        lines.append(
            f"| whole episode {label} | " + " | ".join(_cell(vals[v], nd) for v in VARIANTS) + " |"
        )
    lines.append("| survival (%) | " + " | ".join(_cell(surv[v], 1) for v in VARIANTS) + " |")
    # the checkpoints' own record: the same on every seed, so the first run's
    first = runs[0]["results"]
    for label, get, nd in (
        ("training samples (M)", lambda r: r.get("samples", 0) / 1e6, 2),
        *(
            (label, lambda r, key=key: (r.get("reach") or {}).get(key), nd)
            for label, key, nd in REACH_ROWS
        ),
    ):
        vals = [get(first[v]) for v in VARIANTS]
        cells = ["n/a" if x is None else f"{x:.{nd}f}" for x in vals]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    mean = {v: sum(whole[v]) / len(whole[v]) for v in VARIANTS}
    per_seed_best = [min(VARIANTS, key=lambda v, i=i: whole[v][i]) for i in range(len(runs))]
    per_seed_worst = [max(VARIANTS, key=lambda v, i=i: whole[v][i]) for i in range(len(runs))]
    ordering = {
        "seeds": len(runs),
        "mean_best": min(mean, key=mean.get),
        "mean_worst": max(mean, key=mean.get),
        "seeds_full_best": per_seed_best.count("full"),
        "seeds_both_removed_worst": per_seed_worst.count("no-both"),
        "per_seed_best": per_seed_best,
        "per_seed_worst": per_seed_worst,
    }
    return "\n".join(lines), ordering


def summary(o: dict) -> str:
    """One sentence on the pooled ordering ``o`` (the second value of :func:`pool`)."""
    return (
        f"{o['seeds']} seeds; by the mean whole-episode RMSE best: {o['mean_best']}, worst: "
        f"{o['mean_worst']}; full best on {o['seeds_full_best']} seed(s), both removed worst "
        f"on {o['seeds_both_removed_worst']} (per seed best {o['per_seed_best']}, worst "
        f"{o['per_seed_worst']})"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("results", nargs="+", help="tracking_ablation.py --json files")
    ap.add_argument("--md", help="write the table here")
    args = ap.parse_args()
    runs = []
    for f in args.results:
        d = json.loads(Path(f).read_text())
        runs.extend(d["runs"] if "runs" in d else [d])  # a --seeds file holds several
    table, o = pool(runs)
    print(f"{table}\n\n{summary(o)}")
    if args.md:
        Path(args.md).write_text(table + "\n")


if __name__ == "__main__":
    main()
