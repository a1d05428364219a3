"""Pooling the tracking ablation over terrain seeds (hybrid_hac/experiments/ablation_seeds.py)."""

from __future__ import annotations

from hybrid_hac.experiments.ablation_seeds import pool
from hybrid_hac.experiments.tracking_ablation import VARIANTS


def _est(force: float, vel: float) -> dict:
    return {"learned": {"force": {"rmse": force}, "velocity": {"rmse": vel}}}


def _run(whole: dict, survival: dict, phase0: dict, force0: float = 1.0) -> dict:
    """Every variant's metrics as the runner reports them; each head reads ``force0`` N
    and 0.1 m/s in the phase, 2 ``force0`` N and 0.2 m/s over the episode (the pool
    must drop the ablated heads' numbers itself)."""
    return {
        "results": {
            v: {
                "phases": [
                    {
                        "start": 0.0,
                        "end": 2.0,
                        "lin_vel_rmse": phase0[v],
                        "estimation": _est(force0, 0.1),
                    }
                ],
                "tracking": {"lin_vel_rmse": whole[v]},
                "estimation": _est(2 * force0, 0.2),
                "survival_rate": survival[v],
            }
            for v in whole
        }
    }


def test_pool_gives_mean_and_range_and_counts_the_ordering_seed_by_seed():
    # seed A: full best, no-both worst; seed B: no-force best, full worst.
    a = _run(
        {"full": 0.60, "no-vel": 0.70, "no-force": 0.65, "no-both": 0.80},
        {"full": 0.5, "no-vel": 0.25, "no-force": 0.75, "no-both": 1.0},
        {"full": 0.4, "no-vel": None, "no-force": 0.5, "no-both": 0.3},
        force0=2.0,
    )
    b = _run(
        {"full": 0.80, "no-vel": 0.70, "no-force": 0.55, "no-both": 0.62},
        {"full": 1.0, "no-vel": 0.75, "no-force": 0.25, "no-both": 0.5},
        {"full": 0.6, "no-vel": None, "no-force": 0.7, "no-both": 0.5},
        force0=4.0,
    )
    table, o = pool([a, b])
    rows = {line.split(" | ")[0]: line.split(" | ")[1:] for line in table.splitlines()}
    # full: whole (0.60 + 0.80) / 2 = 0.70; no-both (0.80 + 0.62) / 2 = 0.71
    assert rows["| whole episode tracking RMSE (m/s)"][0] == "0.700 [0.600, 0.800]"
    assert rows["| whole episode tracking RMSE (m/s)"][3] == "0.710 [0.620, 0.800] |"
    assert rows["| survival (%)"][0] == "75.0 [50.0, 100.0]"
    assert rows["| 0-2 s tracking RMSE (m/s)"][1] == "n/a"  # no robot up in either seed
    # a seed on which no robot is up in 0-2 s: the cell says on how many seeds it stands
    half = {v: 0.5 for v in VARIANTS}
    partial = _run(whole=half, survival=half, phase0={v: None for v in VARIANTS})
    rows_p = {ln.split(" | ")[0]: ln.split(" | ")[1:] for ln in pool([a, partial])[0].splitlines()}
    assert rows_p["| 0-2 s tracking RMSE (m/s)"][0] == "0.400 [0.400, 0.400] (1/2 seeds)"
    # heads: (2 + 4) / 2 = 3 N in the phase, (4 + 8) / 2 = 6 N over the episode; the
    # ablated heads give n/a (columns: full, no-vel, no-force, no-both)
    assert rows["| 0-2 s force-head RMSE (N)"][:3] == ["3.00 [2.00, 4.00]"] * 2 + ["n/a"]
    assert rows["| 0-2 s force-head RMSE (N)"][3] == "n/a |"
    assert rows["| 0-2 s velocity-head RMSE (m/s)"][:3] == ["0.100 [0.100, 0.100]", "n/a"] + [
        "0.100 [0.100, 0.100]"
    ]
    assert rows["| whole episode force-head RMSE (N)"][0] == "6.00 [4.00, 8.00]"
    assert rows["| whole episode velocity-head RMSE (m/s)"][1] == "n/a"
    # means: full 0.70, no-vel 0.70, no-force 0.60, no-both 0.71
    assert o["mean_best"] == "no-force" and o["mean_worst"] == "no-both"
    assert o["per_seed_best"] == ["full", "no-force"]
    assert o["per_seed_worst"] == ["no-both", "full"]
    assert o["seeds_full_best"] == 1 and o["seeds_both_removed_worst"] == 1
