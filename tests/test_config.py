"""Dotted overrides of config dataclasses (``hybrid-hac train low --set``)."""

import pytest

from hybrid_hac.config import override, parse_assignment
from hybrid_hac.errors import ConfigError
from hybrid_hac.rl.train import LowLevelConfig


def test_parse_assignment_reads_toml_values():
    assert parse_assignment("env.disturbances.promote_tracking=0.5") == (
        "env.disturbances.promote_tracking",
        0.5,
    )
    assert parse_assignment("ppo.num_learning_epochs = 3") == ("ppo.num_learning_epochs", 3)
    assert parse_assignment("env.disturbances.judge_terrain=flat") == (
        "env.disturbances.judge_terrain",
        "flat",
    )
    assert parse_assignment("a.b=[1, 2]") == ("a.b", [1, 2])
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        parse_assignment("no_equals_sign")


def test_override_sets_nested_fields_and_keeps_the_rest():
    cfg = LowLevelConfig()
    new = override(cfg, {"env.disturbances.promote_tracking": 0.45, "ppo.num_learning_epochs": 3})
    assert new.env.disturbances.promote_tracking == 0.45
    assert new.ppo.num_learning_epochs == 3
    assert new.env.disturbances.force_max == cfg.env.disturbances.force_max
    assert new.env.num_envs == cfg.env.num_envs
    assert cfg.env.disturbances.promote_tracking == 0.6  # the original is unchanged


def test_override_errors_name_the_bad_key():
    cfg = LowLevelConfig()
    with pytest.raises(ConfigError, match=r"env.disturbances: unknown key 'promote'"):
        override(cfg, {"env.disturbances.promote": 0.5})
    with pytest.raises(ConfigError, match=r"env.num_envs: not a config table"):
        override(cfg, {"env.num_envs.x": 1})
    with pytest.raises(ConfigError, match="judge_terrain"):
        override(cfg, {"env.disturbances.judge_terrain": "lava"})
