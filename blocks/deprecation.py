"""Old import paths kept working: names that moved are looked up where they went, with a
DeprecationWarning that says where (so `from old.module import X` keeps working)."""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Callable, Mapping
from typing import Any


def moved_names(
    old: str, targets: Mapping[str, str], rest: str | None = None
) -> Callable[[str], Any]:
    """A module `__getattr__` for module `old`: each name of `targets` went to the module, or
    "module:attribute", it maps to; any other name went to module `rest` (None: it is missing)."""

    def __getattr__(name: str) -> Any:
        target = targets.get(name, rest)
        if target is None or name.startswith("__"):
            raise AttributeError(f"module {old!r} has no attribute {name!r}")
        module, _, attribute = target.partition(":")
        attribute = attribute or name
        warnings.warn(
            f"{old}.{name} moved to {module}: import {attribute} from {module}",
            DeprecationWarning,
            stacklevel=2,
        )
        return getattr(importlib.import_module(module), attribute)

    return __getattr__


def moved(old: str, new: str) -> Callable[[str], Any]:
    """A module `__getattr__` for module `old`, which moved to `new` as a whole."""
    return moved_names(old, {}, rest=new)
