"""The low level's model card runs end to end and ends with its one-line summary."""

from __future__ import annotations

import json
import re

from hybrid_hac.experiments.model_card import last_line, main


def test_the_card_scores_settled_force_per_axis_and_prints_the_summary_last(
    tmp_path, random_low_checkpoint, capsys
):
    card = tmp_path / "card.md"
    main(
        [
            "--low",
            str(random_low_checkpoint),
            "--num-envs",
            "1",
            "--episode-length",
            "0.6",
            "--out",
            str(tmp_path / "out"),
            "--card",
            str(card),
        ]
    )
    lines = capsys.readouterr().out.strip().splitlines()
    last = lines[-1]
    assert re.fullmatch(
        r"model_card force_hrmse=\S+ force_rmse=\S+ vel_head_rmse=\S+ vx_rmse=\S+ "
        r"flat_survival=\S+",
        last,
    )
    record = json.loads((tmp_path / "out" / "model_card.json").read_text())
    # the line holds the card's own figures: settled horizontal force, flat survival
    res = record["results"]
    assert last == last_line(res)
    settled = res["model-card-force"]["estimation"]["learned"]["force_settled"]
    assert {"rmse_xy", "mae_x", "mae_y", "mae_z"} <= set(settled)
    text = card.read_text()
    assert "force-head MAE x, settled (N)" in text and "< 3.0" in text
    assert last in text and "--episode-length 0.6" in text
