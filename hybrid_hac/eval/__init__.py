"""Evaluation: the paper's experiments as named scenarios, metrics, tables and plots.

::

    from hybrid_hac.eval import load_scenario, run_scenario
    report = run_scenario(load_scenario("cable-pulley"), ["hac-low", "hac-analytic"], "runs/cp")
    report["controllers"]["hac-low"]["peak_joint_torque"]

* :mod:`.scenario`: :class:`Scenario` (TOML, validated), the shipped scenarios;
* :mod:`.disturbance`: per-robot disturbance schedules (:class:`PerRobotScript`);
* :mod:`.controllers`: the controllers by name and their protocol;
* :mod:`.metrics`: every metric, defined once;
* :mod:`.runner`: :func:`run_scenario`;
* :mod:`.report`: the Table II-style table and the plots;
* :mod:`.cli`: the ``eval`` and ``demo`` subcommands.
"""

from hybrid_hac.eval.controllers import (
    CONTROLLERS,
    Controller,
    HacAnalyticController,
    HacHybridController,
    HacLowController,
    make_controller,
)
from hybrid_hac.eval.disturbance import PerRobotScript, build_script
from hybrid_hac.eval.runner import Recording, record_controller, run_scenario, score
from hybrid_hac.eval.scenario import (
    CONTROLLER_NAMES,
    Scenario,
    available_scenarios,
    load_scenario,
    scenario_env_config,
    scenario_from_dict,
)

__all__ = [
    "CONTROLLERS",
    "CONTROLLER_NAMES",
    "Controller",
    "HacAnalyticController",
    "HacHybridController",
    "HacLowController",
    "PerRobotScript",
    "Recording",
    "Scenario",
    "available_scenarios",
    "build_script",
    "load_scenario",
    "make_controller",
    "record_controller",
    "run_scenario",
    "scenario_env_config",
    "scenario_from_dict",
    "score",
]
