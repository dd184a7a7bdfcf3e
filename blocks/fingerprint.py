"""A digest of everything a kernel's compiled code depends on, for the disk cache key.

numba does not invalidate a cached caller when a callee changes, and it freezes global and
closure values as constants; so the digest covers the source file of each kernel and of every
function it can reach, and the value of every constant it names. A function reaches what its
code (and the code nested in it: inner functions, comprehensions) names among its globals,
closure cells and defaults; in a module so reached, whatever of those names the module holds
(`helpmod.g`, `a.b.g`); in a class, its methods (a jitclass's too); at any depth. numpy, numba
and the standard library are not walked: numba compiles its own implementations of them, and
the cache key holds their versions.
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import os
import sys
import types
from dataclasses import dataclass, field
from typing import Any

import numpy as np

_LIBRARIES = frozenset({"numpy", "numba", "llvmlite"} | set(sys.stdlib_module_names))
_MISSING = object()  # a name a namespace does not hold (defining it later may change the code)


def _is_library(module_name: str | None) -> bool:
    return (module_name or "").partition(".")[0] in _LIBRARIES


def _python_function(obj: Any) -> types.FunctionType | None:
    """The Python function behind a function or numba dispatcher, unless a library's."""
    target = getattr(obj, "py_func", obj)
    if not isinstance(target, types.FunctionType) or _is_library(target.__module__):
        return None
    return target


@functools.cache
def _names(code: types.CodeType) -> tuple[str, ...]:
    """Every name the code and the code nested in it look up, sorted (a stable digest order)."""
    found = set(code.co_names)
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            found.update(_names(const))
    return tuple(sorted(found))


def _source(func: types.FunctionType) -> tuple[str, bytes]:
    """(key, text): the whole source file of the function's module (so helpers, overloads and
    constants beside it count too), else the function's own source, else its bytecode."""
    try:
        path = inspect.getsourcefile(func)
        if path and os.path.exists(path):
            return path, _file_text(path, os.stat(path).st_mtime_ns)
        return func.__qualname__, inspect.getsource(func).encode()
    except (OSError, TypeError):
        code = func.__code__
        return func.__qualname__, repr((code.co_code, code.co_consts, code.co_names)).encode()


@functools.cache
def _file_text(path: str, mtime_ns: int) -> bytes:
    with open(path, "rb") as handle:
        return handle.read()


def _value_token(value: Any) -> str | None:
    """A stable token for a constant numba would freeze, or None when it is not a constant."""
    if isinstance(value, bool | int | float | complex | str | bytes | type(None)):
        return repr(value)
    if isinstance(value, np.ndarray):
        return f"array{value.dtype}{value.shape}:" + hashlib.sha256(value.tobytes()).hexdigest()
    if isinstance(value, tuple):
        parts = [_value_token(v) for v in value]
        return None if None in parts else "(" + ",".join(parts) + ")"  # type: ignore[arg-type]
    return None


def _lookup(holder: Any, name: str | None) -> Any:
    """What a namespace (dict) holds under `name`, or a closure cell's contents (name None)."""
    if name is not None:
        return holder.get(name, _MISSING)
    try:
        return holder.cell_contents
    except ValueError:  # an empty cell
        return _MISSING


@dataclass
class _Reach:
    """What some functions reach: the functions, the constants they freeze, and every lookup
    made on the way (namespace or cell, name, value), to tell when a rebinding made it stale."""

    functions: dict[int, types.FunctionType] = field(default_factory=dict)
    constants: dict[str, Any] = field(default_factory=dict)
    lookups: dict[tuple[int, str | None], tuple[Any, str | None, Any]] = field(default_factory=dict)
    modules: set[tuple[int, tuple[str, ...]]] = field(default_factory=set)
    sources: str = ""

    def holds(self) -> bool:
        """Whether every name looked up still gives the same object."""
        return all(_lookup(holder, name) is value for holder, name, value in self.lookups.values())

    def add(self, func: types.FunctionType) -> None:
        """Walk `func` and everything it reaches."""
        pending = [func]
        while pending:
            func = pending.pop()
            if id(func) not in self.functions:
                self.functions[id(func)] = func
                pending += self._named_by(func)

    def _named_by(self, func: types.FunctionType) -> list[types.FunctionType]:
        names = _names(func.__code__)
        found = [self._follow(func.__globals__, name, names, func.__module__) for name in names]
        cells = zip(func.__code__.co_freevars, func.__closure__ or (), strict=True)
        found += [self._follow(cell, None, names, f"{func.__qualname__}.{n}") for n, cell in cells]
        for i, value in enumerate(func.__defaults__ or ()):
            found.append(self._value(f"{func.__qualname__}.__defaults__[{i}]", value, names))
        return [f for group in found for f in group]

    def _follow(
        self, holder: Any, name: str | None, names: tuple[str, ...], where: str
    ) -> list[types.FunctionType]:
        """Look `name` up in `holder`, remember the lookup, and take in what it gives."""
        value = _lookup(holder, name)
        self.lookups[(id(holder), name)] = (holder, name, value)
        return self._value(where if name is None else f"{where}.{name}", value, names)

    def _value(self, label: str, value: Any, names: tuple[str, ...]) -> list[types.FunctionType]:
        """The functions to walk behind one value (a module's attributes among `names`)."""
        if isinstance(value, types.ModuleType):
            return self._module(value, names)
        if isinstance(value, type):
            return _class_functions(value)
        func = _python_function(value)
        if func is not None:
            return [func]
        if _value_token(value) is not None:
            self.constants.setdefault(label, value)
        return []

    def _module(self, module: types.ModuleType, names: tuple[str, ...]) -> list[types.FunctionType]:
        if _is_library(module.__name__) or (id(module), names) in self.modules:
            return []
        self.modules.add((id(module), names))
        namespace = vars(module)
        return [f for name in names for f in self._follow(namespace, name, names, module.__name__)]


def _class_functions(cls: type) -> list[types.FunctionType]:
    """The functions written in a class (a jitclass's methods are in its class_type), unless
    a library's; methods generated into it (a namedtuple's __new__) have no source to cover."""
    if _is_library(cls.__module__):
        return []
    members = [
        *vars(cls).values(),
        *getattr(getattr(cls, "class_type", None), "methods", {}).values(),
    ]
    found = [_python_function(getattr(member, "__func__", member)) for member in members]
    return [func for func in found if func is not None and func.__module__ == cls.__module__]


def _sources_digest(functions: list[types.FunctionType]) -> str:
    digest = hashlib.sha256()
    files: set[str] = set()
    for func in functions:
        key, text = _source(func)
        digest.update(f"{func.__module__}.{func.__qualname__}\n".encode())
        if key not in files:
            files.add(key)
            digest.update(text)
    return digest.hexdigest()


_REACHES: dict[tuple[Any, ...], _Reach] = {}


def _reach(objects: tuple[Any, ...]) -> _Reach:
    """What `objects` reach, remembered per tuple of objects while no lookup made on the way
    gives another object (a reloaded or monkeypatched helper, a rebound closure cell)."""
    try:
        known = _REACHES.get(objects)
    except TypeError:  # an unhashable object among them
        return _walk(objects)
    if known is not None and known.holds():
        return known
    found = _REACHES[objects] = _walk(objects)
    return found


def _walk(objects: tuple[Any, ...]) -> _Reach:
    reach = _Reach()
    for obj in objects:
        func = _python_function(obj)
        if func is not None:
            reach.add(func)
    reach.sources = _sources_digest(list(reach.functions.values()))
    return reach


def reachable_functions(*objects: Any) -> list[types.FunctionType]:
    """The Python functions behind `objects` and every function they reach."""
    return list(_reach(objects).functions.values())


def fingerprint(*objects: Any) -> str:
    """Hex digest of the sources and frozen constants reachable from the given functions.

    The constants are read again at every call (an array can change in place)."""
    reach = _reach(objects)
    digest = hashlib.sha256(reach.sources.encode())
    for label, value in reach.constants.items():
        digest.update(f"{label}={_value_token(value)}\n".encode())
    return digest.hexdigest()


def importable(*objects: Any) -> bool:
    """Whether every reachable function lives in an imported module (numba's disk cache
    re-imports it when it loads a cached caller; exec'd or unregistered modules cannot be)."""
    return all(inspect.getmodule(func) is not None for func in reachable_functions(*objects))
