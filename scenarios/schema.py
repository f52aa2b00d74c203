"""Strict loading of nested dataclasses from TOML-like data.

One mechanism for every scenario key: each field's type comes from its annotation, its
documentation, unit, range and source from the :func:`specs.param` metadata it is declared
with. Unknown keys, wrong types and out-of-range values raise :class:`SchemaError` naming the
file, the dotted key and what was expected. This is what makes a typo in a scenario a clear
error rather than a silent default.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from dataclasses import MISSING, Field, dataclass
from typing import Any, Literal, TypeVar, get_args, get_origin, get_type_hints

from specs import in_range, range_text

T = TypeVar("T")


class SchemaError(ValueError):
    """A scenario (or override) does not match the schema. ``str()`` names file and key."""

    def __init__(self, source: str, key: str, problem: str) -> None:
        self.source = source
        self.key = key
        self.problem = problem
        super().__init__(f"{source}: key '{key}': {problem}")


@dataclass(frozen=True)
class FieldDoc:
    key: str
    type: str
    default: str
    unit: str
    range: str
    doc: str
    source: str = ""


def _type_name(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is Literal:
        return " | ".join(repr(a) for a in get_args(tp))
    if origin in (typing.Union, types.UnionType):
        return " | ".join(_type_name(a) for a in get_args(tp))
    if origin is tuple:
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"list of {_type_name(args[0])}"
        return f"[{', '.join(_type_name(a) for a in args)}]"
    if origin is list:
        return f"list of {_type_name(get_args(tp)[0])}"
    if origin is dict:
        return "table (free-form)"
    if tp is type(None):
        return "none"
    if dataclasses.is_dataclass(tp):
        return "table"
    return getattr(tp, "__name__", str(tp))


def _check_range(value: float, f: Field[Any], source: str, key: str) -> None:
    unit = f.metadata.get("unit", "")
    if not math.isfinite(value):
        raise SchemaError(source, key, f"must be finite, got {value!r}")
    if not in_range(value, f.metadata):
        raise SchemaError(source, key, f"{value!r} is out of range {range_text(f.metadata)} {unit}".rstrip())


def _convert(tp: Any, value: Any, source: str, key: str, f: Field[Any] | None) -> Any:
    origin = get_origin(tp)
    expected = _type_name(tp)
    if origin in (typing.Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _convert(a, value, source, key, f)
            except SchemaError as exc:
                errors.append(exc.problem)
        raise SchemaError(source, key, f"expected {expected}, got {value!r}")
    if origin is Literal:
        if value not in get_args(tp):
            raise SchemaError(source, key, f"expected one of {expected}, got {value!r}")
        return value
    if origin is tuple:
        args = get_args(tp)
        if not isinstance(value, list | tuple):
            raise SchemaError(source, key, f"expected {expected}, got {type(value).__name__} {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, source, f"{key}[{i}]", f) for i, v in enumerate(value))
        if len(value) != len(args):
            raise SchemaError(source, key, f"expected {len(args)} values {expected}, got {len(value)}")
        return tuple(
            _convert(a, v, source, f"{key}[{i}]", f) for i, (a, v) in enumerate(zip(args, value, strict=True))
        )
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise SchemaError(source, key, f"expected a table, got {type(value).__name__} {value!r}")
        return load(tp, value, source, prefix=key)  # type: ignore[arg-type]
    if origin is dict:  # a free-form table: its owner checks the keys (the law's gains: controller.registry)
        if not isinstance(value, dict):
            raise SchemaError(source, key, f"expected a table, got {type(value).__name__} {value!r}")
        return {k: _free_value(v, source, f"{key}.{k}") for k, v in value.items()}
    if tp is bool:
        if not isinstance(value, bool):
            raise SchemaError(source, key, f"expected true/false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise SchemaError(source, key, f"expected an integer, got {value!r}")
        if f is not None:
            _check_range(float(value), f, source, key)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise SchemaError(source, key, f"expected a number, got {value!r}")
        if f is not None:
            _check_range(float(value), f, source, key)
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise SchemaError(source, key, f"expected a string, got {value!r}")
        return value
    raise TypeError(f"schema type {tp!r} not supported (key {key})")


def _free_value(value: Any, source: str, key: str) -> Any:
    """A value of a free-form table: finite numbers, true/false, strings, lists and tables of them."""
    if isinstance(value, dict):
        return {k: _free_value(v, source, f"{key}.{k}") for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_free_value(v, source, f"{key}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, float) and not math.isfinite(value):
        raise SchemaError(source, key, f"must be finite, got {value!r}")
    if isinstance(value, bool | int | float | str):
        return value
    raise SchemaError(source, key, f"expected a number, true/false, a string or a list, got {value!r}")


def load(cls: type[T], data: dict[str, Any], source: str, prefix: str = "") -> T:
    """Build dataclass ``cls`` from ``data``; strict about keys, types and ranges."""
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    for k in data:
        if k not in fields:
            known = ", ".join(sorted(fields))
            raise SchemaError(source, f"{prefix}.{k}" if prefix else k, f"unknown key (known: {known})")
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        key = f"{prefix}.{name}" if prefix else name
        if name in data:
            kwargs[name] = _convert(hints[name], data[name], source, key, f)
        elif f.default is MISSING and f.default_factory is MISSING:
            raise SchemaError(source, key, f"required key missing (expected {_type_name(hints[name])})")
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as exc:
        if isinstance(exc, SchemaError):
            raise
        raise SchemaError(source, prefix or "<root>", str(exc)) from exc


def parse_override(text: str) -> tuple[list[str], Any]:
    """Parse ``a.b.c=value`` (value in TOML syntax; bare words are strings)."""
    if "=" not in text:
        raise SchemaError("--set", text, "expected KEY=VALUE")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise SchemaError("--set", text, "empty key")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError as exc:
        bare = raw.strip()
        if bare[:1] in _TOML_OPENERS or bare[:1].isdigit():
            # it starts like an array, table, string or number: a typo there, not a bare word
            raise SchemaError("--set", key, f"value {raw!r} is not valid TOML ({exc})") from None
        value = bare
    return key.split("."), value


#: First characters of a TOML value that is not a bare word: ``--set 'k=[1,'`` is a typo, not a string.
_TOML_OPENERS = frozenset("[{\"'+-")


def apply_override(data: dict[str, Any], path: list[str], value: Any) -> None:
    """Set ``data[path...] = value`` creating intermediate tables."""
    node = data
    for part in path[:-1]:
        nxt = node.setdefault(part, {})
        if not isinstance(nxt, dict):
            raise SchemaError("--set", ".".join(path), f"'{part}' is not a table")
        node = nxt
    node[path[-1]] = value


def describe(cls: type[Any], prefix: str = "") -> list[FieldDoc]:
    """Every key of ``cls`` (recursively) with type, default, unit, range and doc."""
    out: list[FieldDoc] = []
    hints = get_type_hints(cls)
    for f in dataclasses.fields(cls):
        key = f"{prefix}.{f.name}" if prefix else f.name
        tp = hints[f.name]
        inner = [a for a in get_args(tp) if dataclasses.is_dataclass(a)] or (
            [tp] if dataclasses.is_dataclass(tp) else []
        )
        if f.default is not MISSING:
            default = repr(f.default)
        elif f.default_factory is not MISSING:
            default = "(table)" if inner else repr(f.default_factory())
        else:
            default = "required"
        md = f.metadata
        out.append(
            FieldDoc(
                key,
                _type_name(tp),
                default,
                md.get("unit", ""),
                range_text(md),
                md.get("doc", ""),
                md.get("source", ""),
            )
        )
        for sub in inner:
            out.extend(describe(sub, key))  # type: ignore[arg-type]
    return out
