"""The generated blocks of docs/results.md: replaced from the runs' files, the text
around them kept, a block without its run left as it is."""

from __future__ import annotations

import json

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
