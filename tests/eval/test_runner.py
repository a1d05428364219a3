"""End to end: a user-written scenario file through the runner and the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from hybrid_hac.compliance.admittance import AdmittanceLaw
from hybrid_hac.config import to_dict
from hybrid_hac.errors import CheckpointError, ConfigError
from hybrid_hac.eval import load_scenario, make_controller, run_scenario
from hybrid_hac.policy.checkpoint import save_checkpoint
from hybrid_hac.policy.layouts import policy_layout

SCENARIO = """
name = "tiny-push"
description = "user scenario: walk, push, pull"
num_envs = 4
episode_length = 1.0
seed = 5
noise = false
randomization = false
controllers = ["hac-low", "hac-analytic"]
num_threads = 1

[terrain]
types = ["flat"]

[[commands]]
start = 0.0
command = [0.0, 0.0, 0.0]

[[commands]]
start = 0.5
command = [0.5, 0.0, 0.0]

[[disturbances.impulses]]
time = 0.2
lin_vel = [0.0, 0.3, 0.0]

[[disturbances.segments]]
start = 0.4
force = [0.0, 30.0, 0.0]
frame = "trunk"

[high_level]
feed_back = true

[high_level.law]
alpha = 5.0
beta = 20.0
form = "continuous"
"""


@pytest.fixture(scope="module")
def run(tmp_path_factory, random_low_checkpoint):
    tmp = tmp_path_factory.mktemp("eval")
    (tmp / "tiny.toml").write_text(SCENARIO)
    ckpt = random_low_checkpoint
    scenario = load_scenario(tmp / "tiny.toml")
    report = run_scenario(scenario, None, tmp / "out", num_envs=2, low=ckpt)
    return tmp, report


def test_report_contents(run):
    tmp, report = run
    on_disk = json.loads((tmp / "out" / "metrics.json").read_text())
    assert on_disk == report
    assert report["scenario"]["name"] == "tiny-push"
    assert report["num_envs"] == 2
    ctrl = report["controllers"]
    assert set(ctrl) == {"hac-low", "hac-analytic"}
    for m in ctrl.values():
        assert m["num_robots"] == 2
        assert 0.0 <= m["survival_rate"] <= 1.0
        assert m["mean_joint_torque"] > 0 and m["mean_power"] > 0
        assert m["mean_max_joint_torque"] >= m["mean_joint_torque"]
        assert m["mean_total_joint_torque"] == pytest.approx(12 * m["mean_joint_torque"])
        assert m["peak_joint_torque"] <= 40.0  # within the Go1's torque limits
        assert m["max_abs_roll_deg"] >= m["mean_abs_roll_deg"] >= 0
        assert [(p["start"], p["end"]) for p in m["phases"]] == [
            (0.0, 0.2), (0.2, 0.4), (0.4, 0.5), (0.5, 1.0)
        ]  # fmt: skip
        assert m["phases"][3]["command"] == [0.5, 0.0, 0.0]
        assert m["estimation"]["learned"]["force"]["coverage"] == 1.0
        # per-phase estimation: the phases' mean squared errors, weighted by their
        # lengths, give the whole run's (every robot is up through the 1 s run)
        assert m["survival_rate"] == 1.0
        durations = [p["end"] - p["start"] for p in m["phases"]]
        ms = [p["estimation"]["learned"]["force"]["rmse"] ** 2 for p in m["phases"]]
        total = sum(d * e for d, e in zip(durations, ms, strict=True)) / sum(durations)
        assert total == pytest.approx(m["estimation"]["learned"]["force"]["rmse"] ** 2, rel=0.05)
    low, ana = ctrl["hac-low"], ctrl["hac-analytic"]
    assert "observer" not in low["estimation"] and "mode_shares" not in low
    assert low["residual"]["max_abs_xy"] == 0.0
    obs = ana["estimation"]["observer"]
    assert obs["force"]["coverage"] > 0.9  # every step but the first
    assert obs["force"]["rmse"] < 60.0 and obs["velocity"]["rmse"] < 1.0
    shares = ana["mode_shares"]
    assert shares["analytic"] + shares["no_compliance"] == pytest.approx(1.0)
    assert shares["analytic"] > 0.3  # healthy after the observer settles
    # with the 30 N pull the analytic law commands a sideways correction
    assert ana["residual"]["max_abs_xy"] > 0.0
    assert ana["residual"]["max_abs_xy"] <= 1.5 + 1e-9  # max_correction default


def test_report_files(run):
    tmp, _ = run
    out = tmp / "out"
    table = (out / "table.md").read_text()
    assert "| Metrics | hac-low | hac-analytic |" in table
    assert "Survival rate (%)" in table and "Force est. RMSE, observer (N)" in table
    for name in ("force_hac-low", "force_hac-analytic", "tracking", "torque_power"):
        png = out / "plots" / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    series = np.load(out / "series_hac-analytic.npz")
    assert series["tau_abs_mean"].shape[1:] == (2, 12)
    assert series["est_force_observer_body"].shape[1:] == (2, 3)
    # the scheduled command switches at 0.5 s
    np.testing.assert_allclose(series["command"][0, 0], [0, 0, 0])
    if series["valid"][30, 0]:
        np.testing.assert_allclose(series["command"][30, 0], [0.5, 0, 0])


def test_missing_checkpoints_are_clear_errors(tmp_path):
    s = load_scenario("cable-pulley")
    with pytest.raises(CheckpointError, match=r"low-level checkpoint .*not found"):
        make_controller("hac-low", s, low=tmp_path / "nope.pt")
    with pytest.raises(CheckpointError, match=r"controller 'hac' needs a trained high-level"):
        make_controller("hac", s, high=tmp_path / "nope_high.pt")
    with pytest.raises(ConfigError, match="unknown 'pid'"):
        make_controller("pid", s)


def test_cli_eval_with_a_user_file(tmp_path, capsys):
    import argparse

    from hybrid_hac.eval.cli import register

    path = tmp_path / "tiny.toml"
    path.write_text(SCENARIO.replace("episode_length = 1.0", "episode_length = 0.3"))
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(
        ["eval", str(path), "--controllers", "hac-low", "--num-envs", "1", "--random-init",
         "--no-plots", "--out", str(tmp_path / "o")]
    )  # fmt: skip
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "| Metrics | hac-low |" in out
    report = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert list(report["controllers"]) == ["hac-low"]


def _random_high_checkpoint(path, conditioned=False):
    from hybrid_hac.compliance.residual_policy import HighLevelActorCritic, HighLevelConfig
    from hybrid_hac.policy.layouts import high_level_critic_layout, high_level_layout

    torch.manual_seed(1)
    lay = high_level_layout(22, conditioned)
    cfg = HighLevelConfig(
        obs_dim=lay.size, critic_obs_dim=high_level_critic_layout(22, conditioned).size
    )
    net = HighLevelActorCritic(cfg)
    with torch.no_grad():  # a visible residual: bias of 0.2 m/s along x
        net.actor[-1].bias.copy_(torch.tensor([0.2, 0.0, 0.0]))
    save_checkpoint(
        {
            "stage": "high",
            "network": to_dict(cfg),
            "model": net.state_dict(),
            "impedance_conditioned": conditioned,
            "law": AdmittanceLaw(form="continuous").to_dict(),
            "layouts": {"policy": policy_layout().signature(), "high_level": lay.signature()},
        },
        path,
    )
    return path


@pytest.mark.parametrize("feed_back", [True, False])
def test_learned_high_level_and_hybrid_controllers_run(tmp_path, feed_back, random_low_checkpoint):
    (tmp_path / "tiny.toml").write_text(
        SCENARIO.replace(
            'controllers = ["hac-low", "hac-analytic"]', 'controllers = ["hac", "hac-hybrid"]'
        )
        .replace("feed_back = true", f"feed_back = {str(feed_back).lower()}")
        .replace("episode_length = 1.0", "episode_length = 0.6")
    )
    low = random_low_checkpoint
    high = _random_high_checkpoint(tmp_path / "high.pt")
    scenario = load_scenario(tmp_path / "tiny.toml")
    report = run_scenario(
        scenario, None, tmp_path / "out", num_envs=2, low=low, high=high, plots=False
    )
    hac = report["controllers"]["hac"]
    # The residual policy's output (about 0.2 m/s along x) is recorded either way.
    assert hac["residual"]["max_abs_xy"] > 0.1
    hyb = report["controllers"]["hac-hybrid"]
    shares = hyb["mode_shares"]
    assert sum(shares.values()) == pytest.approx(1.0)
    # 0.6 s is within the supervisor's 0.5 s warm-up plus the observer's settling: the
    # hybrid starts in NO_COMPLIANCE (a' = 0) and is never in SAFE on a clean stream.
    assert shares["no_compliance"] > 0.5 and shares.get("safe", 0.0) == 0.0
    assert hyb["survival_rate"] == pytest.approx(hac["survival_rate"])
    # the hybrid reports its fused estimate beside the two it fuses
    assert set(hyb["estimation"]) == {"learned", "observer", "fused"}
    assert "velocity" not in hyb["estimation"]["fused"]


LEASH_SCENARIO = """
name = "tiny-leash"
description = "a leash pulls a standing robot"
num_envs = 2
episode_length = 0.8
seed = 5
noise = false
randomization = false
controllers = ["hac-low"]
num_threads = 1

[terrain]
types = ["flat"]

[disturbances.leash]
stiffness = 300.0
damping = 10.0
length = 0.3
start = 0.2

[[disturbances.leash.path]]
duration = 2.0
speed = 1.0

[[variants]]
label = "law-b20"
controller = "hac-analytic"
beta = 20.0
"""


def test_a_leash_scenario_reports_the_interaction_per_controller(tmp_path, random_low_checkpoint):
    (tmp_path / "leash.toml").write_text(LEASH_SCENARIO)
    low = random_low_checkpoint
    scenario = load_scenario(tmp_path / "leash.toml")
    report = run_scenario(scenario, None, tmp_path / "out", low=low, plots=False)
    assert list(report["controllers"]) == ["hac-low", "law-b20"]
    for name, m in report["controllers"].items():
        for key in (
            "interaction_force_rms",
            "interaction_force_peak",
            "joint_torque_mean",
            "joint_torque_max",
        ):
            assert m[key] is not None and m[key] >= 0, (name, key)
        assert m["joint_torque_mean"] == m["mean_joint_torque"]
        # recomputed from the saved series: the pull over the first episode from 0.2 s
        s = np.load(tmp_path / "out" / f"series_{name}.npz")
        started = (s["time"] - s["time"][0]) >= 0.2 - 1e-9
        mask = s["valid"] & started[:, None]
        mag = np.linalg.norm(s["leash_force_world"], axis=-1)
        assert m["interaction_force_rms"] == pytest.approx(np.sqrt(np.mean(mag[mask] ** 2)))
        assert m["interaction_force_peak"] == pytest.approx(mag[mask].max())
        # the anchor walks off at 1 m/s: the leash is taut and pulls
        assert m["interaction_force_peak"] > 20.0
        assert s["leash_anchor_saved"].shape[-1] == 2
    table = (tmp_path / "out" / "table.md").read_text()
    assert "Interaction force RMS (N)" in table and "law-b20" in table


def test_an_unknown_controller_or_label_lists_the_choices(tmp_path):
    (tmp_path / "leash.toml").write_text(LEASH_SCENARIO)
    scenario = load_scenario(tmp_path / "leash.toml")
    with pytest.raises(ConfigError, match="law-b20"):
        run_scenario(scenario, ["law-b30"], tmp_path / "out")


def test_a_variant_with_its_own_low_level_runs_beside_the_default(tmp_path, random_low_checkpoint):
    from hybrid_hac.eval.controllers import build_controllers
    from hybrid_hac.eval.scenario import ControllerVariant

    other = tmp_path / "other.pt"
    ckpt = torch.load(random_low_checkpoint, weights_only=True)
    ckpt["model"] = {k: v + 1.0 if v.is_floating_point() else v for k, v in ckpt["model"].items()}
    save_checkpoint(ckpt, other)
    scenario = load_scenario("table2-instant")
    variant = ControllerVariant(
        label="hac-low-b60", controller="hac-low", low_checkpoint=str(other)
    )
    a, b = build_controllers(scenario, ["hac-low", variant], low=random_low_checkpoint)
    assert (a.name, b.name) == ("hac-low", "hac-low-b60")
    w = "actor.0.weight"
    base = torch.load(random_low_checkpoint, weights_only=True)["model"][w]
    torch.testing.assert_close(a.policy.state_dict()[w], base)
    torch.testing.assert_close(b.policy.state_dict()[w], base + 1.0)
