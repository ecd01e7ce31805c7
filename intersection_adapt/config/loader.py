"""A generic TOML -> frozen dataclass loader, with field checks declared in field metadata.

A schema class declares each field's checks with ``checked(default, ...)`` and runs them all
from ``__post_init__`` with ``run_checks(self)``, the one function that applies them (a field
of a ``StrEnum`` type is also converted from its spelling there). ``build`` makes a dataclass
from a merged dict, refusing unknown keys and wrong types; ``read`` reads a TOML file and
the chain of files it ``extends``. Nothing here knows the crossing.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
import types
import typing
from collections.abc import Callable
from dataclasses import field
from enum import StrEnum
from pathlib import Path
from typing import Any

from intersection_adapt.errors import ScenarioError
from intersection_adapt.provenance import ROOT

Check = Callable[[str, Any], None]


def checked(default: Any = dataclasses.MISSING, *checks: Check, factory: Any = None) -> Any:
    """A dataclass field whose value must pass every one of ``checks`` (``run_checks``)."""
    if factory is not None:
        return field(default_factory=factory, metadata={"checks": checks})
    return field(default=default, metadata={"checks": checks})


def run_checks(obj: Any) -> None:
    """Convert every ``StrEnum`` field of ``obj`` from its spelling and run every field check.

    Raises:
        ValueError: a value that fails a check; the message names the field.
    """
    for name, enum, checks in _plan(type(obj)):
        value = getattr(obj, name)
        if enum is not None:
            value = _as_enum(name, value, enum)
            object.__setattr__(obj, name, value)
        for check in checks:
            check(name, value)


@functools.cache
def _plan(cls: type) -> tuple[tuple[str, Any, tuple[Check, ...]], ...]:
    """Per field of ``cls``: its name, its type if it holds enum members (else None), and its
    checks; worked out once per class."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        item = hint
        if typing.get_origin(hint) is tuple:
            (item,) = {a for a in typing.get_args(hint) if a is not Ellipsis}
        out.append((f.name, hint if _enum_of(item) else None, f.metadata.get("checks", ())))
    return tuple(out)


def _enum_of(hint: Any) -> type[StrEnum] | None:
    return hint if isinstance(hint, type) and issubclass(hint, StrEnum) else None


def _as_enum(name: str, value: Any, hint: Any) -> Any:
    enum = _enum_of(hint)
    if enum is not None:
        return _member(enum, name, value)
    if typing.get_origin(hint) is tuple:
        (item,) = {a for a in typing.get_args(hint) if a is not Ellipsis}
        if _enum_of(item) is not None:
            return tuple(_member(item, name, v) for v in value)
    return value


def _member(enum: type[StrEnum], name: str, value: Any) -> StrEnum:
    try:
        return enum(value)
    except ValueError:
        spellings = tuple(m.value for m in enum)
        raise ValueError(f"'{name}' must be one of {spellings}, not {value!r}") from None


# --- checks ---------------------------------------------------------------------------------
def finite(name: str, value: Any) -> None:
    if not math.isfinite(value):
        raise ValueError(f"'{name}' must be a finite number, not {value!r}")


def positive(name: str, value: Any) -> None:
    finite(name, value)
    if not value > 0:
        raise ValueError(f"'{name}' must be positive, not {value!r}")


def at_least(low: float) -> Check:
    def check(name: str, value: Any) -> None:
        finite(name, value)
        if not value >= low:
            raise ValueError(f"'{name}' must be at least {low:g}, not {value!r}")

    return check


def fraction(name: str, value: Any) -> None:
    finite(name, value)
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"'{name}' must be in [0, 1], not {value!r}")


def one_of(*allowed: str) -> Check:
    def check(name: str, value: Any) -> None:
        if value not in allowed:
            raise ValueError(
                f"'{name}' must be {' or '.join(repr(a) for a in allowed)}, not {value!r}"
            )

    return check


def each(*checks: Check) -> Check:
    """Every item of a tuple passes ``checks``."""

    def check(name: str, values: Any) -> None:
        for value in values:
            for c in checks:
                c(name, value)

    return check


def non_empty(name: str, value: Any) -> None:
    if not value:
        raise ValueError(f"'{name}' must not be empty")


def increasing(name: str, values: Any) -> None:
    if any(v <= 0 for v in values) or list(values) != sorted(set(values)):
        raise ValueError(f"'{name}' must be increasing positive numbers")


# --- building -------------------------------------------------------------------------------
def deep_merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """A new dict: ``override`` merged into ``base``, recursing into nested dicts."""
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = value
    return out


def _check_type(value: Any, hint: Any, where: str, source: str) -> Any:
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ScenarioError(f"{source}: '{where}' must be a number, not {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{source}: '{where}' must be a whole number, not {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{source}: '{where}' must be true or false, not {value!r}")
        return value
    if hint is str or _enum_of(hint) is not None:  # an enum's spelling is checked by its class
        if not isinstance(value, str):
            raise ScenarioError(f"{source}: '{where}' must be a string, not {value!r}")
        return value
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        errors = []
        for option in typing.get_args(hint):
            if option is type(None) and value is None:
                return None
            try:
                return _check_type(value, option, where, source)
            except ScenarioError as err:
                errors.append(err)
        raise errors[0]
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ScenarioError(f"{source}: '{where}' must be a list, not {value!r}")
        (item,) = {a for a in typing.get_args(hint) if a is not Ellipsis}
        return tuple(_check_type(v, item, f"{where}[]", source) for v in value)
    raise TypeError(f"unsupported field type {hint!r} at {where}")


def build(cls: type, data: dict[str, Any], source: str, prefix: str = "") -> Any:
    """A frozen dataclass from a (merged) dict, rejecting unknown keys and wrong types.

    Raises:
        ScenarioError: an unknown key, a wrong type or a failed check, naming ``source``.
    """
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ScenarioError(f"{source}: unknown key '{prefix}{unknown[0]}'")
    kwargs = {}
    for name, value in data.items():
        hint = hints[name]
        where = f"{prefix}{name}"
        if dataclasses.is_dataclass(hint):
            if not isinstance(value, dict):
                raise ScenarioError(f"{source}: '{where}' must be a table")
            kwargs[name] = build(hint, value, source, prefix=f"{where}.")
        else:
            kwargs[name] = _check_type(value, hint, where, source)
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as err:
        raise ScenarioError(f"{source}: {_prefixed(str(err), prefix)}") from None


def _prefixed(message: str, prefix: str) -> str:
    """A check's message with its key named in full (``'gap_px'`` -> ``'rule.gap_px'``)."""
    if prefix and message.startswith("'"):
        return "'" + prefix + message[1:]
    return message


def shown(path: Path) -> str:
    """``path`` as a message names it: relative to the repository root when inside it."""
    try:
        return path.resolve().relative_to(ROOT).as_posix()
    except ValueError:
        return str(path)


def read(path: Path, find: Callable[[str, Path], list[Path]], chain: tuple[Path, ...] = ()):
    """The TOML table of ``path``, merged over the files it ``extends``.

    Args:
        path: the file.
        find: where a parent named ``NAME`` may be, given the child's path, in order; the
            first that exists is read.
        chain: the files already being read (an ``extends`` loop is an error).

    Raises:
        ScenarioError: a missing file or parent, bad TOML, or a loop.
    """
    if not path.is_file():
        raise ScenarioError(f"{shown(path)}: no such scenario file")
    if path.resolve() in chain:
        raise ScenarioError(f"{shown(path)}: 'extends' loops back to itself")
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ScenarioError(f"{shown(path)}: not valid TOML ({err})") from None
    parent = data.pop("extends", None)
    if parent is None:
        return data
    if not isinstance(parent, str):
        raise ScenarioError(f"{shown(path)}: 'extends' must be a scenario name")
    candidates = find(parent, path)
    found = next((c for c in candidates if c.is_file()), candidates[0])
    return deep_merge(read(found, find, (*chain, path.resolve())), data)
