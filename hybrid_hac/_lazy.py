"""Lazy package exports (PEP 562): a package's ``__init__`` names what it offers
without importing the submodules that hold it, so that importing one light part (a
config, the admittance law) does not load the simulator or torch.

    __getattr__, __dir__ = lazy_exports(__name__, {"LocomotionEnv": "env", ...})
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable

__all__ = ["lazy_exports"]


def lazy_exports(package: str, table: dict[str, str]) -> tuple[Callable, Callable]:
    """``(__getattr__, __dir__)`` for ``package`` exporting ``{name: submodule}``.

    The first access to a name imports ``package.submodule`` and caches the value in
    the package's namespace; an unknown name raises ``AttributeError`` naming it.
    """

    def __getattr__(name: str):
        sub = table.get(name)
        if sub is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{sub}"), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(table))

    return __getattr__, __dir__
