"""`hybrid-hac demo` end to end with the shipped checkpoint; asserts on its JSON."""

from __future__ import annotations

import json

import pytest

from hybrid_hac.cli import main
from hybrid_hac.policy.checkpoint import ASSETS_DIR


@pytest.mark.skipif(not (ASSETS_DIR / "go1_low.pt").is_file(), reason="no shipped go1_low.pt")
def test_demo_runs_and_reports(tmp_path, capsys, caplog):
    """The table and the notes, with the supervisor's mode changes in a log file (not
    between the table's lines on the console)."""
    out = tmp_path / "demo"
    assert main(["demo", "--num-envs", "1", "--no-video", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| Metrics | hac-low | hac-hybrid |" in printed
    assert not [r for r in caplog.records if r.name.startswith("hybrid_hac.compliance")]
    changes = (out / "supervisor.log").read_text().splitlines()
    assert changes and all("hybrid_hac.compliance" in line for line in changes)
    assert f"supervisor: {len(changes)} mode changes, logged to" in printed
    assert "video: skipped (--no-video)" in printed
    report = json.loads((out / "metrics.json").read_text())
    assert report["scenario"]["name"] == "guided-walk-stop"
    low, hyb = report["controllers"]["hac-low"], report["controllers"]["hac-hybrid"]
    # the two reading lines carry the table's own figures
    assert "How to read it: a leash pulls" in printed
    assert (
        f"Interaction force RMS hac-low {low['interaction_force_rms']:.1f} N -> "
        f"hac-hybrid {hyb['interaction_force_rms']:.1f} N"
    ) in printed
    for c in (low, hyb):
        assert 0.0 <= c["survival_rate"] <= 1.0
        assert c["peak_joint_torque"] > 0.0
        assert c["num_robots"] == 1
    # the hybrid controller reports its supervisor's modes; their shares add up to 1
    assert sum(hyb["mode_shares"].values()) == pytest.approx(1.0)
    # the leash's pull is seen by the model-based observer of the hybrid controller
    assert hyb["estimation"]["observer"]["force"]["coverage"] > 0.5
    for name in ("force_hac-low", "force_hac-hybrid", "tracking", "torque_power"):
        assert (out / "plots" / f"{name}.png").is_file()


def test_a_missing_gl_context_is_reported_without_waiting(tmp_path, monkeypatch):
    """Without an offscreen GL context the video is not rendered, and the message says
    why (the probe's reasons), at once."""
    import time

    import hybrid_hac.eval.video as video

    monkeypatch.setattr(video, "_probed", (None, "no offscreen OpenGL context (egl: x)"))
    t0 = time.perf_counter()
    path, msg = video.render_video(tmp_path / "series.npz", tmp_path / "v")
    assert path is None and msg == "not rendered: no offscreen OpenGL context (egl: x)"
    assert time.perf_counter() - t0 < 1.0
