"""`hybrid-hac demo` end to end with the shipped checkpoint; asserts on its JSON."""

from __future__ import annotations

import json

import pytest

from hybrid_hac.cli import main
from hybrid_hac.policy.checkpoint import ASSETS_DIR


@pytest.mark.skipif(not (ASSETS_DIR / "go1_low.pt").is_file(), reason="no shipped go1_low.pt")
def test_demo_runs_and_reports(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--num-envs", "1", "--no-video", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| Metrics | hac-low | hac-hybrid |" in printed
    report = json.loads((out / "metrics.json").read_text())
    assert report["scenario"]["name"] == "cable-pulley"
    low, hyb = report["controllers"]["hac-low"], report["controllers"]["hac-hybrid"]
    for c in (low, hyb):
        assert 0.0 <= c["survival_rate"] <= 1.0
        assert c["peak_joint_torque"] > 0.0
        assert c["num_robots"] == 1
    # the hybrid controller reports its supervisor's modes; their shares add up to 1
    assert sum(hyb["mode_shares"].values()) == pytest.approx(1.0)
    # the 44 N cable pull is seen by the model-based observer of the hybrid controller
    assert hyb["estimation"]["observer"]["force"]["coverage"] > 0.5
    for name in ("force_hac-low", "force_hac-hybrid", "tracking", "torque_power"):
        assert (out / "plots" / f"{name}.png").is_file()
