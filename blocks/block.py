"""The Block: an immutable description (ports, widths, feedthrough, rate, parameters) plus kernels.

A block's behaviour is two pure numba kernels on float64 arrays,

    output(t, p, x, u, y)   # write every output port from time, parameters, state and inputs
    update(t, p, x, u)      # advance the state x in place to the next sample of the block

where `p`, `u` and `y` are namedtuples with one array per parameter, input port and output
port (`p.gain`, `u.force`, `y.position`) and `x` is the block's state vector. The built system
owns every number; the block object holds none, so one block can serve many runs.
"""

from __future__ import annotations

import inspect
import keyword
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, ClassVar

import numba
import numpy as np

from .errors import BuildError
from .params import NUMERIC_KINDS, Param, integral, kernel_array, to_plain

if TYPE_CHECKING:
    from .wiring import Wiring


def _check_port_names(owner: str, ports: Mapping[str, int]) -> None:
    for name, width in ports.items():
        if not name.isidentifier() or keyword.iskeyword(name) or name.startswith("_"):
            raise BuildError(f"port name {name!r} is not a public identifier", owner)
        if not isinstance(width, int | np.integer) or width < 1:
            raise BuildError(f"port {name!r} must have a positive integer width, got {width!r}")


class Block:
    """Base class of every block type; subclass it, declare Params, ports and kernels.

    Class attributes give fixed structure (`inputs`, `outputs` as {port: width}, `state_size`,
    `feedthrough` as {output: (inputs it depends on directly)}, None meaning every output on
    every input); override the matching methods when the structure depends on parameters.
    `components` as {output: ((name, unit), ...)} names a vector output's components, for
    displays such as the rerun recording, which plots each on its own. `optional_outputs`
    names outputs the kernels compute only when something reads them: one that no block
    reads and the run does not log reaches the output kernel as an empty array, which it
    must leave alone (write it by a loop over its length), and holds no value of the run.
    `affine` declares the kernels affine (output and next state) in the state and every input
    (True), or in the state and the input ports it lists, the others held: System.linearize
    is then exact to rounding instead of a finite-difference Jacobian. False: not declared.
    `memo_params` names kernel arrays in which the kernels keep values they computed, to read
    them again in later runs instead of computing them (values of time only, say), each
    entry stored with what it was computed for and read only when that matches: every run of
    a system and of its with_values copies shares them (a simulator does not copy them), and
    binding again may hand a memo of another shape (it is replaced, not written into).
    """

    type_name: ClassVar[str] = ""
    inputs: ClassVar[dict[str, int]] = {}
    outputs: ClassVar[dict[str, int]] = {}
    state_size: ClassVar[int] = 0
    feedthrough: ClassVar[dict[str, tuple[str, ...]] | None] = None
    components: ClassVar[dict[str, tuple[tuple[str, str], ...]]] = {}
    optional_outputs: ClassVar[tuple[str, ...]] = ()
    memo_params: ClassVar[frozenset[str]] = frozenset()
    affine: ClassVar[bool | tuple[str, ...]] = False
    _found_params: ClassVar[dict[str, Param] | None] = None  # declared_params, per class

    output: ClassVar[Callable[..., None]]
    update: ClassVar[Callable[..., None] | None] = None

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        for name in cls.declared_params():
            if hasattr(Block, name) or name in ("rate", "parameters"):
                raise TypeError(f"{cls.__name__}: parameter name {name!r} is taken by Block")

    def __init__(self, rate: int = 1, **values: Any) -> None:
        self._set_up(rate, values, {})

    def _set_up(self, rate: Any, values: Mapping[str, Any], validated: Mapping[str, Any]) -> None:
        """Set the rate and the parameters, `values` validated, the others taken from
        `validated` (values of this type validated already) or their defaults; check them."""
        self.rate = _check_rate(rate)
        declared = self.declared_params()
        unknown = sorted(set(values) - set(declared))
        if unknown:
            valid = ", ".join([*declared, "rate"]) or "rate only"
            raise BuildError(f"unknown parameter {unknown[0]!r}; valid: {valid}", unknown[0])
        resolved: dict[str, Any] = {}
        for name, param in declared.items():
            if name in values:
                resolved[name] = param.validate(values[name])
            elif name in validated:
                resolved[name] = validated[name]
            elif param.required:
                raise BuildError(f"missing parameter {name!r} ({param.describe()})", name)
            else:
                resolved[name] = param.validate(param.default)
        self.parameters: Mapping[str, Any] = MappingProxyType(resolved)
        with refused_as_build_error("its parameters"):
            self.check()
        _check_port_names(self.type_name, self.input_widths())
        _check_port_names(self.type_name, self.output_widths())

    # --- declaration -------------------------------------------------------------------------

    @classmethod
    def declared_params(cls) -> dict[str, Param]:
        """Every Param declared on the class and its bases, in declaration order (found once
        per class: a Param is declared in a class body, where it takes its name)."""
        found = cls.__dict__.get("_found_params")
        if found is None:
            found = {}
            for klass in reversed(cls.__mro__):
                for name, attribute in vars(klass).items():
                    if isinstance(attribute, Param):
                        found[name] = attribute
            cls._found_params = found
        return dict(found)

    def check(self) -> None:
        """Cross-parameter validation; raise BuildError(message, parameter) on bad values."""

    def bind(self, wiring: Wiring) -> Block:
        """The block as it runs in one diagram, seen at build: check it against the rest (the
        trajectory driving an input, via wiring.source(port); raise BuildError, or warn) and
        return it, or a copy that knows its drivers when its kernels depend on them.
        Default: itself."""
        return self

    def input_widths(self) -> dict[str, int]:
        """Input ports and their widths."""
        return dict(self.inputs)

    def output_widths(self) -> dict[str, int]:
        """Output ports and their widths."""
        return dict(self.outputs)

    def n_states(self) -> int:
        """Length of the discrete state vector."""
        return int(self.state_size)

    def direct_feedthrough(self) -> dict[str, tuple[str, ...]]:
        """For each output, the inputs it reads at the same sample (algebraic dependence)."""
        if self.feedthrough is None:
            every = tuple(self.input_widths())
            return {name: every for name in self.output_widths()}
        return {name: tuple(self.feedthrough.get(name, ())) for name in self.output_widths()}

    def initial_state(self) -> np.ndarray:
        """State at t = 0 (zeros unless overridden)."""
        return np.zeros(self.n_states())

    def counter_states(self) -> tuple[int, ...]:
        """Entries of the state that count (a ring buffer's position), not values: the
        linearized model leaves them out (none unless overridden)."""
        return ()

    def kernel_params(self, dt: float) -> dict[str, np.ndarray]:
        """The arrays the kernels receive as `p`, for the block's sample time `dt`.

        Default: every numeric parameter as it is (an optional one left out as an empty
        array). Override to hand kernels derived arrays (a discretisation at `dt`, say); keep
        the keys and shapes fixed by structure so that new values never recompile.
        """
        declared = self.declared_params()
        return {
            name: kernel_array(() if value is None else value)
            for name, value in self.parameters.items()
            if declared[name].kind in NUMERIC_KINDS
        }

    def kernels(self) -> tuple[Callable[..., None], Callable[..., None] | None]:
        """The output and update kernels as numba dispatchers (update None when stateless)."""
        output = _static(type(self), "output")
        if output is None:
            raise BuildError("block type defines no output kernel", self.type_name)
        update = _static(type(self), "update")
        return _as_dispatcher(output), None if update is None else _as_dispatcher(update)

    # --- description -------------------------------------------------------------------------

    def spec_values(self) -> dict[str, Any]:
        """Parameter values as plain data for a spec file (defaults left out)."""
        plain: dict[str, Any] = {}
        for name, param in self.declared_params().items():
            value = self.parameters[name]
            if param.required or not _same(value, param.validate(param.default)):
                plain[name] = to_plain(value)
        if self.rate != 1:
            plain["rate"] = self.rate
        return plain

    def with_values(self, **changes: Any) -> Block:
        """A new block of the same type with some parameter values changed, checked as its
        constructor checks them; the values it keeps are not validated again (they are)."""
        values = dict(changes)
        rate = values.pop("rate", self.rate)
        if type(self).__init__ is not Block.__init__:  # a constructor of its own decides
            return type(self)(rate=rate, **{**self.parameters, **values})
        block = object.__new__(type(self))
        block._set_up(rate, values, self.parameters)
        return block

    def __repr__(self) -> str:
        shown = ", ".join(f"{k}={v!r}" for k, v in self.spec_values().items())
        return f"{type(self).__name__}({shown})"


def kernel(function: Callable[..., None]) -> staticmethod:
    """Decorator for a block's output/update kernel: njit with IEEE float semantics (x/0 = inf,
    caught by the NaN/Inf check with its sample, instead of an exception without one)."""
    return staticmethod(numba.njit(error_model="numpy")(function))


# What numerical code raises on a value outside its domain (a zero divisor, a singular matrix).
NUMERICAL_FAILURES = (ArithmeticError, ValueError, np.linalg.LinAlgError)


@contextmanager
def refused_as_build_error(what: str) -> Iterator[None]:
    """Numerical failures of a block's own code while it checks or prepares `what` become a
    BuildError naming the block (a value it does not bound), not a traceback."""
    try:
        yield
    except BuildError:
        raise
    except NUMERICAL_FAILURES as exc:
        raise BuildError(
            f"{what} cannot be prepared with these values ({type(exc).__name__}: {exc}); "
            "one of them is outside the range the block can use"
        ) from None


MAX_RATE = 2**31  # the loop tests `k % rate` on int64 sample counters: far inside them


def _check_rate(rate: Any) -> int:
    """The rate as an int from 1 to MAX_RATE, or a BuildError naming `rate`."""
    number = integral(rate)
    if number is None or not 1 <= number <= MAX_RATE:
        raise BuildError(
            f"rate must be a positive integer (a multiple of Ts) of at most 2^31, got {rate!r}",
            "rate",
        )
    return number


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.shape(a) == np.shape(b) and bool(np.all(np.asarray(a) == np.asarray(b)))
    return a is b or a == b


def _static(cls: type, name: str) -> Any:
    for klass in cls.__mro__:
        if name in vars(klass):
            attribute = vars(klass)[name]
            return attribute.__func__ if isinstance(attribute, staticmethod) else attribute
    return None


_JITTED: dict[Callable[..., Any], Any] = {}


def _as_dispatcher(function: Callable[..., Any]) -> Any:
    """A numba dispatcher for `function`, jitting plain Python functions once."""
    if isinstance(function, numba.core.registry.CPUDispatcher):
        return function
    if not inspect.isfunction(function):
        raise BuildError(f"kernel {function!r} is neither a function nor an njit dispatcher")
    if function not in _JITTED:
        _JITTED[function] = numba.njit(error_model="numpy")(function)
    return _JITTED[function]
