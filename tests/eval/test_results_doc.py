"""The generated blocks of docs/results.md: replaced from the runs' files, the text
around them kept, a block without its run left as it is."""

from __future__ import annotations

import json

import numpy as np

from hybrid_hac.experiments.results_doc import update_document


def _metrics(names):
    base = {
        "survival_rate": 0.875,
        "survival_ci95_low": 0.5,
        "survival_ci95_high": 0.98,
        "interaction_force_rms": 75.5,
        "interaction_force_peak_mean": 95.5,
        "anchor_distance_mean": 0.86,
        "mean_joint_torque": 3.28,
        "mean_max_joint_torque": 13.34,
        "peak_joint_torque": 23.7,
        "mean_power": 46.2,
        "rms_roll_deg": 2.08,
        "rms_pitch_deg": 4.43,
        "mean_total_joint_torque": 39.4,
        "max_abs_roll_deg": 15.6,
    }
    ctrl = {n: dict(base) for n in names}
    ctrl[names[1]]["interaction_force_rms"] = 15.1
    ctrl[names[1]]["mean_max_joint_torque"] = 10.0
    return {
        "scenario": {"name": "guided-walk", "episode_length": 15.0, "description": "a leash"},
        "num_envs": 8,
        "controllers": ctrl,
        "paired_survival": {
            f"{names[0]} vs {names[1]}": {"only_a": 9, "only_b": 1, "p_value": 0.0215}
        },
    }


def test_blocks_are_replaced_and_the_rest_is_kept(tmp_path):
    runs = tmp_path / "runs"
    (runs / "guided-walk").mkdir(parents=True)
    (runs / "guided-walk" / "metrics.json").write_text(json.dumps(_metrics(["hac-low", "hac-b10"])))
    t2 = _metrics(["hac-low", "hac"])
    t2["scenario"]["name"] = "table2-instant-terrain"
    (runs / "table2-instant-terrain").mkdir()
    (runs / "table2-instant-terrain" / "metrics.json").write_text(json.dumps(t2))
    doc = tmp_path / "results.md"
    doc.write_text(
        "# Results\n\nintro\n\n<!-- begin generated: guided-walk -->\nold\n"
        "<!-- end generated: guided-walk -->\n\nbetween\n\n"
        "<!-- begin generated: table2-instant-terrain -->\nold\n"
        "<!-- end generated: table2-instant-terrain -->\n"
        "<!-- begin generated: stress-force -->\nkept\n<!-- end generated: stress-force -->\n"
    )
    done = update_document(runs, doc)
    assert done["guided-walk"] and done["table2-instant-terrain"] and not done["stress-force"]
    text = doc.read_text()
    assert text.startswith("# Results\n\nintro\n\n<!-- begin generated: guided-walk -->\n")
    assert "\nbetween\n" in text and "old" not in text and "\nkept\n" in text
    assert "| Interaction force RMS (N) | 75.5 | 15.1 |" in text
    assert "Against hac-low: hac-b10 0.20 x force, 0.75 x largest-joint torque." in text
    assert "| Survival (%) [95 % interval] | 87.5 [50.0, 98.0] | 87.5 [50.0, 98.0] |" in text
    assert "| hac-low vs hac | 9 | 1 | 0.0215 | yes |" in text
    # a second pass gives the same document
    before = doc.read_text()
    update_document(runs, doc)
    assert doc.read_text() == before


def _flat_report(name, scenario_envs=64, envs=128):
    ctrl = {
        "hac-low": {
            "survival_rate": 1.0,
            "survival_ci95_low": 0.971,
            "survival_ci95_high": 1.0,
            "mean_total_joint_torque": 44.0,
            "mean_max_joint_torque": 11.0,
            "peak_joint_torque": 35.5,
            "mean_power": 80.0,
            "max_abs_roll_deg": 20.0,
        },
        "hac": {
            "survival_rate": 0.5,
            "survival_ci95_low": 0.25,
            "survival_ci95_high": 0.75,
            "mean_total_joint_torque": 46.2,
            "mean_max_joint_torque": 12.5,
            "peak_joint_torque": 35.5,
            "mean_power": 100.0,
            "max_abs_roll_deg": 80.0,
        },
    }
    return {
        "scenario": {
            "name": name,
            "num_envs": scenario_envs,
            "episode_length": 20.0,
            "description": "random pushes",
        },
        "num_envs": envs,
        "controllers": ctrl,
        "paired_survival": {"hac-low vs hac": {"only_a": 64, "only_b": 0, "p_value": 1.1e-19}},
    }


def _write(runs, name, report, file="metrics.json"):
    (runs / name).mkdir(parents=True, exist_ok=True)
    (runs / name / file).write_text(json.dumps(report))


def _doc(tmp_path, names):
    doc = tmp_path / "docs" / "results.md"
    doc.parent.mkdir(parents=True, exist_ok=True)
    doc.write_text(
        "".join(f"<!-- begin generated: {n} -->\nold\n<!-- end generated: {n} -->\n" for n in names)
    )
    return doc


def test_table2_flat_blocks_set_the_paper_beside_the_run(tmp_path):
    runs = tmp_path / "runs"
    _write(runs, "table2-instant", _flat_report("table2-instant"))
    _write(runs, "table2-constant", _flat_report("table2-constant"))
    doc = _doc(tmp_path, ["table2-instant", "table2-constant"])
    done = update_document(runs, doc)
    assert done["table2-instant"] and done["table2-constant"]
    text = doc.read_text()
    inst, const = text.split("<!-- begin generated: table2-constant -->")
    # the command names the controllers and the robots the run had (not the scenario's 64)
    assert (
        f"`hybrid-hac eval table2-instant --controllers hac-low hac --num-envs 128 --out "
        f"{runs / 'table2-instant'}` (128 robots, 20 s): random pushes." in inst
    )
    assert (
        "| Metric | paper DCC | paper PA-LOCO | paper HAC-Low | paper HAC | hac-low | hac |" in inst
    )
    # the paper's instant row (DCC 79 %, 29.1 N m, 72.6 W; PA-LOCO 86 %, 44.6 N m,
    # 156.3 W; HAC-Low / HAC 89 / 87 %, 32.8 / 31.0 N m, 75.9 / 81.2 W) beside the run's
    assert (
        "| Survival (%) [95 % interval] | 79 | 86 | 89 | 87 | 100.0 [97.1, 100.0] | "
        "50.0 [25.0, 75.0] |" in inst
    )
    assert (
        "| Mean joint torque, sum of 12 joints (N m) | 29.1 | 44.6 | 32.8 | 31.0 | 44.0 | 46.2 |"
        in inst
    )
    assert "| Mean power (W) | 72.6 | 156.3 | 75.9 | 81.2 | 80.0 | 100.0 |" in inst
    assert "| Mean joint torque, largest joint (N m) |  |  |  |  | 11.00 | 12.50 |" in inst
    assert "| Max abs roll (deg) |  |  |  |  | 20.0 | 80.0 |" in inst
    # 46.2 / 44.0 = 1.05, 100 / 80 = 1.25
    assert "hac 1.05 x torque, 1.25 x power." in inst
    assert "| hac-low vs hac | 64 | 0 | 1.1e-19 | yes |" in inst
    # the constant-force protocol's paper figures: DCC 62 %, 31.6 N m, 160.7 W; PA-LOCO
    # 74 %, 49.7 N m, 203.3 W; HAC-Low / HAC 85 / 83 %, 42.0 / 29.1 N m, 142.5 / 149.2 W
    assert "| Survival (%) [95 % interval] | 62 | 74 | 85 | 83 | 100.0 [97.1, 100.0] |" in const
    assert (
        "| Mean joint torque, sum of 12 joints (N m) | 31.6 | 49.7 | 42.0 | 29.1 | 44.0 | 46.2 |"
        in const
    )
    assert "| Mean power (W) | 160.7 | 203.3 | 142.5 | 149.2 | 80.0 | 100.0 |" in const


def _compliance_series(path, residual_x, mode=None, failures=None):
    """Two robots over steps at 3, 7, 8, 9, 12 and 13 s under a trunk-x force of
    0, 15, 15, 15, 30, 30 N; the correction along x is ``residual_x`` [T, 2]."""
    t = np.array([3.0, 7.0, 8.0, 9.0, 12.0, 13.0])
    force = np.zeros((6, 2, 3))
    force[:, :, 0] = np.array([0.0, 15.0, 15.0, 15.0, 30.0, 30.0])[:, None]
    res = np.zeros((6, 2, 3))
    res[:, :, 0] = residual_x
    arrays = {
        "time": t,
        "valid": np.ones((6, 2), bool),
        "failures": np.zeros((6, 2), bool) if failures is None else failures,
        "est_residual": res,
        "force_body_prev": force,
    }
    if mode is not None:
        arrays["est_mode"] = mode
    np.savez(path, **arrays)


def test_compliance_block_fits_the_saved_series_against_the_law(tmp_path):
    runs = tmp_path / "runs"
    folder = runs / "compliance"
    (folder / "plots").mkdir(parents=True)
    (folder / "plots" / "force_hac-analytic.png").write_bytes(b"png")
    base = {"survival_rate": 1.0, "survival_ci95_low": 0.944, "survival_ci95_high": 1.0}
    report = {
        "scenario": {
            "name": "compliance",
            "num_envs": 8,
            "episode_length": 15.0,
            "description": "15 N from 5 s, 30 N from 10 s",
            "high_level": {
                "feed_back": False,
                "law": {"alpha": 10.0, "beta": 10.0, "form": "paper", "max_correction": 1.5},
            },
        },
        "num_envs": 64,
        "controllers": {
            "hac-low": {
                **base,
                "tracking": {"lin_vel_rmse": 0.174},
                "estimation": {"learned": {"force": {"rmse": 6.7}}},
                "residual": {"mean_abs_xy": 0.0, "gain_vs_true_force": None},
            },
            "hac-analytic": {
                **base,
                "survival_rate": 0.75,
                "survival_ci95_low": 0.628,
                "survival_ci95_high": 0.84,
                "tracking": {"lin_vel_rmse": 0.181},
                "estimation": {
                    "learned": {"force": {"rmse": 6.6}},
                    "observer": {"force": {"rmse": 3.6}, "velocity": {"rmse": 0.108}},
                },
                "residual": {"mean_abs_xy": 1.003, "gain_vs_true_force": 0.06},
                "mode_shares": {"analytic": 0.9, "no_compliance": 0.1},
            },
        },
    }
    _write(runs, "compliance", report)
    _compliance_series(folder / "series_hac-low.npz", np.zeros((6, 2)))
    # along-force correction 0.5 m/s at 15 N and 2.0 m/s at 30 N: slope 1.5 / 15 = 0.1
    # (m/s)/N, intercept 0.5 - 15 * 0.1 = -1.0, R^2 1; the law's 1/beta is 0.1: ratio 1.00.
    # The step at 9 s is in the no-compliance mode and robot 1 fails at 13 s: both carry
    # a correction (9 m/s) that would spoil the fit, and neither is fitted; the step at
    # 3 s is outside the steady windows.
    rx = np.array([[4.0, 4.0], [0.5, 0.5], [0.5, 0.5], [9.0, 9.0], [2.0, 2.0], [2.0, 9.0]])
    mode = np.zeros((6, 2), int)
    mode[3] = 1
    failures = np.zeros((6, 2), bool)
    failures[5, 1] = True
    _compliance_series(folder / "series_hac-analytic.npz", rx, mode, failures)
    doc = _doc(tmp_path, ["compliance"])
    assert update_document(runs, doc)["compliance"]
    text = doc.read_text()
    assert (
        "`hybrid-hac eval compliance --controllers hac-low hac-analytic --num-envs 64 --out "
        in text
    )
    assert "| Survival (%) [95 % interval] | 100.0 [94.4, 100.0] | 75.0 [62.8, 84.0] |" in text
    assert "| Velocity tracking RMSE (m/s) | 0.174 | 0.181 |" in text
    assert "| Force est. RMSE, observer (N) | - | 3.6 |" in text
    assert "| Velocity est. RMSE, observer (m/s) | - | 0.108 |" in text
    assert "| Residual gain vs force, through the origin ((m/s)/N) | - | 0.060 |" in text
    assert "| Time on the analytic law (%) | - | 90.0 |" in text
    assert "Time in the learned mode" not in text  # no controller has that mode
    assert "1/beta at beta = 10 N s/m (paper form, alpha = 10 N, bounded at 1.5 m/s)" in text
    assert "on the 2 robots whose series the run saved" in text
    # slope, intercept, slope / law, R^2, the windows' means, survival; hac-low (no
    # correction) has no row
    assert "| hac-analytic | 0.1000 | -1.000 | 1.00 | 1.000 | 0.500 | 2.000 | 75.0 |" in text
    assert "\n| hac-low |" not in text
    assert "![compliance: truth, learned and observer force, hac-analytic, robot 0]" in text
    assert (tmp_path / "docs" / "img" / "compliance_force_hac-analytic.png").read_bytes() == b"png"


def test_cable_pulley_block(tmp_path):
    runs = tmp_path / "runs"
    low = {
        "survival_rate": 1.0,
        "survival_ci95_low": 0.893,
        "survival_ci95_high": 1.0,
        "peak_joint_torque": 21.2,
        "mean_max_joint_torque": 6.5,
        "max_abs_roll_deg": 7.7,
        "mean_power": 32.4,
        "residual": {"mean_abs_xy": 0.0, "mean_dvx": 0.0, "mean_dvy": 0.0},
    }
    hyb = {
        "survival_rate": 0.75,
        "survival_ci95_low": 0.578,
        "survival_ci95_high": 0.867,
        "peak_joint_torque": 23.7,
        "mean_max_joint_torque": 8.25,
        "max_abs_roll_deg": 14.6,
        "mean_power": 114.3,
        "estimation": {"observer": {"force": {"rmse": 8.8}}},
        "residual": {"mean_abs_xy": 1.14, "mean_dvx": 0.68, "mean_dvy": 0.9},
        "mode_shares": {"learned": 0.24, "analytic": 0.76, "no_compliance": 0.0, "safe": 0.0},
    }
    report = {
        "scenario": {
            "name": "cable-pulley",
            "num_envs": 4,
            "episode_length": 10.0,
            "description": "a 44.1 N pull",
        },
        "num_envs": 32,
        "controllers": {"hac-low": low, "hac-hybrid": hyb},
    }
    _write(runs, "cable-pulley", report)
    (runs / "cable-pulley" / "plots").mkdir()
    (runs / "cable-pulley" / "plots" / "force_hac-hybrid.png").write_bytes(b"img")
    doc = _doc(tmp_path, ["cable-pulley"])
    assert update_document(runs, doc)["cable-pulley"]
    text = doc.read_text()
    assert "--controllers hac-low hac-hybrid --num-envs 32 --out" in text
    assert "(32 robots, 10 s): a 44.1 N pull." in text
    assert "| Survival (%) [95 % interval] | 100.0 [89.3, 100.0] | 75.0 [57.8, 86.7] |" in text
    assert "| Peak joint torque (N m) | 21.2 | 23.7 |" in text
    assert "| Mean joint torque, largest joint (N m) | 6.50 | 8.25 |" in text
    assert "| Max abs roll (deg) | 7.7 | 14.6 |" in text
    assert "| Mean power (W) | 32.4 | 114.3 |" in text
    assert "| Force est. RMSE, observer (N) | - | 8.8 |" in text
    assert "| Mean residual abs xy (m/s) | 0.00 | 1.14 |" in text
    assert "| Mean residual dvx (m/s) | 0.00 | 0.68 |" in text
    assert "| Time in the learned mode (%) | - | 24.0 |" in text
    assert "| Time on the analytic law (%) | - | 76.0 |" in text
    # 23.7 / 21.2 = 1.118, 114.3 / 32.4 = 3.528
    assert "Against hac-low: hac-hybrid 1.12 x peak torque, 3.53 x power." in text
    assert (tmp_path / "docs" / "img" / "cable_pulley_force_hac-hybrid.png").read_bytes() == b"img"


def _variant_result(whole, survival, phase0, force=15.0, vel=0.3):
    return {
        "phases": [
            {
                "start": 0.0,
                "end": 2.0,
                "lin_vel_rmse": phase0,
                "estimation": {"learned": {"force": {"rmse": force}, "velocity": {"rmse": vel}}},
            }
        ],
        "tracking": {"lin_vel_rmse": whole},
        "estimation": {"learned": {"force": {"rmse": force}, "velocity": {"rmse": vel}}},
        "survival_rate": survival,
        "samples": 225_067_008,
        "init_from": {"samples": 215_064_576, "path": "checkpoints/go1_low_train.pt"},
        "reach": {"forward_edge": None, "disturbance_level": 0.9, "terrain_level": 4.17},
    }


def test_tracking_ablation_block_pools_the_seeds(tmp_path):
    runs = tmp_path / "runs"
    png = tmp_path / "fig5.png"
    png.write_bytes(b"fig")
    args = {
        "eval_only": True,
        "shipped": True,
        "resume_from": None,
        "init_from": None,
        "eval_envs": 64,
        "seeds": [7, 8],
        "scenario": "tracking-ablation",
        "out": "runs/x",
        "json": "runs/x/tracking_ablation.json",
        "md": None,
        "plot": str(png),
    }
    # whole-episode RMSE per seed (7, 8): full 0.60 / 0.72, no-vel 0.70 / 0.60,
    # no-force 0.64 / 0.70, no-both 0.80 / 0.64: means 0.66, 0.65, 0.67, 0.72; seed 7 has
    # full best and no-both worst, seed 8 no-vel best and full worst
    whole = {"full": (0.60, 0.72), "no-vel": (0.70, 0.60), "no-force": (0.64, 0.70)}
    whole["no-both"] = (0.80, 0.64)
    surv = {"full": (0.5, 0.75), "no-vel": (0.25, 0.5), "no-force": (1.0, 1.0)}
    surv["no-both"] = (0.0, 0.5)
    result = {
        "args": args,
        "seeds": [7, 8],
        "runs": [
            {
                "args": args,
                "seed": seed,
                "results": {
                    v: _variant_result(whole[v][i], surv[v][i], 0.4 + 0.1 * i) for v in whole
                },
            }
            for i, seed in enumerate((7, 8))
        ],
    }
    _write(runs, "tracking-ablation", result, "tracking_ablation.json")
    doc = _doc(tmp_path, ["tracking-ablation"])
    assert update_document(runs, doc)["tracking-ablation"]
    text = doc.read_text()
    assert text.startswith(
        "<!-- begin generated: tracking-ablation -->\n`python -m "
        "hybrid_hac.experiments.tracking_ablation --eval-only --shipped --eval-envs 64 "
        "--seeds 7 8 --out runs/x --json runs/x/tracking_ablation.json --plot "
    )
    # 225.067008 M samples, started at 215.064576 M: 10.002432 M with the switch on
    assert (
        "The four shipped policies `go1_low_ablation_<variant>.pt`, 225.07 M samples each "
        "(from the full policy's training state at 215.06 M samples, the last 10.00 M with "
        "the variant's switch on)" in text
    )
    assert "64 robots per variant and seed, seeds 7, 8." in text
    assert (
        "| whole episode tracking RMSE (m/s) | 0.660 [0.600, 0.720] | 0.650 [0.600, 0.700] "
        "| 0.670 [0.640, 0.700] | 0.720 [0.640, 0.800] |" in text
    )
    assert (
        "| survival (%) | 62.5 [50.0, 75.0] | 37.5 [25.0, 50.0] | 100.0 [100.0, 100.0] "
        "| 25.0 [0.0, 50.0] |" in text
    )
    # phase 0-2 s: 0.4 on seed 7, 0.5 on seed 8; the heads ablated are n/a
    assert "| 0-2 s tracking RMSE (m/s) | 0.450 [0.400, 0.500] |" in text
    assert (
        "| 0-2 s force-head RMSE (N) | 15.00 [15.00, 15.00] | 15.00 [15.00, 15.00] | n/a | n/a |"
        in (text)
    )
    assert (
        "| 0-2 s velocity-head RMSE (m/s) | 0.300 [0.300, 0.300] | n/a "
        "| 0.300 [0.300, 0.300] | n/a |" in text
    )
    assert "| training samples (M) | 225.07 | 225.07 | 225.07 | 225.07 |" in text
    assert (
        "by the mean over the seeds best w/o vel-est, worst w/o both; seed by seed L-P is best "
        "on 1 of 2 seeds and w/o both worst on 1 of 2." in text
    )
    assert "(img/fig5_tracking_ablation.png)" in text
    assert (tmp_path / "docs" / "img" / "fig5_tracking_ablation.png").read_bytes() == b"fig"
