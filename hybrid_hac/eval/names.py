"""The evaluation's names, without its machinery: the registered controllers and the
shipped scenarios (what ``hybrid-hac eval --help`` lists, imported without NumPy)."""

from __future__ import annotations

from importlib import resources

__all__ = ["CONTROLLER_NAMES", "available_scenarios", "shipped_scenarios_dir"]

CONTROLLER_NAMES: tuple[str, ...] = (
    "hac-low",
    "hac-analytic",
    "hac",
    "hac-hybrid",
    "dcc",
    "pa-loco",
    "pa-loco-teacher",
    "hac-low-scratch",
)
"""Controllers a scenario may name (see :mod:`hybrid_hac.eval.controllers`)."""


def shipped_scenarios_dir():
    """The folder of the shipped scenario files (an importlib resource)."""
    return resources.files("hybrid_hac.eval") / "scenarios"


def available_scenarios() -> list[str]:
    """Names of the shipped scenarios."""
    return sorted(
        p.name[: -len(".toml")]
        for p in shipped_scenarios_dir().iterdir()
        if p.name.endswith(".toml")
    )
