"""Helpers for typed, frozen configuration dataclasses.

Every configuration in hybrid_hac is a frozen dataclass with a default per field and
a docstring per field (in the class docstring). :func:`from_dict` builds one from a
(possibly nested) mapping and rejects unknown keys with an error naming the key and
the accepted ones; :func:`to_dict` is its inverse (for checkpoints and logs).
"""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any, TypeVar

from hybrid_hac.errors import ConfigError

__all__ = ["from_dict", "override", "parse_assignment", "positive_int", "replace", "to_dict"]

T = TypeVar("T")


def to_dict(cfg: Any) -> dict[str, Any]:
    """A nested plain-dict copy of a config dataclass (tuples become lists)."""

    def conv(x):
        if dataclasses.is_dataclass(x):
            return {f.name: conv(getattr(x, f.name)) for f in dataclasses.fields(x)}
        if isinstance(x, tuple | list):
            return [conv(v) for v in x]
        if isinstance(x, dict):
            return {k: conv(v) for k, v in x.items()}
        return x

    return conv(cfg)


def _coerce(tp: Any, value: Any, where: str, base: Any = None) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table of {tp.__name__} fields, got {value!r}")
        return from_dict(tp, value, _where=where, _base=base if isinstance(base, tp) else None)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}")
        return tuple(_coerce(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(a, value, where, base)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError("; ".join(errors))
    if origin is typing.Literal:
        allowed = typing.get_args(tp)
        if value not in allowed:
            raise ConfigError(f"{where}: expected one of {list(allowed)}, got {value!r}")
        return value
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table, got {value!r}")
        return dict(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    return value


def _default(f: dataclasses.Field) -> Any:
    """A field's default value (``None`` without one)."""
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def from_dict(cls: type[T], data: dict[str, Any], _where: str = "", _base: Any = None) -> T:
    """Build config ``cls`` from ``data``; unknown keys and wrong types are errors.

    A key that ``data`` leaves out keeps its default, and a nested table sets only the
    keys it gives of the enclosing default: ``{"law": {"beta": 30}}`` for a config whose
    default law is bounded at 1.5 m/s gives that law with beta 30, still bounded.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{_where or cls.__name__}: expected a table, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    names = set(fields)
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(
            f"{_where or cls.__name__}: unknown key(s) {unknown}; accepted keys: {sorted(names)}"
        )
    kwargs = {} if _base is None else {k: getattr(_base, k) for k in names}
    for key, value in data.items():
        where = f"{_where}.{key}" if _where else key
        base = None
        if isinstance(value, dict):
            base = getattr(_base, key) if _base is not None else _default(fields[key])
        kwargs[key] = _coerce(hints[key], value, where, base)
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        # A check in the class itself names its field ("beta: ..."); say where it is.
        field_name = str(exc).split(":", 1)[0].split(".")[0]
        if _where and field_name in names:
            raise ConfigError(f"{_where}.{exc}") from None
        raise


def replace(cfg: T, **changes: Any) -> T:
    """``dataclasses.replace`` that rejects unknown fields with a clear error."""
    names = {f.name for f in dataclasses.fields(cfg)}
    unknown = sorted(set(changes) - names)
    if unknown:
        raise ConfigError(
            f"{type(cfg).__name__}: unknown key(s) {unknown}; accepted keys: {sorted(names)}"
        )
    return dataclasses.replace(cfg, **changes)


def parse_assignment(text: str) -> tuple[str, Any]:
    """``"env.disturbances.promote_tracking=0.5"`` -> ``("env.disturbances...", 0.5)``.

    The value is read as a TOML value (numbers, booleans, quoted strings, arrays);
    ``True`` and ``False`` are booleans as well (Python's spelling of TOML's
    ``true``, ``false``); any other bare word that is not TOML is taken as a string.
    """
    import tomllib

    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"--set: expected KEY=VALUE (dotted key), got {text!r}")
    if raw.strip() in ("True", "False"):
        return key, raw.strip() == "True"
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return key, value


def override(cfg: T, assignments: dict[str, Any]) -> T:
    """A copy of ``cfg`` with dotted fields set, validated like :func:`from_dict`.

    ``override(cfg, {"env.disturbances.promote_tracking": 0.5})``; an unknown key
    anywhere on the path is an error naming it and the accepted keys.
    """
    data = to_dict(cfg)
    for dotted, value in assignments.items():
        node = data
        parts = dotted.split(".")
        for i, part in enumerate(parts[:-1]):
            child = node.get(part) if isinstance(node, dict) else None
            if not isinstance(child, dict):
                where = ".".join(parts[: i + 1])
                raise ConfigError(f"{where}: not a config table (in {dotted!r})")
            node = child
        if parts[-1] not in node:
            where = ".".join(parts[:-1]) or type(cfg).__name__
            raise ConfigError(f"{where}: unknown key {parts[-1]!r}; accepted keys: {sorted(node)}")
        node[parts[-1]] = value
    return from_dict(type(cfg), data)


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1 (a count of robots, samples, epochs)."""
    import argparse

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {value}")
    return value
