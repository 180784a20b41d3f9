"""Declarative validation of TOML configuration and profiles.

Every profile and configuration file of scanhead (tool families, rigs, head
calibration, drive profiles, the register map) is data, checked on load
against a schema written with :class:`Field` and :class:`Table`. A bad file is
refused with one line that names the file, the key and the problem::

    profiles/drives/rotary.toml: homing.timeout_s: must be > 0, got -1

This module is a leaf (standard library only) so that every package of the
distribution may use it.
"""
from __future__ import annotations

import math
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

__all__ = ["SchemaError", "Field", "Table", "ListOf", "validate", "load_toml", "short_repr", "one_line"]


class SchemaError(ValueError):
    """A configuration document breaks its schema: ``source: key: problem``."""

    def __init__(self, source: str, key: str, problem: str):
        self.source, self.key, self.problem = source, key, problem
        super().__init__(f"{source}: {one_line(key) or '<top>'}: {one_line(problem)}")


_MISSING = object()


@dataclass(frozen=True)
class Field:
    """One scalar or list value.

    ``kind`` is ``bool``, ``int``, ``float`` (ints are accepted and converted),
    ``str`` or ``list``; for lists ``item`` is the element kind (a kind, a
    :class:`Table` or a nested :class:`Field`) and ``length`` an exact length.
    ``min``/``max`` bound numbers inclusively, ``gt``/``lt`` exclusively.
    """

    kind: type
    required: bool = True
    default: Any = _MISSING
    min: float | None = None
    max: float | None = None
    gt: float | None = None
    lt: float | None = None
    choices: Sequence[Any] | None = None
    item: Any = None
    length: int | None = None
    unit: str = ""
    doc: str = ""

    def check(self, value: Any, source: str, key: str) -> Any:
        kind = self.kind
        if kind is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise SchemaError(source, key, f"must be a number, got {short_repr(value)}")
            try:
                value = float(value)
            except OverflowError:  # an integer beyond a double's range
                raise SchemaError(source, key, f"must be finite, got {short_repr(value)}") from None
            if not math.isfinite(value):
                raise SchemaError(source, key, f"must be finite, got {value}")
        elif kind is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise SchemaError(source, key, f"must be an integer, got {short_repr(value)}")
        elif kind is bool:
            if not isinstance(value, bool):
                raise SchemaError(source, key, f"must be true or false, got {short_repr(value)}")
        elif kind is str:
            if not isinstance(value, str):
                raise SchemaError(source, key, f"must be a string, got {short_repr(value)}")
        elif kind is list:
            if not isinstance(value, list):
                raise SchemaError(source, key, f"must be a list, got {short_repr(value)}")
            if self.length is not None and len(value) != self.length:
                raise SchemaError(source, key, f"must have {self.length} elements, got {len(value)}")
            item = self.item
            if item is not None:
                if isinstance(item, type):
                    item = Field(item)
                value = [item.check(v, source, f"{key}[{i}]") for i, v in enumerate(value)]
        else:  # pragma: no cover - schema author error
            raise TypeError(f"unsupported field kind {kind!r}")

        if kind in (int, float):
            if self.min is not None and value < self.min:
                raise SchemaError(source, key, f"must be >= {self.min}, got {value}")
            if self.max is not None and value > self.max:
                raise SchemaError(source, key, f"must be <= {self.max}, got {value}")
            if self.gt is not None and not value > self.gt:
                raise SchemaError(source, key, f"must be > {self.gt}, got {value}")
            if self.lt is not None and not value < self.lt:
                raise SchemaError(source, key, f"must be < {self.lt}, got {value}")
        if self.choices is not None and value not in self.choices:
            raise SchemaError(source, key, f"must be one of {list(self.choices)}, got {short_repr(value)}")
        return value


@dataclass(frozen=True)
class Table:
    """A TOML table with known keys; unknown keys are refused (typos matter)."""

    fields: Mapping[str, Any]
    required: bool = True
    allow_extra: bool = False
    doc: str = ""

    def check(self, value: Any, source: str, key: str) -> dict:
        if not isinstance(value, Mapping):
            raise SchemaError(source, key, f"must be a table, got {short_repr(value)}")
        out: dict[str, Any] = {}
        for name, spec in self.fields.items():
            sub = f"{key}.{name}" if key else name
            if name in value:
                out[name] = spec.check(value[name], source, sub)
            elif isinstance(spec, Field) and spec.default is not _MISSING:
                out[name] = spec.default
            elif isinstance(spec, Table) and not spec.required:
                continue
            elif spec.required:
                raise SchemaError(source, sub, "missing")
        extra = [k for k in value if k not in self.fields]
        if extra and not self.allow_extra:
            raise SchemaError(source, f"{key}.{extra[0]}" if key else extra[0], "unknown key")
        for k in extra:
            out[k] = value[k]
        return out


@dataclass(frozen=True)
class ListOf:
    """An array of tables (``[[entry]]`` in TOML), each checked by ``table``."""

    table: Table
    required: bool = True
    min_length: int = 0
    doc: str = ""

    def check(self, value: Any, source: str, key: str) -> list:
        if not isinstance(value, list):
            raise SchemaError(source, key, f"must be an array of tables, got {short_repr(value)}")
        if len(value) < self.min_length:
            raise SchemaError(source, key, f"needs at least {self.min_length} entries, got {len(value)}")
        return [self.table.check(v, source, f"{key}[{i}]") for i, v in enumerate(value)]


def validate(data: Mapping[str, Any], schema: Table, source: str = "<config>") -> dict:
    """Check ``data`` against ``schema``; return a plain dict with defaults filled."""
    return schema.check(data, source, "")


def load_toml(path: str | Path, schema: Table) -> dict:
    """Read and validate a TOML file; errors name the file, the key and the problem."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SchemaError(str(path), "", "file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SchemaError(str(path), "", f"unreadable ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise SchemaError(str(path), "", f"not valid TOML ({exc})") from None
    except ValueError as exc:  # tomllib's int() past Python's 4300-digit limit
        raise SchemaError(str(path), "", f"not valid TOML ({exc})") from None
    except RecursionError:
        raise SchemaError(str(path), "", "not valid TOML (nested too deep)") from None
    return validate(raw, schema, str(path))


def short_repr(value: Any) -> str:
    """A value as an error message shows it: at most 40 characters."""
    try:
        text = repr(value)
    except ValueError:  # an integer past Python's 4300-digit limit
        return f"an integer of over {sys.get_int_max_str_digits()} digits"
    return text if len(text) <= 40 else text[:37] + "..."


def one_line(text: str) -> str:
    """``text`` for a one-line message: a key named with a newline (TOML and JSON allow it) is escaped."""
    return text if text.isprintable() else text.encode("unicode_escape", "backslashreplace").decode("ascii")
