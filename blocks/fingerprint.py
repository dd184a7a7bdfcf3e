"""A digest of everything a kernel's compiled code depends on, for the disk cache key.

numba does not invalidate a cached caller when a callee changes, and it freezes global and
closure values as constants; so the digest covers the source file of each kernel, and
recursively of every function it names through globals and closures, and the value of every
constant it names.
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import os
import types
from typing import Any

import numpy as np


def _python_function(obj: Any) -> types.FunctionType | None:
    target = getattr(obj, "py_func", obj)
    return target if isinstance(target, types.FunctionType) else None


def _source(func: types.FunctionType) -> str:
    """The whole source file of the function's module (so helpers, overloads and constants
    beside it count too), else the function's own source, else its bytecode."""
    try:
        path = inspect.getsourcefile(func)
        if path and os.path.exists(path):
            return _file_text(path, os.stat(path).st_mtime_ns)
        return inspect.getsource(func)
    except (OSError, TypeError):
        code = func.__code__
        return repr((code.co_code, code.co_consts, code.co_names))


@functools.cache
def _file_text(path: str, mtime_ns: int) -> str:
    with open(path, encoding="utf-8") as handle:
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


def _referenced(func: types.FunctionType) -> list[tuple[str, Any]]:
    named = [
        (name, func.__globals__[name])
        for name in func.__code__.co_names
        if name in func.__globals__
    ]
    cells = zip(func.__code__.co_freevars, func.__closure__ or (), strict=True)
    return named + [(name, cell.cell_contents) for name, cell in cells]


def reachable_functions(*objects: Any) -> list[types.FunctionType]:
    """The Python functions behind `objects` and every function they reach by globals/closures."""
    found: dict[int, types.FunctionType] = {}
    pending = list(objects)
    while pending:
        func = _python_function(pending.pop())
        if func is None or id(func) in found:
            continue
        found[id(func)] = func
        pending += [value for _, value in _referenced(func)]
    return list(found.values())


_FINGERPRINTS: dict[tuple[Any, ...], str] = {}


def fingerprint(*objects: Any) -> str:
    """Hex digest of the sources and frozen constants reachable from the given functions.

    Remembered per tuple of function objects: their code does not change while they live
    (an edited module imported again gives new objects), and every build asks again."""
    try:
        return _FINGERPRINTS[objects]
    except KeyError:
        found = _FINGERPRINTS[objects] = _fingerprint(objects)
        return found
    except TypeError:  # an unhashable object among them
        return _fingerprint(objects)


def _fingerprint(objects: tuple[Any, ...]) -> str:
    digest = hashlib.sha256()
    for func in reachable_functions(*objects):
        digest.update(f"{func.__module__}.{func.__qualname__}\n{_source(func)}".encode())
        for name, value in _referenced(func):
            token = None if _python_function(value) is not None else _value_token(value)
            if token is not None:
                digest.update(f"{name}={token}\n".encode())
    return digest.hexdigest()


def importable(*objects: Any) -> bool:
    """Whether every reachable function lives in an imported module (numba's disk cache
    re-imports it when it loads a cached caller; exec'd or unregistered modules cannot be)."""
    return all(inspect.getmodule(func) is not None for func in reachable_functions(*objects))
