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

from hybrid_hac._lazy import lazy_exports

__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "CONTROLLERS": "controllers",
        "Controller": "controllers",
        "HacAnalyticController": "controllers",
        "HacHybridController": "controllers",
        "HacLowController": "controllers",
        "make_controller": "controllers",
        "PerRobotScript": "disturbance",
        "build_script": "disturbance",
        "Recording": "runner",
        "record_controller": "runner",
        "run_scenario": "runner",
        "score": "runner",
        "CONTROLLER_NAMES": "scenario",
        "Scenario": "scenario",
        "available_scenarios": "scenario",
        "load_scenario": "scenario",
        "scenario_env_config": "scenario",
        "scenario_from_dict": "scenario",
    },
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
