"""Dotted overrides of config dataclasses (``hybrid-hac train low --set``)."""

import pytest

from hybrid_hac.config import from_dict, override, parse_assignment
from hybrid_hac.errors import ConfigError
from hybrid_hac.rl.train import LowLevelConfig


def test_parse_assignment_reads_toml_values():
    assert parse_assignment("env.disturbances.promote_tracking=0.5") == (
        "env.disturbances.promote_tracking",
        0.5,
    )
    assert parse_assignment("ppo.num_learning_epochs = 3") == ("ppo.num_learning_epochs", 3)
    assert parse_assignment("close_cycle=false") == ("close_cycle", False)
    assert parse_assignment("close_cycle=False") == ("close_cycle", False)  # Python's spelling
    assert parse_assignment("replay_gait=True") == ("replay_gait", True)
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


def test_a_nested_table_sets_only_its_keys_of_the_enclosing_default():
    """A config whose default law is bounded at 1.5 m/s keeps the bound when a table
    gives only beta; the class's own default (unbounded) is not used instead. A
    missing table keeps the whole default; a check inside the law names its path."""
    from hybrid_hac.compliance.controller import ControllerConfig
    from hybrid_hac.rl.high_level_train import HighLevelTrainConfig

    cfg = from_dict(ControllerConfig, {"law": {"beta": 30.0}})
    assert (cfg.law.beta, cfg.law.max_correction, cfg.law.alpha) == (30.0, 1.5, 10.0)
    assert from_dict(ControllerConfig, {}).law == ControllerConfig().law
    # Two levels down: the stage-two default env (disturbances at their maxima,
    # curriculum off) keeps that setting when a table changes one other key.
    hl = from_dict(HighLevelTrainConfig, {"env": {"disturbances": {"force_max": 20.0}}})
    assert hl.env.disturbances.force_max == 20.0
    assert hl.env.disturbances.curriculum is False
    assert from_dict(LowLevelConfig, {}).env.disturbances.curriculum is True  # EnvConfig's
    with pytest.raises(ConfigError, match=r"^law\.beta: expected a finite virtual impedance"):
        from_dict(ControllerConfig, {"law": {"beta": -1.0}})
