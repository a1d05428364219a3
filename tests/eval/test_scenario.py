"""Scenario files: validation errors name the key; every shipped scenario parses."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from hybrid_hac.errors import ConfigError
from hybrid_hac.eval.disturbance import PerRobotScript, build_script
from hybrid_hac.eval.scenario import (
    available_scenarios,
    load_scenario,
    scenario_env_config,
    scenario_from_dict,
)
from hybrid_hac.sim.disturbances import DisturbanceScript

SHIPPED = (
    "table2-instant",
    "table2-constant",
    "tracking-ablation",
    "compliance",
    "cable-pulley",
    "guided-walk",
    "guided-walk-fast",
    "guided-walk-stop",
    "held-force",
)


def test_shipped_scenarios_are_registered():
    assert set(SHIPPED) <= set(available_scenarios())


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_scenario_parses_and_builds_an_env_config(name):
    s = load_scenario(name)
    assert s.name == name
    cfg = scenario_env_config(s, num_envs=3)
    assert cfg.num_envs == 3
    assert cfg.episode_length == s.episode_length
    assert cfg.terrain.curriculum is False
    assert s.phase_bounds()[0][0] == 0.0 and s.phase_bounds()[-1][1] == s.episode_length


def test_held_force_is_one_draw_for_the_whole_episode():
    """held-force: the force protocol's draw (<= 50 N, vertical share <= 0.3) once, at
    0.5 s, and no re-draw before the 20 s end."""
    s = load_scenario("held-force")
    r = s.disturbances.random
    assert (r.start, r.force_max, r.force_vertical_ratio) == (0.5, 50.0, 0.3)
    assert r.start + r.period > s.episode_length == 20.0


def test_paper_numbers_in_the_shipped_scenarios():
    cp = load_scenario("cable-pulley")
    assert cp.commands[0].command == (0.0, 0.0, 0.0)
    assert cp.disturbances.segments[0].force[1] == pytest.approx(4.5 * 9.81, abs=0.05)
    assert cp.episode_length == 10.0
    comp = load_scenario("compliance")
    assert comp.high_level.feed_back is False
    assert [g.force[0] for g in comp.disturbances.segments] == [15.0, 30.0]
    assert comp.commands[0].command == (1.0, 0.0, 0.5)
    tr = load_scenario("tracking-ablation")
    assert tr.disturbances.impulses[0].time == 2.0
    assert tr.disturbances.impulses[0].lin_vel[0] == 2.5
    seg = tr.disturbances.segments[0]
    assert (seg.start, seg.end, seg.force[0]) == (5.0, 8.0, -30.0)
    for name, kind in (("table2-instant", "impulse"), ("table2-constant", "force")):
        s = load_scenario(name)
        assert s.episode_length == 20.0 and s.disturbances.random.kind == kind
        assert s.disturbances.random.period == 3.0


def test_bad_type_names_the_key():
    with pytest.raises(ConfigError, match=r"num_envs: expected an integer"):
        scenario_from_dict({"name": "x", "num_envs": "many"})
    with pytest.raises(ConfigError, match=r"disturbances\.segments\[0\]\.force"):
        scenario_from_dict({"name": "x", "disturbances": {"segments": [{"force": "big"}]}})


def test_unknown_key_names_the_key():
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['episode_len'\]"):
        scenario_from_dict({"name": "x", "episode_len": 3.0})
    with pytest.raises(ConfigError, match=r"terrain: unknown key\(s\) \['kind'\]"):
        scenario_from_dict({"name": "x", "terrain": {"kind": "flat"}})


def test_end_before_start_names_the_key():
    bad = {"name": "x", "disturbances": {"segments": [{"start": 5.0, "end": 3.0}]}}
    with pytest.raises(ConfigError, match=r"disturbances\.segments\[0\]\.end: must be after"):
        scenario_from_dict(bad)


def test_other_inconsistencies_name_the_key():
    with pytest.raises(ConfigError, match=r"commands\[2\]\.start: expected after"):
        scenario_from_dict(
            {"name": "x", "commands": [{"start": 0.0}, {"start": 2.0}, {"start": 1.0}]}
        )
    with pytest.raises(ConfigError, match=r"commands\[0\]\.start"):
        scenario_from_dict({"name": "x", "commands": [{"start": 1.0}]})
    with pytest.raises(ConfigError, match=r"controllers\[0\]: unknown 'pid'"):
        scenario_from_dict({"name": "x", "controllers": ["pid"]})
    with pytest.raises(ConfigError, match=r"high_level\.law\.beta"):
        scenario_from_dict({"name": "x", "high_level": {"law": {"beta": 0.0}}})
    # The law's settings live in its own table, not beside feed_back.
    with pytest.raises(ConfigError, match=r"high_level: unknown key\(s\) \['beta'\]"):
        scenario_from_dict({"name": "x", "high_level": {"beta": 30.0}})


@pytest.mark.parametrize(
    ("data", "key"),
    [
        ({"commands": [{"command": [float("nan"), 0.0, 0.0]}]}, r"commands\[0\]\.command\[0\]"),
        (
            {"disturbances": {"segments": [{"force": [0.0, float("inf"), 0.0]}]}},
            r"disturbances\.segments\[0\]\.force\[1\]",
        ),
        ({"disturbances": {"impulses": [{"time": float("nan")}]}}, r"impulses\[0\]\.time"),
        ({"high_level": {"law": {"alpha": float("nan")}}}, r"high_level\.law\.alpha"),
        ({"high_level": {"law": {"beta": float("inf")}}}, r"high_level\.law\.beta"),
        ({"episode_length": float("inf")}, r"episode_length"),
    ],
)
def test_nan_and_inf_name_the_key(data, key):
    with pytest.raises(ConfigError, match=key + ": expected a finite"):
        scenario_from_dict({"name": "x", **data})


def test_a_segment_may_last_to_the_end_and_events_after_it_are_named(caplog):
    ok = scenario_from_dict(
        {"name": "x", "episode_length": 6.0, "disturbances": {"segments": [{"start": 1.0}]}}
    )
    assert ok.disturbances.segments[0].end == float("inf")
    late = [
        ({"disturbances": {"segments": [{"start": 10.0}]}}, r"segments\[0\]\.start"),
        ({"disturbances": {"impulses": [{"time": 6.0}]}}, r"impulses\[0\]\.time"),
        ({"commands": [{"start": 0.0}, {"start": 7.0}]}, r"commands\[1\]\.start"),
        ({"disturbances": {"random": {"start": 6.5}}}, r"disturbances\.random\.start"),
    ]
    for data, key in late:
        caplog.clear()
        scenario_from_dict({"name": "x", "episode_length": 6.0, **data})
        assert re.search(key + r" = [\d.]+ s is not before the episode's end \(6 s\)", caplog.text)


def test_file_errors_name_the_file_and_key(tmp_path):
    p = tmp_path / "mine.toml"
    p.write_text('num_envs = 2\n[[disturbances.impulses]]\ntime = "soon"\n')
    with pytest.raises(ConfigError, match=r"mine\.toml: disturbances\.impulses\[0\]\.time"):
        load_scenario(p)
    with pytest.raises(ConfigError, match="shipped: "):
        load_scenario("no-such-scenario")


def test_command_schedule_is_piecewise_constant():
    s = scenario_from_dict(
        {
            "name": "x",
            "commands": [
                {"start": 0.0, "command": [0.5, 0, 0]},
                {"start": 1.0, "command": [1.0, 0, 0.2]},
            ],
        }
    )
    assert s.command_at(0.0) == (0.5, 0.0, 0.0)
    assert s.command_at(0.98) == (0.5, 0.0, 0.0)
    assert s.command_at(1.0) == (1.0, 0.0, 0.2)


def test_per_robot_random_protocols():
    base = {"name": "x", "episode_length": 10.0, "num_envs": 5}
    forces = scenario_from_dict(
        {**base, "disturbances": {"random": {"kind": "force", "period": 3.0, "start": 1.0}}}
    )
    script = build_script(forces, 5)
    assert isinstance(script, PerRobotScript)
    np.testing.assert_allclose(script.event_times, [1.0, 4.0, 7.0])
    mags = np.linalg.norm(script.forces_world, axis=-1)
    assert mags.max() <= 50.0 and np.ptp(mags[:, 0]) > 0  # per robot, bounded
    t = np.array([0.5, 1.0, 3.9, 4.0, 9.9])
    fw, ft = script.force_at(t)
    np.testing.assert_allclose(fw[0], 0.0)
    np.testing.assert_allclose(fw[1], script.forces_world[1, 0])
    np.testing.assert_allclose(fw[2], script.forces_world[2, 0])
    np.testing.assert_allclose(fw[3], script.forces_world[3, 1])
    np.testing.assert_allclose(fw[4], script.forces_world[4, 2])
    np.testing.assert_allclose(ft, 0.0)

    imp = scenario_from_dict({**base, "disturbances": {"random": {"kind": "impulse"}}})
    script = build_script(imp, 5)
    t0 = np.array([2.98, 3.0, 5.0, 2.99, 0.0])
    pairs = script.impulses_between(t0, t0 + 0.02)
    hit = sorted(int(np.flatnonzero(m)[0]) for m, _ in pairs)
    assert hit == [1, 3]
    for m, i in pairs:
        r = int(np.flatnonzero(m)[0])
        np.testing.assert_allclose(i.lin_vel, script.impulse_lin_world[r, 0])
        assert np.linalg.norm(i.lin_vel) <= 1.5 and np.linalg.norm(i.ang_vel) <= 1.5
    # same seed, same draws (every controller meets the same disturbances)
    np.testing.assert_array_equal(build_script(imp, 5).impulse_lin_world, script.impulse_lin_world)


def test_scripted_only_gives_a_shared_script():
    s = load_scenario("cable-pulley")
    script = build_script(s, 3)
    assert isinstance(script, DisturbanceScript)
    fw, ft = script.force_at(np.array([1.0, 2.5, 9.0]))
    np.testing.assert_allclose(fw[:, 1], [0.0, 44.1, 44.1])  # world frame: a fixed pulley
    np.testing.assert_allclose(ft, 0.0)


@pytest.mark.parametrize(
    ("stem", "command", "impulse_vx", "terrain_level"),
    [
        ("tracking-ablation-in-range", 1.5, 1.5, 5),
        ("tracking-ablation-within-reach", 1.0, 1.5, 2),
    ],
)
def test_benchmark_copies_of_tracking_ablation_differ_only_where_they_say(
    stem, command, impulse_vx, terrain_level
):
    """The ablation's scenario copies are the Fig. 5 scenario with the command,
    the impulse and the terrain level changed, and nothing else (so their tables compare
    with its)."""
    shipped = load_scenario("tracking-ablation")
    copy = load_scenario(stem)
    assert copy.name == stem
    assert copy.commands[0].command == (command, 0.0, 0.0)
    assert copy.disturbances.impulses[0].lin_vel == (impulse_vx, 0.0, 0.0)
    assert copy.terrain.level == terrain_level
    restored = dataclasses.replace(
        copy,
        name=shipped.name,
        description=shipped.description,
        commands=shipped.commands,
        terrain=dataclasses.replace(copy.terrain, level=shipped.terrain.level),
        disturbances=dataclasses.replace(copy.disturbances, impulses=shipped.disturbances.impulses),
    )
    assert restored == shipped


def test_friction_override_replaces_the_training_range_and_only_it():
    from hybrid_hac.policy.layouts import PRIVILEGED_PARAMS
    from hybrid_hac.sim.randomization import sample_params

    base = scenario_env_config(scenario_from_dict({"name": "x"})).domain_rand
    ice = scenario_env_config(scenario_from_dict({"name": "x", "friction": [0.2, 0.3]}))
    dr = ice.domain_rand
    assert dr.friction == (0.2, 0.3)
    assert dr.friction_skew == 1.0  # uniform in the given range, whatever the training's skew
    assert dataclasses.replace(dr, friction=base.friction) == base
    f = sample_params(dr, 20000, np.random.default_rng(0))[:, PRIVILEGED_PARAMS.index("friction")]
    assert f.min() >= 0.2 and f.max() <= 0.3
    assert abs(f.mean() - 0.25) < 0.002  # uniform: mean (lo + hi) / 2, sd 0.1 / sqrt(12 n)
    with pytest.raises(ConfigError, match=r"friction: expected \[low, high\]"):
        scenario_from_dict({"name": "x", "friction": [0.3, 0.2]})
    with pytest.raises(ConfigError, match=r"friction: expected \[low, high\]"):
        scenario_from_dict({"name": "x", "friction": [0.0, 0.2]})
    with pytest.raises(ConfigError, match=r"friction: needs randomization"):
        scenario_from_dict({"name": "x", "friction": [0.2, 0.3], "randomization": False})


def test_benchmark_copy_of_the_force_card_differs_only_in_the_observer_run():
    """``model-card-force-observer`` is the card's force protocol (same seed, robots and
    forces) with ``hac-analytic`` beside ``hac-low`` and the law not fed back, so the
    observer and the head are scored on the same walk."""
    shipped = load_scenario("model-card-force")
    copy = load_scenario("model-card-force-observer")
    assert copy.controllers == ("hac-low", "hac-analytic")
    assert copy.high_level.feed_back is False
    restored = dataclasses.replace(
        copy,
        name=shipped.name,
        description=shipped.description,
        controllers=shipped.controllers,
        high_level=shipped.high_level,
    )
    assert restored == shipped


def test_the_guided_walks_lead_with_a_leash_and_compare_the_high_levels():
    g = load_scenario("guided-walk")
    leash = g.disturbances.leash
    assert g.commands[0].command == (0.0, 0.0, 0.0)  # every step is yielded to the leash
    assert [leg.speed for leg in leash.path] == [0.5, 0.5, 0.5]
    turn = leash.path[1]
    assert turn.turn_rate * turn.duration == pytest.approx(np.pi / 2, abs=1e-3)
    assert turn.speed / turn.turn_rate == pytest.approx(1.5, abs=1e-3)  # radius [m]
    assert g.controller_labels == (
        "hac-low",
        "hac-analytic",
        "hac-hybrid",
        "hac-analytic-heading",
        "hac-b10",
        "hac-b30",
        "hac-cond-b10",
        "hac-cond-b30",
    )
    cond = {v.label: v for v in g.variants}["hac-cond-b30"].scenario_for(g)
    assert (cond.high_level.law.beta, cond.high_checkpoint) == (30.0, "go1_high_conditioned")
    assert cond.high_level.law.alpha == g.high_level.law.alpha
    assert g.high_level.law.heading_gain == 0.0  # the paper's default: the heading is held
    heading = {v.label: v for v in g.variants}["hac-analytic-heading"].scenario_for(g)
    assert heading.high_level.law.heading_gain == 1.0 and heading.high_level.law.beta == 10.0
    assert isinstance(build_script(g, 2), DisturbanceScript) and build_script(g, 2).leash == leash
    stop = load_scenario("guided-walk-stop").disturbances.leash
    assert stop.path[-1].speed == 0.0 and stop.path[0].speed == 0.6


@pytest.mark.parametrize(
    "variant, key",
    [
        ({"label": "hac-low", "controller": "hac"}, "variants[0].label"),
        ({"label": "x", "controller": "nope"}, "variants[0].controller"),
        ({"label": "x", "controller": "hac", "beta": 0.0}, "variants[0].beta"),
        ({"label": "x", "controller": "hac", "alpha": -1.0}, "variants[0].alpha"),
    ],
)
def test_bad_variants_name_the_key(variant, key):
    with pytest.raises(ConfigError, match=re.escape(key)):
        scenario_from_dict({"name": "v", "controllers": ["hac-low"], "variants": [variant]})


def test_a_repeated_variant_label_is_refused():
    v = {"label": "b30", "controller": "hac", "beta": 30.0}
    with pytest.raises(ConfigError, match=re.escape("variants[1].label")):
        scenario_from_dict({"name": "v", "variants": [v, v]})


def test_a_bad_leash_names_the_key():
    data = {"name": "v", "disturbances": {"leash": {"stiffness": -5.0}}}
    with pytest.raises(ConfigError, match="stiffness"):
        scenario_from_dict(data)
    data = {"name": "v", "disturbances": {"leash": {"path": [{"duration": 1.0, "sped": 1}]}}}
    with pytest.raises(ConfigError, match="sped"):
        scenario_from_dict(data)
