"""Parameter declarations of blocks: kinds, defaults, shape checks, conversion to kernel arrays."""

from __future__ import annotations

import importlib
import keyword
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import BuildError


class _Required:
    """Marker for a parameter without default."""

    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()

KINDS = ("number", "integer", "choice", "function", "object", "bool", "text")


@dataclass(frozen=True)
class Param:
    """A declared block parameter; as a class attribute of a Block it reads the instance's value.

    kind: `number` (float array; `shape` () scalar, (None,) vector, (None, None) matrix, ints
    fix a dimension, None any shape), `integer`, `bool`, `choice` (one of `choices`), `text`,
    `function` (an njit function, or "module:name" in spec files) or `object` (any Python
    object, e.g. a scipy.signal system; not expressible in a spec file).
    """

    default: Any = REQUIRED
    doc: str = ""
    kind: str = "number"
    shape: tuple[int | None, ...] | None = ()
    choices: tuple[str, ...] = ()
    minimum: float | None = None
    maximum: float | None = None
    name: str = ""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"Param kind must be one of {KINDS}, got {self.kind!r}")

    def __set_name__(self, owner: type, name: str) -> None:
        if not name.isidentifier() or keyword.iskeyword(name) or name.startswith("_"):
            raise TypeError(f"{owner.__name__}: parameter name {name!r} is not a public identifier")
        object.__setattr__(self, "name", name)

    def __get__(self, instance: Any, owner: type | None = None) -> Any:
        if instance is None:
            return self
        return instance.parameters[self.name]

    @property
    def required(self) -> bool:
        """Whether a value must be given."""
        return self.default is REQUIRED

    def describe(self) -> str:
        """A one-line description: kind, shape or choices, default."""
        what = self.kind
        if self.kind == "number" and self.shape:
            what += "[" + ", ".join("n" if d is None else str(d) for d in self.shape) + "]"
        if self.kind == "choice":
            what += " (" + " | ".join(self.choices) + ")"
        if self.minimum is not None:
            what += f" >= {self.minimum:g}"
        if self.maximum is not None:
            what += f" <= {self.maximum:g}"
        default = "required" if self.required else f"default {to_plain(self.default)!r}"
        return f"{what}, {default}" + (f": {self.doc}" if self.doc else "")

    def validate(self, value: Any) -> Any:
        """The value in canonical form, or a BuildError (key: this parameter) saying why."""
        checked = _VALIDATORS[self.kind](self, value)
        if self.minimum is not None and np.any(np.asarray(checked) < self.minimum):
            raise BuildError(f"must be >= {self.minimum:g}, got {to_plain(checked)!r}", self.name)
        if self.maximum is not None and np.any(np.asarray(checked) > self.maximum):
            raise BuildError(f"must be <= {self.maximum:g}, got {to_plain(checked)!r}", self.name)
        return checked


def _number(param: Param, value: Any) -> np.ndarray:
    if isinstance(value, bool | str) or value is None:
        raise BuildError(f"must be a number or array of numbers, got {value!r}", param.name)
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise BuildError(
            f"must be a number or a rectangular array of numbers, got {value!r}", param.name
        ) from None
    if param.shape is not None:
        if array.ndim != len(param.shape):
            expected = {0: "a scalar", 1: "a vector", 2: "a matrix"}.get(
                len(param.shape), f"an array of {len(param.shape)} dimensions"
            )
            raise BuildError(f"must be {expected}, got an array of shape {array.shape}", param.name)
        for axis, (want, got) in enumerate(zip(param.shape, array.shape, strict=True)):
            if want is not None and want != got:
                raise BuildError(
                    f"must have {want} entries along axis {axis}, got shape {array.shape}",
                    param.name,
                )
    if not np.all(np.isfinite(array)):
        raise BuildError(f"must be finite, got {value!r}", param.name)
    array.setflags(write=False)
    return array


def _integer(param: Param, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer | float):
        raise BuildError(f"must be an integer, got {value!r}", param.name)
    if not float(value).is_integer() or abs(value) > 2**53:
        raise BuildError(f"must be an integer (of at most 2^53), got {value!r}", param.name)
    return int(value)


def _bool(param: Param, value: Any) -> bool:
    if not isinstance(value, bool | np.bool_):
        raise BuildError(f"must be true or false, got {value!r}", param.name)
    return bool(value)


def _choice(param: Param, value: Any) -> str:
    if value not in param.choices:
        raise BuildError(
            f"must be one of {', '.join(map(repr, param.choices))}, got {value!r}", param.name
        )
    return str(value)


def _text(param: Param, value: Any) -> str:
    if not isinstance(value, str):
        raise BuildError(f"must be a string, got {value!r}", param.name)
    return value


def _function(param: Param, value: Any) -> Callable:
    if isinstance(value, str):
        return import_object(value, param.name)
    if not callable(value):
        raise BuildError(
            f"must be an njit function or a 'module:function' path, got {value!r}", param.name
        )
    return value


def _object(param: Param, value: Any) -> Any:
    return value


_VALIDATORS: dict[str, Callable[[Param, Any], Any]] = {
    "number": _number,
    "integer": _integer,
    "bool": _bool,
    "choice": _choice,
    "text": _text,
    "function": _function,
    "object": _object,
}


def import_object(path: str, key: str) -> Any:
    """The object named 'package.module:attribute' (imported, never evaluated)."""
    module_name, sep, attribute = path.partition(":")
    if not sep or not module_name or not attribute:
        raise BuildError(f"must be a 'module:function' path, got {path!r}", key)
    try:
        obj: Any = importlib.import_module(module_name)
    except ImportError as exc:
        raise BuildError(f"cannot import module {module_name!r} ({exc})", key) from None
    for part in attribute.split("."):
        if not hasattr(obj, part):
            raise BuildError(f"module {module_name!r} has no attribute {attribute!r}", key)
        obj = getattr(obj, part)
    return obj


def object_path(obj: Any) -> str | None:
    """The 'module:qualname' path that imports `obj` back, or None when there is none."""
    target = getattr(obj, "py_func", obj)
    module, qualname = getattr(target, "__module__", None), getattr(target, "__qualname__", "")
    if not module or "<" in qualname or module == "__main__":
        return None
    try:
        found = import_object(f"{module}:{qualname}", "")
    except BuildError:
        return None
    return f"{module}:{qualname}" if found is obj else None


def to_plain(value: Any) -> Any:
    """A parameter value as TOML-friendly plain Python (numbers, lists, strings)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if callable(value):
        return object_path(value)  # None when it cannot be imported back
    return value


def kernel_array(value: Any) -> np.ndarray:
    """A numeric value as the contiguous, at-least-1-D float64/int64 array a kernel receives."""
    array = np.asarray(value)
    dtype = np.int64 if np.issubdtype(array.dtype, np.integer) else np.float64
    return np.ascontiguousarray(np.atleast_1d(array), dtype=dtype)
