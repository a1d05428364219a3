"""The baselines' card: every controller's budget and Table II columns from tiny runs."""

from __future__ import annotations

import tomllib

from hybrid_hac.config import from_dict, replace
from hybrid_hac.experiments.baseline_card import main
from hybrid_hac.rl.paloco_train import train_paloco
from hybrid_hac.rl.presets import preset_path
from hybrid_hac.rl.train import LowLevelConfig, NetworkConfig, train_low

TINY_NET = NetworkConfig(
    encoder_hidden=(16,), actor_hidden=(16,), critic_hidden=(16,), decoder_hidden=(8,)
)


def _low(preset: str, out):
    with preset_path(preset).open("rb") as f:
        cfg = from_dict(LowLevelConfig, tomllib.load(f))
    cfg = replace(
        cfg,
        env=replace(cfg.env, num_envs=4, num_threads=1),
        network=TINY_NET,
        num_steps_per_env=8,
        total_samples=32,
        torch_threads=1,
        checkpoint_interval_s=1e9,
    )
    train_low(cfg, out, progress=False)


def test_the_card_states_each_budget_and_runs_every_column(tmp_path, tiny_paloco):
    def _paloco(stage, out, init=None):  # 32 samples per iteration: 2 + 1 + 2 iterations
        return train_paloco(tiny_paloco(stage, budget=160), out, init_from=init, progress=False)

    runs = tmp_path / "runs"
    _low("hac_low_scratch", runs / "hac_low_scratch")
    _low("dcc", runs / "dcc")
    t = _paloco("teacher", runs / "paloco_teacher")
    s = _paloco("student", runs / "paloco_student", t)
    _paloco("residual", runs / "paloco_residual", s)
    card = tmp_path / "docs" / "card.md"
    args = ["--runs", str(runs), "--num-envs", "1", "--out", str(tmp_path / "eval")]
    assert main([*args, "--card", str(card), "--episode-length", "0.3"]) == 0
    text = card.read_text()
    # samples per stage: 32 for the low-level runs; PA-LOCO 64 + 32 + 64 = 160
    assert "| hac-low-scratch | 0.00 | 0.00 |" in text
    assert "| pa-loco | 0.00 | 0.00 + 0.00 + 0.00 |" in text
    assert (card.parent / "img" / "baseline_training.png").is_file()
    for name in ("table2-instant", "table2-constant"):
        assert f"### {name}" in text
    # the tables' command names every column and the checkpoints they read
    assert "--controllers dcc pa-loco hac-low-scratch hac-low hac" in text
    assert f"--baseline pa-loco={runs / 'paloco_residual' / 'checkpoint.pt'}" in text
    assert "| Metric | paper DCC | paper PA-LOCO | paper HAC-Low | paper HAC | dcc |" in text
