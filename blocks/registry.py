"""Block types by name: the built-in library, plus third-party types from entry points.

The built-in types (blocks.library) register themselves with @register when the package
`blocks` is imported. Third-party packages (and `plants`, `controllers`) declare theirs in the
entry-point group `ltvff.blocks`, `name = "package.module:BlockClass"`; they load only when a
name asks for them.
"""

from __future__ import annotations

import importlib.metadata
from functools import cache
from typing import TypeVar

from .block import Block
from .errors import BuildError

ENTRY_POINT_GROUP = "ltvff.blocks"

_REGISTERED: dict[str, type[Block]] = {}

B = TypeVar("B", bound=type[Block])


def register(cls: B) -> B:
    """Class decorator: make a Block subclass available by its `type_name`."""
    if not (isinstance(cls, type) and issubclass(cls, Block)) or not cls.type_name:
        raise TypeError(f"register() takes a Block subclass with a type_name, got {cls!r}")
    known = _REGISTERED.get(cls.type_name)
    if known is not None and known.__qualname__ != cls.__qualname__:
        raise TypeError(
            f"block type {cls.type_name!r} is already registered by "
            f"{known.__module__}.{known.__qualname__}"
        )
    _REGISTERED[cls.type_name] = cls
    return cls


@cache
def _entry_points() -> dict[str, importlib.metadata.EntryPoint]:
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}


def _load_entry_point(name: str) -> type[Block]:
    entry = _entry_points()[name]
    try:
        cls = entry.load()
    except Exception as exc:
        raise BuildError(f"block type {name!r} failed to load from {entry.value}: {exc}") from exc
    if not (isinstance(cls, type) and issubclass(cls, Block)):
        raise BuildError(f"entry point {name!r} ({entry.value}) is not a Block subclass")
    _REGISTERED.setdefault(name, cls)
    return cls


def block_type(name: str) -> type[Block]:
    """The Block class registered as `name`, or a BuildError listing the known names."""
    if name in _REGISTERED:
        return _REGISTERED[name]
    if name in _entry_points():
        return _load_entry_point(name)
    known = ", ".join(sorted(set(_REGISTERED) | set(_entry_points())))
    raise BuildError(f"unknown block type {name!r}; known types: {known}", "type")


def block_types() -> dict[str, type[Block]]:
    """Every known block type, loading all entry points."""
    for name in _entry_points():
        if name not in _REGISTERED:
            _load_entry_point(name)
    return dict(sorted(_REGISTERED.items()))
