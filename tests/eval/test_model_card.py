"""The low level's model card runs end to end and ends with its one-line summary."""

from __future__ import annotations

import json
import re

from hybrid_hac.experiments.model_card import last_line, main, write_card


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


def test_a_card_keeps_its_own_text_around_the_generated_block(tmp_path):
    card = tmp_path / "card.md"
    write_card(card, "# Title", "first\n")
    assert card.read_text() == (
        "# Title\n\n<!-- begin generated: model-card -->\nfirst\n"
        "<!-- end generated: model-card -->\n"
    )
    card.write_text("# Title\n\n## Recipe\nkept\n\n" + card.read_text().split("\n\n", 1)[1]
                    + "\n## Why\nalso kept\n")  # fmt: skip
    write_card(card, "# Title", "second\n")
    text = card.read_text()
    assert "## Recipe\nkept" in text and "## Why\nalso kept" in text
    assert "second\n<!-- end generated" in text and "first" not in text
    # a hand-written card without the block gets it appended
    plain = tmp_path / "plain.md"
    plain.write_text("# Card\nprose\n")
    write_card(plain, "# unused", "body\n")
    assert plain.read_text().startswith("# Card\nprose\n\n<!-- begin generated: model-card -->")


def test_a_learned_force_estimator_gives_the_force_figures_of_the_last_line(tmp_path, capsys):
    """``--learned-force go1_force_net``: its rows join the head's, and the last line's
    force figures are the estimator's on the force scenario's robots (those that
    :func:`force_net_train.evaluate` reports for the card's seed), not the head's."""
    import numpy as np

    from hybrid_hac.estimation.proprio_force import ForceNet, resolve_force_net
    from hybrid_hac.experiments.force_net_train import evaluate

    card = tmp_path / "card.md"
    args = ["--low", "go1_low_v2", "--num-envs", "2", "--episode-length", "1.5"]
    main([*args, "--out", str(tmp_path / "out"), "--card", str(card),
          "--learned-force", "go1_force_net"])  # fmt: skip
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[-2] == "model_card_force_source=go1_force_net"
    res = json.loads((tmp_path / "out" / "model_card.json").read_text())["results"]
    own = res["learned-force"]["estimation"]["learned"]["force_settled"]
    head = res["model-card-force"]["estimation"]["learned"]["force_settled"]
    fields = dict(kv.split("=") for kv in lines[-1].split()[1:])
    assert float(fields["force_hrmse"]) == round(own["rmse_xy"], 3) != round(head["rmse_xy"], 3)
    assert float(fields["force_rmse"]) == round(own["rmse"], 3)
    net, _ = ForceNet.load(resolve_force_net("go1_force_net"))
    card_seed = evaluate(net, ["go1_low_v2"], 2, 1.5)["go1_low_v2"]["settled"]
    np.testing.assert_allclose(own["rmse_xy"], card_seed["rmse_xy"], rtol=1e-6)
    text = card.read_text()
    assert "| go1_force_net: horizontal RMSE, settled (N) |" in text and "<= 3.0" in text
    assert "--learned-force go1_force_net" in text and lines[-1] in text
