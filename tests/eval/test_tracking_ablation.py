"""The commands hybrid_hac/experiments/tracking_ablation.py gives each variant's training."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pytest

from hybrid_hac.experiments import tracking_ablation


def _args(tmp_path: Path, overrides: list[str]) -> argparse.Namespace:
    return argparse.Namespace(
        out=str(tmp_path),
        resume_from=str(tmp_path / "no_saved_states"),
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


def test_eval_only_takes_the_out_state_then_the_saved_one_else_names_the_path(tmp_path):
    out, saved = tmp_path / "out", tmp_path / "saved"
    saved.mkdir()
    (saved / "no-vel.pt").write_bytes(b"")
    args = argparse.Namespace(out=str(out), resume_from=str(saved))
    assert tracking_ablation.eval_checkpoint("no-vel", args) == saved / "no-vel.pt"
    (out / "no-vel").mkdir(parents=True)
    (out / "no-vel" / "checkpoint.pt").write_bytes(b"")
    assert tracking_ablation.eval_checkpoint("no-vel", args) == out / "no-vel" / "checkpoint.pt"
    with pytest.raises(SystemExit, match=r"variant 'full' at .*saved/full\.pt"):
        tracking_ablation.eval_checkpoint("full", args)
    no_saved = argparse.Namespace(out=str(out), resume_from=None)
    with pytest.raises(SystemExit, match=r"out/full/checkpoint\.pt"):
        tracking_ablation.eval_checkpoint("full", no_saved)


def _metrics(whole: float) -> dict:
    est = {"learned": {"force": {"rmse": 5.0}, "velocity": {"rmse": 0.2}}}
    return {
        "phases": [{"start": 0.0, "end": 10.0, "lin_vel_rmse": whole, "estimation": est}],
        "tracking": {"lin_vel_rmse": whole},
        "estimation": est,
        "survival_rate": 1.0,
        "samples": 1000,
        "init_from": None,
    }


def test_seeds_evaluates_each_seed_and_pools_them(tmp_path, monkeypatch):
    # seed 7: full best, no-both worst; seed 8: no-vel best, full worst
    rmse = {
        7: {"full": 0.5, "no-vel": 0.6, "no-force": 0.7, "no-both": 0.8},
        8: {"full": 0.9, "no-vel": 0.4, "no-force": 0.6, "no-both": 0.7},
    }
    seen = []

    def evaluate(ckpts, sc, out, num_envs):
        seen.append((sc.name, sc.seed, num_envs))
        return {v: _metrics(rmse[sc.seed][v]) for v in ckpts}

    monkeypatch.setattr(tracking_ablation, "evaluate", evaluate)
    for v in tracking_ablation.VARIANTS:  # --eval-only needs a state per variant to exist
        (tmp_path / v).mkdir()
        (tmp_path / v / "checkpoint.pt").write_bytes(b"")
    out = tmp_path / "res.json"
    argv = ["tracking_ablation.py", "--eval-only", "--out", str(tmp_path), "--seeds", "7", "8"]
    monkeypatch.setattr(sys, "argv", argv + ["--eval-envs", "4", "--json", str(out)])
    tracking_ablation.main()
    assert seen == [("tracking-ablation", 7, 4), ("tracking-ablation", 8, 4)]
    res = json.loads(out.read_text())
    assert res["seeds"] == [7, 8]
    assert [r["ordering"]["best"] for r in res["runs"]] == ["full", "no-vel"]
    # pooled means: full 0.70, no-vel 0.50, no-force 0.65, no-both 0.75
    assert res["ordering"]["mean_best"] == "no-vel"
    assert res["ordering"]["mean_worst"] == "no-both"
    assert res["ordering"]["seeds_full_best"] == 1
    assert "| whole episode tracking RMSE (m/s) | 0.700 [0.500, 0.900] |" in res["table"]
    # the no-force column has no force-head figure on either seed
    row = next(x for x in res["table"].splitlines() if x.startswith("| 0-10 s force-head"))
    assert row.split(" | ")[3] == "n/a"


def test_reach_reads_the_curricula_of_a_training_state():
    import numpy as np

    enabled = np.zeros((21, 21), bool)
    enabled[5:17, 8:13] = True  # rows 5..16: vx edges -2 + 5 * 4/21 .. -2 + 17 * 4/21
    state = {
        "config": {"env": {"commands": {}}},
        "env": {"velocity_curriculum": {"enabled": enabled}},
        "metrics": {"episode/disturbance_level": 0.5, "episode/terrain_level": 2.5},
    }
    r = tracking_ablation._reach(state)
    assert r["forward_edge"] == pytest.approx(26 / 21)
    assert (r["disturbance_level"], r["terrain_level"]) == (0.5, 2.5)
    # a policy-only checkpoint has no training state to read
    assert tracking_ablation._reach({"config": {}}) == {
        "forward_edge": None,
        "disturbance_level": None,
        "terrain_level": None,
    }
