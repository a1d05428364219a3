"""Training curves across a controller's stages share one sample axis."""

from __future__ import annotations

import numpy as np
import pytest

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


def test_a_run_resumed_elsewhere_keeps_its_curves_in_the_checkpoint(tmp_path, tiny_paloco):
    """A stage trained to 64 samples, its TensorBoard files lost (another machine), then
    resumed from the checkpoint alone to 128: the curve still has all four iterations,
    the first two from the checkpoint's metric log equal to what TensorBoard had."""
    import shutil

    from hybrid_hac.experiments.training_curves import read_scalars, stage_scalars
    from hybrid_hac.policy.checkpoint import load_checkpoint

    tag = ("train/mean_reward_per_s",)
    first = train_paloco(tiny_paloco("teacher", budget=160), tmp_path / "a", progress=False)
    before = read_scalars(tmp_path / "a", tag)[tag[0]]
    assert before[:, 0].tolist() == [32, 64]
    moved = tmp_path / "b"
    moved.mkdir()
    shutil.copy(first, moved / "checkpoint.pt")  # the checkpoint alone travels
    with pytest.raises(FileNotFoundError):
        read_scalars(moved, tag)
    ckpt = load_checkpoint(moved / "checkpoint.pt")
    from_log = stage_scalars(moved, ckpt, tag)[tag[0]]
    np.testing.assert_array_equal(from_log, before.astype(np.float32))
    train_paloco(
        tiny_paloco("teacher", budget=320), moved, resume=moved / "checkpoint.pt", progress=False
    )
    c = controller_curves("teacher", [moved], tag)
    reward = c.scalars[tag[0]]
    assert reward[:, 0].tolist() == [32, 64, 96, 128]
    np.testing.assert_allclose(reward[:2, 1], before[:, 1], rtol=1e-6)


def test_a_checkpoint_from_before_the_log_begins_it_from_its_events(tmp_path, tiny_paloco):
    """Resumed in its own folder, a checkpoint without ``metric_log`` (written before the
    log existed) takes the iterations its TensorBoard files hold into the log."""
    import torch

    from hybrid_hac.experiments.training_curves import read_scalars
    from hybrid_hac.policy.checkpoint import load_checkpoint, save_checkpoint

    tag = "train/mean_reward_per_s"
    path = train_paloco(tiny_paloco("teacher", budget=160), tmp_path / "a", progress=False)
    before = read_scalars(tmp_path / "a", (tag,))[tag]
    ckpt = load_checkpoint(path)
    del ckpt["metric_log"]
    ckpt.pop("format_version")
    save_checkpoint(ckpt, path)
    train_paloco(tiny_paloco("teacher", budget=320), tmp_path / "a", resume=path, progress=False)
    log = torch.load(path, weights_only=True)["metric_log"]
    assert log["samples"].tolist() == [32, 64, 96, 128]
    np.testing.assert_allclose(log["values"][tag][:2].numpy(), before[:, 1], rtol=1e-6)


def test_event_reader_keeps_the_last_value_of_a_relogged_step(tmp_path):
    """Steps 1, 2, 3 logged, then 2 and 3 again (a run resumed from step 1): the reader
    keeps the second values; the metric log begun from them stops at ``upto``."""
    from torch.utils.tensorboard import SummaryWriter

    from hybrid_hac.rl.driver import MetricLog, read_event_scalars

    tb = tmp_path / "tb"
    for values in ({1: 1.0, 2: 2.0, 3: 3.0}, {2: 20.0, 3: 30.0}):
        w = SummaryWriter(str(tb))
        for step, v in values.items():
            w.add_scalar("a", v, step)
            w.add_scalar("b", -v, step)
        w.close()
    assert read_event_scalars(tb) == {
        "a": {1: 1.0, 2: 20.0, 3: 30.0},
        "b": {1: -1.0, 2: -20.0, 3: -30.0},
    }
    assert read_event_scalars(tb, ("b", "missing")) == {"b": {1: -1.0, 2: -20.0, 3: -30.0}}
    assert read_event_scalars(tmp_path / "none") == {}
    log = MetricLog.from_events(tb, upto=2)
    assert log.samples == [1, 2] and log.series("a") == [(1, 1.0), (2, 20.0)]
