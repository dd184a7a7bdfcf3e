"""The values of a scenario's own tables ([study], [learning]) read and checked one by one:
a value of the wrong type or out of range is a BuildError keyed SECTION.KEY."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from blocks import BuildError


def text(table: Mapping[str, Any], section: str, key: str, default: str | None) -> str | None:
    """A string (the default, None included, when absent)."""
    value = table.get(key, default)
    if value is not None and not isinstance(value, str):
        raise BuildError(f"must be a string, got {value!r}", f"{section}.{key}")
    return value


def _real(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def positive(table: Mapping[str, Any], section: str, key: str, default: float) -> float:
    """A finite number > 0."""
    value = table.get(key, default)
    if not (_real(value) and value > 0):
        raise BuildError(f"must be a positive number, got {value!r}", f"{section}.{key}")
    return float(value)


def non_negative(table: Mapping[str, Any], section: str, key: str, default: float) -> float:
    """A finite number >= 0."""
    value = table.get(key, default)
    if not _real(value):
        raise BuildError(f"must be a number, got {value!r}", f"{section}.{key}")
    if value < 0:
        raise BuildError(f"must be >= 0, got {value!r}", f"{section}.{key}")
    return float(value)


def count(table: Mapping[str, Any], section: str, key: str, default: int, least: int) -> int:
    """An integer >= least."""
    value = table.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or value < least:
        raise BuildError(f"must be an integer >= {least}, got {value!r}", f"{section}.{key}")
    return value
