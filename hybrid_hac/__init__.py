"""hybrid_hac: hierarchical active-compliance control for quadruped robots.

A hybrid of HAC-LOCO's learned two-stage controller with a model-based
momentum observer and an analytic admittance law (see ``docs/`` and the README).
"""

from hybrid_hac._lazy import lazy_exports
from hybrid_hac.errors import (
    CheckpointError,
    ConfigError,
    HybridHacError,
    InputError,
    RobotModelError,
)

__getattr__, __dir__ = lazy_exports(
    __name__,
    {"RobotModel": "robot", "available_robots": "robot", "load_robot": "robot"},
)

__version__ = "0.2.0.dev0"

__all__ = [
    "__version__",
    "CheckpointError",
    "ConfigError",
    "HybridHacError",
    "InputError",
    "RobotModelError",
    "RobotModel",
    "available_robots",
    "load_robot",
]
