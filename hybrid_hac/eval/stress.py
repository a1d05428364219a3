"""Stress curves: survival against the size of the disturbance, per controller.

``stress_curve(scenario, "force", bounds)`` runs a scenario with a random protocol
(:class:`~hybrid_hac.eval.scenario.RandomProtocol`) once per bound, the protocol's
``force_max`` [N] (``"force"``) or ``impulse_lin_max`` [m/s] (``"impulse"``) set to
it and everything else kept (same seeds, so every controller meets the same robots and
the same draws scaled to the bound), and writes under ``out_dir``:

* ``<kind>_<bound>/``: each run's report (:func:`~hybrid_hac.eval.runner.run_scenario`);
* ``stress_<kind>.json``: per controller and bound the survival and its Wilson 95 %
  interval, and the breaking point;
* ``stress_<kind>.md``: the same as a table;
* ``stress_<kind>.png``: the curves with their intervals.

The breaking point of a controller is the smallest bound at which its survival falls
below :data:`BREAK_SURVIVAL` (``None`` if it never does within the bounds).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import logging
from pathlib import Path
from typing import Literal

from hybrid_hac.errors import ConfigError
from hybrid_hac.eval.scenario import Scenario

__all__ = ["BREAK_SURVIVAL", "DEFAULT_BOUNDS", "stress_curve", "with_bound"]

log = logging.getLogger(__name__)

Kind = Literal["force", "impulse"]

DEFAULT_BOUNDS: dict[str, tuple[float, ...]] = {
    "force": (50.0, 75.0, 100.0, 125.0, 150.0),
    "impulse": (1.5, 2.0, 2.5, 3.0, 3.5, 4.0),
}
"""Bounds of the persistent force [N] and of the velocity impulse [m/s]."""

BREAK_SURVIVAL = 0.9
"""Survival below which a controller counts as broken at a bound."""

_FIELD = {"force": "force_max", "impulse": "impulse_lin_max"}
_UNIT = {"force": "N", "impulse": "m/s"}


def with_bound(scenario: Scenario, kind: Kind, bound: float) -> Scenario:
    """``scenario`` with its random protocol's bound set (and a name that says so).

    Raises:
        ConfigError: no random protocol of that kind, or a bound below 0.
    """
    r = scenario.disturbances.random
    if r is None or r.kind != kind:
        have = "none" if r is None else repr(r.kind)
        raise ConfigError(
            f"disturbances.random.kind: a {kind} stress curve needs a scenario with a "
            f"random {kind!r} protocol (table2-constant for forces, table2-instant for "
            f"impulses); {scenario.name!r} has {have}"
        )
    if not bound >= 0:
        raise ConfigError(f"bounds: expected values >= 0 [{_UNIT[kind]}], got {bound}")
    r = dataclasses.replace(r, **{_FIELD[kind]: float(bound)})
    d = dataclasses.replace(scenario.disturbances, random=r)
    return dataclasses.replace(scenario, disturbances=d, name=f"{scenario.name}-{kind}-{bound:g}")


def stress_curve(
    scenario: Scenario,
    kind: Kind,
    bounds: tuple[float, ...] | list[float] | None = None,
    controllers: list | tuple | None = None,
    out_dir: str | Path = "runs/stress",
    num_envs: int | None = None,
    low: str | Path | None = None,
    high: str | Path | None = None,
) -> dict:
    """Run the scenario at every bound and write the curve (see the module docstring).

    Args:
        scenario: with a random protocol of ``kind``.
        kind: ``"force"`` or ``"impulse"``.
        bounds: increasing bounds [N] or [m/s]; default :data:`DEFAULT_BOUNDS`.
        controllers: as for :func:`~hybrid_hac.eval.runner.run_scenario` (built once).
        out_dir: output folder.
        num_envs: robots per run (default the scenario's).
        low, high: checkpoints of controllers given by name.

    Returns:
        The content of ``stress_<kind>.json``: ``{"kind", "unit", "bounds",
        "controllers": {name: {"survival": [...], "ci95_low": [...], "ci95_high":
        [...], "breaks_at": bound or None}}, "files"}``.
    """
    from hybrid_hac.eval.controllers import build_controllers
    from hybrid_hac.eval.runner import run_scenario

    if kind not in _FIELD:
        raise ConfigError(f"kind: expected one of {list(_FIELD)}, got {kind!r}")
    bounds = tuple(float(b) for b in (DEFAULT_BOUNDS[kind] if bounds is None else bounds))
    if not bounds or any(b2 <= b1 for b1, b2 in itertools.pairwise(bounds)):
        raise ConfigError(f"bounds: expected increasing values, got {list(bounds)}")
    with_bound(scenario, kind, bounds[0])  # the scenario fits the kind
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    built = build_controllers(scenario, controllers, low=low, high=high)
    curves: dict[str, dict[str, list]] = {
        c.name: {"survival": [], "ci95_low": [], "ci95_high": []} for c in built
    }
    for b in bounds:
        s = with_bound(scenario, kind, b)
        log.info("stress %s: %s bound %g %s", scenario.name, kind, b, _UNIT[kind])
        report = run_scenario(
            s, built, out / f"{kind}_{b:g}", num_envs=num_envs, plots=False, save_robots=0
        )
        for name, m in report["controllers"].items():
            curves[name]["survival"].append(m["survival_rate"])
            curves[name]["ci95_low"].append(m["survival_ci95_low"])
            curves[name]["ci95_high"].append(m["survival_ci95_high"])
    for c in curves.values():
        broken = [b for b, sv in zip(bounds, c["survival"], strict=True) if sv < BREAK_SURVIVAL]
        c["breaks_at"] = broken[0] if broken else None
    result = {
        "scenario": scenario.name,
        "kind": kind,
        "unit": _UNIT[kind],
        "bounds": list(bounds),
        "num_envs": int(scenario.num_envs if num_envs is None else num_envs),
        "break_survival": BREAK_SURVIVAL,
        "controllers": curves,
    }
    files = {"table": str(out / f"stress_{kind}.md"), "json": str(out / f"stress_{kind}.json")}
    (out / f"stress_{kind}.md").write_text(stress_table(result))
    png = _plot(result, out / f"stress_{kind}.png")
    if png is not None:
        files["plot"] = str(png)
    result["files"] = files
    (out / f"stress_{kind}.json").write_text(json.dumps(result, indent=2))
    return result


def stress_table(result: dict) -> str:
    """The curve as a Markdown table: bounds as rows, controllers as columns, each cell
    ``survival [interval]`` in %, and the breaking points."""
    names = list(result["controllers"])
    unit = result["unit"]
    lines = [
        f"**{result['scenario']}**, {result['kind']} bound ({unit}), "
        f"{result['num_envs']} robots per run: survival % [Wilson 95 % interval]",
        "",
        f"| bound ({unit}) | " + " | ".join(names) + " |",
        "| ---: | " + " | ".join("---:" for _ in names) + " |",
    ]
    for k, b in enumerate(result["bounds"]):
        cells = []
        for n in names:
            c = result["controllers"][n]
            cells.append(
                f"{100 * c['survival'][k]:.1f} [{100 * c['ci95_low'][k]:.1f}, "
                f"{100 * c['ci95_high'][k]:.1f}]"
            )
        lines.append(f"| {b:g} | " + " | ".join(cells) + " |")
    brk = [result["controllers"][n]["breaks_at"] for n in names]
    lines.append(
        f"| below {100 * result['break_survival']:.0f} % from | "
        + " | ".join("-" if b is None else f"{b:g}" for b in brk)
        + " |"
    )
    return "\n".join(lines) + "\n"


def _plot(result: dict, path: Path) -> Path | None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        log.warning("matplotlib is not installed: no stress plot (pip install matplotlib)")
        return None
    import numpy as np

    b = np.asarray(result["bounds"])
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for name, c in result["controllers"].items():
        sv = 100 * np.asarray(c["survival"])
        lo = 100 * np.asarray(c["ci95_low"])
        hi = 100 * np.asarray(c["ci95_high"])
        ax.plot(b, sv, marker="o", label=name)
        ax.fill_between(b, lo, hi, alpha=0.15)
    ax.axhline(100 * result["break_survival"], color="grey", lw=0.8, ls="--")
    ax.set_xlabel(f"{result['kind']} bound ({result['unit']})")
    ax.set_ylabel("survival (%), 95 % interval shaded")
    ax.set_title(f"{result['scenario']}: {result['num_envs']} robots per point")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
