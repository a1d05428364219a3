"""The commands benchmarks/tracking_ablation.py gives each variant's training."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import tracking_ablation


def _args(tmp_path: Path, overrides: list[str]) -> argparse.Namespace:
    return argparse.Namespace(
        out=str(tmp_path),
        resume_from=None,
        samples=1000,
        init_from=None,
        num_envs=8,
        seed=3,
        set=overrides,
    )


def test_every_variant_gets_the_same_overrides_and_its_own_switch(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(subprocess, "run", lambda cmd, **kw: calls.append(cmd))
    overrides = ["env.disturbances.promote_tracking=0.45", "env.rewards.tracking_lin_vel=2.0"]
    for variant in ("full", "no-both"):
        tracking_ablation.train(variant, _args(tmp_path, overrides))
    for variant, cmd in zip(("full", "no-both"), calls, strict=True):
        assert cmd[cmd.index("--ablation") + 1] == variant
        assert cmd[cmd.index("--samples") + 1] == "1000"
        assert cmd[cmd.index("--seed") + 1] == "3"
        assert cmd[cmd.index("--num-envs") + 1] == "8"
        sets = [cmd[i + 1] for i, a in enumerate(cmd) if a == "--set"]
        assert sets == overrides
        assert cmd[cmd.index("--out") + 1] == str(tmp_path / variant)


def test_no_overrides_gives_no_set_option(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(subprocess, "run", lambda cmd, **kw: calls.append(cmd))
    tracking_ablation.train("no-vel", _args(tmp_path, []))
    assert "--set" not in calls[0]
