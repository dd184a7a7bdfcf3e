"""Parameter declarations of blocks: kinds, defaults, shape checks, conversion to kernel arrays."""

from __future__ import annotations

import importlib
import keyword
import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba.core.registry import CPUDispatcher

from .errors import BuildError


class _Required:
    """Marker for a parameter without default."""

    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()

INTEGER_LIMIT = 2**53  # integer parameters: exact as floats, inside the kernels' int64
_NAME = r"[^\W\d]\w*"  # a Python identifier
OBJECT_PATH = re.compile(rf"{_NAME}(\.{_NAME})*:{_NAME}(\.{_NAME})*")

KINDS = ("number", "integer", "choice", "function", "object", "bool", "text")
NUMERIC_KINDS = ("number", "integer", "bool")  # kinds whose values are kernel arrays


@dataclass(frozen=True)
class Param:
    """A declared block parameter; as a class attribute of a Block it reads the instance's value.

    kind: `number` (float array; `shape` () scalar, (None,) vector, (None, None) matrix, ints
    fix a dimension, None any shape), `integer`, `bool`, `choice` (one of `choices`), `text`,
    `function` (an njit function, or "module:name" in spec files) or `object` (any Python
    object, e.g. a scipy.signal system; not expressible in a spec file).

    Bounds: `minimum`/`maximum` inclusive, `above`/`below` exclusive, `positive` for above 0.
    `optional`: the value may be left out (None; for a number also an empty array), and the
    block derives it. `structural`: a new value changes the block's structure (a port width,
    the state size, the kernels), so a running simulation cannot take it and a sweep rebuilds
    for it; by default true for the kinds that are not numbers (choice, text, function,
    object), declared true for numbers that size something.
    """

    default: Any = REQUIRED
    doc: str = ""
    kind: str = "number"
    shape: tuple[int | None, ...] | None = ()
    choices: tuple[str, ...] = ()
    minimum: float | None = None
    maximum: float | None = None
    above: float | None = None
    below: float | None = None
    positive: bool = False
    optional: bool = False
    structural: bool | None = None
    name: str = ""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"Param kind must be one of {KINDS}, got {self.kind!r}")
        if self.positive:
            above = 0.0 if self.above is None else max(self.above, 0.0)
            object.__setattr__(self, "above", above)
        if self.optional and self.default is REQUIRED:
            object.__setattr__(self, "default", None)
        if self.optional and self.default is not None:
            raise ValueError("an optional Param's default is None (left out: the block derives it)")
        if self.structural is None:
            object.__setattr__(self, "structural", self.kind not in NUMERIC_KINDS)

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
        bounds = [f"{relation} {self.bound(value)}" for relation, value in self.bounds()]
        if bounds:
            what += " " + " and ".join(bounds)
        if self.structural and self.kind in NUMERIC_KINDS:
            what += ", structural"
        if self.optional:
            default = "optional"
        else:
            default = "required" if self.required else f"default {to_plain(self.default)!r}"
        return f"{what}, {default}" + (f": {self.doc}" if self.doc else "")

    def bounds(self) -> list[tuple[str, float]]:
        """The declared bounds as (relation, value) pairs: '>=', '>', '<=', '<'."""
        pairs = [(">=", self.minimum), (">", self.above), ("<=", self.maximum), ("<", self.below)]
        return [(relation, value) for relation, value in pairs if value is not None]

    def bound(self, value: float) -> str:
        """A bound as text: exact for an integer parameter, shortest form for a number."""
        return str(int(value)) if self.kind == "integer" else f"{value:g}"

    def validate(self, value: Any) -> Any:
        """The value in canonical form (None for an optional value left out), or a BuildError
        (key: this parameter) saying why."""
        if self.optional and _left_out(self, value):
            return None
        return _VALIDATORS[self.kind](self, value)


def _left_out(param: Param, value: Any) -> bool:
    """Whether `value` leaves an optional parameter out: None, or an empty number array."""
    if value is None:
        return True
    if param.kind != "number" or isinstance(value, str):
        return False
    try:
        return np.size(value) == 0
    except (TypeError, ValueError):
        return False


def _number(param: Param, value: Any) -> np.ndarray:
    """A number parameter's value as a read-only float array: a valid float for a scalar
    parameter (a sweep's every run) without the array checks, which decide the rest."""
    if isinstance(value, float) and _plain_scalar(param, value):
        array = np.array(value, dtype=np.float64)
        array.setflags(write=False)
        return array
    return _number_array(param, value)


def _number_array(param: Param, value: Any) -> np.ndarray:
    if isinstance(value, bool | str) or value is None:
        raise BuildError(f"must be a number or array of numbers, got {value!r}", param.name)
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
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
    if array.size == 0 and not _empty_default(param):
        what = f" ({param.doc})" if param.doc else ""
        raise BuildError(f"must not be empty{what}, got {value!r}", param.name)
    if not np.all(np.isfinite(array)):
        raise BuildError(f"must be finite, got {value!r}", param.name)
    _check_bounds(param, array)
    array.setflags(write=False)
    return array


def _plain_scalar(param: Param, value: float) -> bool:
    """Whether a float is valid for a number parameter that takes a scalar, checked as the
    general path checks its 0-d array (finite, every bound held); False sends it there."""
    if param.shape not in (None, ()) or not math.isfinite(value):
        return False
    return all(_HOLDS_SCALAR[relation](value, float(bound)) for relation, bound in param.bounds())


def _empty_default(param: Param) -> bool:
    """Whether the parameter's default is an empty array: then empty means 'not given' (e.g.
    derive it); otherwise an empty value has no meaning (a gain of no channels)."""
    return not param.required and np.size(param.default) == 0


_HOLDS = {
    ">=": np.greater_equal,
    ">": np.greater,
    "<=": np.less_equal,
    "<": np.less,
}
_HOLDS_SCALAR: dict[str, Callable[[float, float], bool]] = {
    ">=": float.__ge__,
    ">": float.__gt__,
    "<=": float.__le__,
    "<": float.__lt__,
}


def _check_bounds(param: Param, array: np.ndarray) -> None:
    """Refuse entries outside the declared bounds, naming the parameter and the bound."""
    for relation, value in param.bounds():
        if not np.all(_HOLDS[relation](array, value)):
            raise BuildError(
                f"must be {relation} {param.bound(value)}, got {to_plain(array)!r}", param.name
            )


def integral(value: Any) -> int | None:
    """`value` as an int when it is a whole number of magnitude at most 2^53 (exact as a float,
    well inside the int64 a kernel holds), else None; booleans and strings are not numbers."""
    if isinstance(value, bool | np.bool_) or not isinstance(
        value, int | float | np.integer | np.floating
    ):
        return None
    if not -INTEGER_LIMIT <= value <= INTEGER_LIMIT or not float(value).is_integer():
        return None
    return int(value)


def _integer(param: Param, value: Any) -> int | str:
    word = param.default if isinstance(param.default, str) else None
    if isinstance(value, str) and value == word:
        return word  # a word default ("auto"): the block derives the number when built
    low, high = _integer_span(param)
    number = integral(value)
    if number is None or not low <= number <= high:
        span = f">= {_integer_text(low)} and <= {_integer_text(high)}"
        also = "" if word is None else f", or {word!r}"
        raise BuildError(f"must be an integer {span}{also}, got {value!r}", param.name)
    return number


def _integer_span(param: Param) -> tuple[int, int]:
    """The smallest and largest integer the bounds admit, within ±2^53."""
    lows = [-INTEGER_LIMIT]
    highs = [INTEGER_LIMIT]
    if param.minimum is not None:
        lows.append(math.ceil(param.minimum))
    if param.above is not None:
        lows.append(math.floor(param.above) + 1)
    if param.maximum is not None:
        highs.append(math.floor(param.maximum))
    if param.below is not None:
        highs.append(math.ceil(param.below) - 1)
    return max(lows), min(highs)


def _integer_text(number: int) -> str:
    """An integer bound as text, the ±2^53 limit by name."""
    return {INTEGER_LIMIT: "2^53", -INTEGER_LIMIT: "-2^53"}.get(number, str(number))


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
    found = import_object(value, param.name) if isinstance(value, str) else value
    if not isinstance(found, CPUDispatcher):
        raise BuildError(
            f"must be a numba.njit function (decorate it with @numba.njit) or the "
            f"'module:function' path of one, got {value!r}",
            param.name,
        )
    return found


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
    """The object named 'package.module:attribute' (imported, never evaluated): the form is
    checked before anything is imported; a module that fails to import is a BuildError."""
    if not OBJECT_PATH.fullmatch(path):
        raise BuildError(
            f"must be a 'package.module:function' path of Python identifiers, got {path!r}", key
        )
    module_name, _, attribute = path.partition(":")
    try:
        obj: Any = importlib.import_module(module_name)
    except Exception as exc:  # the module's own code ran and failed: report it, whatever it was
        raise BuildError(
            f"cannot import module {module_name!r} ({type(exc).__name__}: {exc})", key
        ) from None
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
