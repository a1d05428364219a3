"""Training curves across a controller's stages share one sample axis."""

from __future__ import annotations

import numpy as np

from hybrid_hac.experiments.training_curves import controller_curves, main, markdown
from hybrid_hac.rl.paloco_train import train_paloco


def test_stages_are_shifted_by_the_samples_before_them(tmp_path, capsys, tiny_paloco):
    _cfg = tiny_paloco  # 32 samples per iteration, budget 320: 4 + 2 + 4 iterations
    t = train_paloco(_cfg("teacher"), tmp_path / "t", progress=False)
    s = train_paloco(_cfg("student"), tmp_path / "s", init_from=t, progress=False)
    train_paloco(_cfg("residual"), tmp_path / "r", init_from=s, progress=False)
    dirs = [tmp_path / "t", tmp_path / "s", tmp_path / "r"]
    tags = ("train/mean_reward_per_s", "loss/surrogate", "loss/distill_latent")
    c = controller_curves("pa-loco", dirs, tags)
    assert c.stage_samples == (128, 64, 128) and c.samples == 320
    reward = c.scalars["train/mean_reward_per_s"]
    np.testing.assert_array_equal(reward[:, 0], 32 * np.arange(1, 11))
    # PPO losses only in the teacher and residual stages, distillation only in between
    np.testing.assert_array_equal(
        c.scalars["loss/surrogate"][:, 0], [32, 64, 96, 128, 224, 256, 288, 320]
    )
    np.testing.assert_array_equal(c.scalars["loss/distill_latent"][:, 0], [160, 192])
    assert c.last("loss/distill_latent") == c.scalars["loss/distill_latent"][-1, 1]
    assert np.isnan(c.last("no/such"))
    table = markdown([c], tags)
    assert "| pa-loco | 0.00 | 0.00 + 0.00 + 0.00 |" in table
    out = tmp_path / "curves.png"
    assert main(["--run", "pa-loco=" + ",".join(map(str, dirs)), "--out", str(out)]) == 0
    assert out.stat().st_size > 1000
    assert "plot:" in capsys.readouterr().out
