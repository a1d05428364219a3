"""One exception base for the package, and the few specialised errors users catch."""

from __future__ import annotations

__all__ = [
    "HybridHacError",
    "ConfigError",
    "RobotModelError",
    "InputError",
    "CheckpointError",
]


class HybridHacError(Exception):
    """Base of every error raised on purpose by hybrid_hac."""


class ConfigError(HybridHacError, ValueError):
    """A configuration key is unknown or a value is out of its range."""


class RobotModelError(HybridHacError, LookupError):
    """A robot is unknown, or its description files cannot be found."""


class InputError(HybridHacError, ValueError):
    """An array has the wrong shape, or holds NaN/inf where numbers are required."""


class CheckpointError(HybridHacError, ValueError):
    """A checkpoint is missing, corrupt, or built for another observation layout."""
