"""Shipped training configurations (TOML files of ``LowLevelConfig`` or
``HighLevelTrainConfig`` fields), by name: ``hybrid-hac train low --config NAME``.

``go1_low_v2``: the paper's stage one with real-actuator randomization (the 10-step
history and MLP encoder; the file says why each field is set). ``hac_low_scratch``: the
HAC low level from scratch on the baselines' budget; ``dcc``: the DCC-style baseline
on that budget (recovery stages, :mod:`hybrid_hac.sim.stages`).
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["available_presets", "preset_path"]

_DIR = Path(__file__).parent


def available_presets() -> list[str]:
    """Names of the shipped presets (file stems), sorted."""
    return sorted(p.stem for p in _DIR.glob("*.toml"))


def preset_path(name: str) -> Path:
    """The TOML file of preset ``name`` (``KeyError`` naming the presets if unknown)."""
    path = _DIR / f"{name}.toml"
    if not path.is_file():
        raise KeyError(f"no preset {name!r}; presets: {available_presets()}")
    return path
