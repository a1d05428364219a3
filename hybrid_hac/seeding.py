"""The random streams derived from one seed, in one place.

Each consumer draws from ``numpy.random.default_rng([seed, STREAM])`` with its own
``STREAM``, so that the streams are independent of each other and of the
environment's main stream ``default_rng(seed)`` (domain randomization, commands,
resets): what one part draws does not shift what another sees.

Known exception: the terrain tiles (:class:`~hybrid_hac.sim.terrain.TerrainBank`) are
drawn from ``default_rng(seed)`` too, once, when the environment is built; the main
stream is a fresh ``default_rng(seed)`` of its own, so its first draws repeat the
terrain's. Kept as it is so that the terrain of every earlier result (the tracking
ablation's rough ground above all) is reproduced.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "EVAL_DISTURBANCES",
    "HIGH_LEVEL_IMPEDANCE",
    "OBSERVER_SURROGATE",
    "SENSOR_NOISE",
    "stream",
]

SENSOR_NOISE = 1
"""The environment's sensor noise (:class:`~hybrid_hac.sim.env.Go1Env`)."""
HIGH_LEVEL_IMPEDANCE = 2
"""Stage two's per-episode (alpha, beta) draws."""
OBSERVER_SURROGATE = 3
"""Stage two's observer-error surrogate."""
EVAL_DISTURBANCES = 4
"""The evaluation's random disturbance protocols (identical for every controller)."""


def stream(seed: int, which: int) -> np.random.Generator:
    """The generator of stream ``which`` (one of this module's constants) for ``seed``."""
    return np.random.default_rng([int(seed), int(which)])
