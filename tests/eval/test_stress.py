"""Stress curves: the bound is the only thing that changes between runs; survival,
its interval and the breaking point come from the runs' own reports."""

from __future__ import annotations

import json

import pytest

from hybrid_hac.errors import ConfigError
from hybrid_hac.eval import load_scenario, scenario_from_dict
from hybrid_hac.eval.stress import stress_curve, stress_table, with_bound

TINY = {
    "name": "tiny-stress",
    "num_envs": 3,
    "episode_length": 1.2,
    "seed": 4,
    "noise": False,
    "randomization": False,
    "num_threads": 1,
    "controllers": ["hac-low"],
    "disturbances": {"random": {"kind": "force", "period": 0.4, "start": 0.2, "force_max": 10.0}},
}


def test_with_bound_changes_the_bound_and_nothing_else():
    s = load_scenario("table2-constant")
    t = with_bound(s, "force", 125.0)
    assert t.disturbances.random.force_max == 125.0
    assert t.name == "table2-constant-force-125"
    assert t.disturbances.random.impulse_lin_max == s.disturbances.random.impulse_lin_max
    assert (t.seed, t.num_envs, t.terrain, t.random_commands) == (
        s.seed,
        s.num_envs,
        s.terrain,
        s.random_commands,
    )
    i = with_bound(load_scenario("table2-instant"), "impulse", 3.5)
    assert i.disturbances.random.impulse_lin_max == 3.5


def test_a_scenario_without_that_protocol_is_refused():
    with pytest.raises(ConfigError, match=r"disturbances\.random\.kind.*table2-instant"):
        with_bound(load_scenario("table2-constant"), "impulse", 2.0)
    with pytest.raises(ConfigError, match="has none"):
        with_bound(load_scenario("cable-pulley"), "force", 50.0)
    with pytest.raises(ConfigError, match="increasing"):
        stress_curve(load_scenario("table2-constant"), "force", [100.0, 50.0])


def test_the_curve_collects_each_runs_survival(tmp_path, random_low_checkpoint):
    low = random_low_checkpoint
    s = scenario_from_dict(TINY)
    result = stress_curve(s, "force", [0.0, 400.0], out_dir=tmp_path / "out", low=low)
    c = result["controllers"]["hac-low"]
    for k, b in enumerate((0, 400)):
        run = json.loads((tmp_path / "out" / f"force_{b}" / "metrics.json").read_text())
        m = run["controllers"]["hac-low"]
        assert run["scenario"]["disturbances"]["random"]["force_max"] == b
        assert c["survival"][k] == m["survival_rate"]
        assert (c["ci95_low"][k], c["ci95_high"][k]) == (
            m["survival_ci95_low"],
            m["survival_ci95_high"],
        )
    assert json.loads((tmp_path / "out" / "stress_force.json").read_text())["bounds"] == [
        0.0,
        400.0,
    ]
    assert (tmp_path / "out" / "stress_force.md").read_text() == stress_table(result)


def test_the_table_and_the_breaking_point():
    result = {
        "scenario": "s",
        "kind": "force",
        "unit": "N",
        "bounds": [50.0, 100.0],
        "num_envs": 10,
        "break_survival": 0.9,
        "controllers": {
            "a": {"survival": [1.0, 0.8], "ci95_low": [0.72, 0.49], "ci95_high": [1.0, 0.94],
                  "breaks_at": 100.0},
            "b": {"survival": [1.0, 0.9], "ci95_low": [0.72, 0.6], "ci95_high": [1.0, 0.98],
                  "breaks_at": None},
        },
    }  # fmt: skip
    lines = stress_table(result).splitlines()
    assert lines[2] == "| bound (N) | a | b |"
    assert lines[4] == "| 50 | 100.0 [72.0, 100.0] | 100.0 [72.0, 100.0] |"
    assert lines[5] == "| 100 | 80.0 [49.0, 94.0] | 90.0 [60.0, 98.0] |"
    assert lines[6] == "| below 90 % from | 100 | - |"
