"""One schema check for every file skillplan reads (scenes, training configs, manifests, cards).

A table's schema maps each key to a :class:`Field`: its type, whether it is
required and the closed range a number (or each number of a list) must lie in.
:func:`parse_table` checks a parsed TOML/JSON table against it and raises one
``ValueError`` naming the key (``[cabinet] width must be ...``); the caller adds
the file. Numbers are always finite: NaN and inf are refused for every key.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["Field", "check_number", "parse_table", "read_json", "read_toml", "typed"]

_NAMES = {
    float: "a number",
    int: "an integer",
    str: "a string",
    list: "a list",
    dict: "a table",
    bool: "true or false",
}


@dataclass(frozen=True)
class Field:
    """One key of a table.

    Attributes:
        kind: ``float`` (an int is accepted), ``int``, ``str``, ``bool``, ``dict`` or
            ``list`` (of numbers, each checked against the range).
        required: whether the key must be present.
        low, high: the closed range of a number (``None``: unbounded on that side).
        length: the exact length of a list (``None``: any).
    """

    kind: type
    required: bool = True
    low: float | None = None
    high: float | None = None
    length: int | None = None


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def check_number(where: str, value: float, low: float | None, high: float | None) -> float:
    """Require a finite ``value`` in ``[low, high]``; the message names ``where``."""
    if not math.isfinite(value):
        raise ValueError(f"{where} must be finite, got {value!r}")
    if (low is not None and value < low) or (high is not None and value > high):
        lo = "-inf" if low is None else f"{low:g}"
        hi = "inf" if high is None else f"{high:g}"
        raise ValueError(f"{where} must lie in [{lo}, {hi}], got {value!r}")
    return value


def typed(where: str, value: Any, field: Field) -> Any:
    """``value`` checked against ``field`` (floats returned as ``float``, lists of floats)."""
    kind = field.kind
    if kind is float and _is_number(value):
        return check_number(where, float(value), field.low, field.high)
    if kind is int and isinstance(value, int) and not isinstance(value, bool):
        return int(check_number(where, value, field.low, field.high))
    if kind is list and isinstance(value, list):
        if not all(_is_number(v) for v in value):
            raise ValueError(f"{where} must be a list of numbers, got {value!r}")
        if field.length is not None and len(value) != field.length:
            raise ValueError(f"{where} must hold {field.length} numbers, got {len(value)}")
        return [check_number(where, float(v), field.low, field.high) for v in value]
    if kind in (str, bool, dict) and isinstance(value, kind):
        return value
    raise ValueError(f"{where} must be {_NAMES[kind]}, got {type(value).__name__} {value!r}")


def parse_table(label: str, section: Any, schema: dict[str, Field]) -> dict[str, Any]:
    """Check one table: a mapping, no unknown keys, every required key, each value typed.

    Args:
        label: how messages name the table (``"[cabinet]"``, ``"manifest"``; ``""``: top level).
        section: the parsed table.
        schema: key -> :class:`Field`.

    Returns:
        ``{key: value}`` for the keys present, values as :func:`typed` returns them.
    """
    prefix = f"{label} " if label else ""
    if not isinstance(section, dict):
        raise ValueError(f"{label or 'the file'} must be a table, got {type(section).__name__}")
    unknown = sorted(set(section) - set(schema))
    if unknown:
        raise ValueError(f"unknown {prefix}keys {unknown}")
    missing = sorted(k for k, f in schema.items() if f.required and k not in section)
    if missing:
        raise ValueError(f"missing {prefix}keys {missing}")
    return {k: typed(f"{prefix}{k}", v, schema[k]) for k, v in section.items()}


def _read_text(path: Path, what: str) -> str:
    """The file as UTF-8 text (a leading byte-order mark dropped); errors name it."""
    try:
        return path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise ValueError(f"{what} {path} does not exist") from None
    except IsADirectoryError:
        raise ValueError(f"{what} {path} is a directory, not a file") from None
    except UnicodeDecodeError as err:
        reason = f"{err.reason} at byte {err.start}"
        raise ValueError(f"{what} {path} is not UTF-8 text: {reason}") from None
    except OSError as err:
        raise ValueError(f"{what} {path} cannot be read: {err.strerror}") from None


def read_toml(path: Path, what: str) -> dict[str, Any]:
    """Parse a TOML file; a ``ValueError`` names ``what`` and the file."""
    text = _read_text(path, what)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{what} {path}: not valid TOML: {err}") from None


def read_json(path: Path, what: str) -> Any:
    """Parse a JSON file (NaN, Infinity refused); a ``ValueError`` names ``what`` and the file."""
    text = _read_text(path, what)

    def refuse(token: str) -> Any:
        raise ValueError(f"{what} {path}: {token} is not a JSON number")

    try:
        return json.loads(text, parse_constant=refuse)
    except json.JSONDecodeError as err:
        raise ValueError(f"{what} {path}: not valid JSON: {err}") from None
