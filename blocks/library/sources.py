"""Sources: constant, step, ramp, sine, table/array, and a user's njit function of time."""

from __future__ import annotations

from collections.abc import Callable
from functools import cache

import numba
import numpy as np

from ..block import Block, kernel
from ..errors import BuildError
from ..kernels import assign
from ..params import Param
from ..registry import register


class _VectorSource(Block):
    """A source whose output width is the length of its (scalar or vector) parameters."""

    feedthrough = {"y": ()}
    shaped: tuple[str, ...] = ()

    def check(self) -> None:
        sizes = {name: self.parameters[name].size for name in self.shaped}
        for name in self.shaped:
            if self.parameters[name].ndim > 1:  # an empty one is refused by its Param
                raise BuildError("must be a scalar or a vector", name)
        widths = {s for s in sizes.values() if s != 1}
        if len(widths) > 1:
            raise BuildError(f"vector parameters must have one length, got {sizes}", self.shaped[0])

    def output_widths(self) -> dict[str, int]:
        return {"y": max(self.parameters[name].size for name in self.shaped)}

    def kernel_params(self, dt: float) -> dict[str, np.ndarray]:
        """Every numeric parameter as it is, the shaped ones broadcast to the output width."""
        width = self.output_widths()["y"]
        return super().kernel_params(dt) | {
            name: np.broadcast_to(self.parameters[name].ravel(), (width,)).astype(np.float64)
            for name in self.shaped
        }


@register
class Constant(_VectorSource):
    """y = value."""

    type_name = "constant"
    value = Param(1.0, "the constant output (scalar or vector)", shape=None)
    shaped = ("value",)

    @kernel
    def output(t, p, x, u, y):
        assign(y.y, p.value)


@register
class Step(_VectorSource):
    """y = initial before step_time, final from step_time on."""

    type_name = "step"
    step_time = Param(0.0, "time of the step [s]")
    initial = Param(0.0, "value before the step", shape=None)
    final = Param(1.0, "value from the step on", shape=None)
    shaped = ("initial", "final")

    @kernel
    def output(t, p, x, u, y):
        if t >= p.step_time[0]:
            assign(y.y, p.final)
        else:
            assign(y.y, p.initial)


@register
class Ramp(_VectorSource):
    """y = initial + slope * max(t - start_time, 0)."""

    type_name = "ramp"
    slope = Param(1.0, "rate of change [1/s]", shape=None)
    start_time = Param(0.0, "time the ramp starts [s]")
    initial = Param(0.0, "value before the start", shape=None)
    shaped = ("slope", "initial")

    @kernel
    def output(t, p, x, u, y):
        elapsed = max(t - p.start_time[0], 0.0)
        for i in range(y.y.shape[0]):
            y.y[i] = p.initial[i] + p.slope[i] * elapsed


@register
class Sine(_VectorSource):
    """y = bias + amplitude * sin(2 pi frequency_hz t + phase)."""

    type_name = "sine"
    amplitude = Param(1.0, "amplitude", shape=None)
    frequency_hz = Param(1.0, "frequency [Hz]", shape=None)
    phase = Param(0.0, "phase [rad]", shape=None)
    bias = Param(0.0, "offset", shape=None)
    shaped = ("amplitude", "frequency_hz", "phase", "bias")

    @kernel
    def output(t, p, x, u, y):
        for i in range(y.y.shape[0]):
            y.y[i] = p.bias[i] + p.amplitude[i] * np.sin(
                2.0 * np.pi * p.frequency_hz[i] * t + p.phase[i]
            )


@register
class Table(Block):
    """Rows of `values` over time: at given `times` (held or linearly interpolated, held after
    the last), or one row per sample of the block when `times` is empty (an array source)."""

    type_name = "table"
    values = Param(doc="one row per time point (a vector is one column)", shape=None)
    times = Param((), "increasing times of the rows [s]; empty: one row per sample", shape=None)
    interpolation = Param("linear", "between rows", kind="choice", choices=("linear", "hold"))
    feedthrough = {"y": ()}

    def check(self) -> None:
        values, times = self.values, self.times
        if values.ndim not in (1, 2):  # an empty one is refused by its Param
            raise BuildError(f"must be a vector or matrix, got shape {values.shape}", "values")
        if times.ndim != 1 or times.size not in (0, values.shape[0]):
            raise BuildError(
                f"must be empty or have one entry per row of values "
                f"({values.shape[0]}), got shape {times.shape}",
                "times",
            )
        if times.size and np.any(np.diff(times) <= 0):
            raise BuildError("must be strictly increasing", "times")

    def output_widths(self) -> dict[str, int]:
        return {"y": 1 if self.values.ndim == 1 else self.values.shape[1]}

    def kernel_params(self, dt: float) -> dict[str, np.ndarray]:
        rows = self.values.reshape(self.values.shape[0], -1).astype(np.float64)
        mode = 2.0 if self.times.size == 0 else (1.0 if self.interpolation == "linear" else 0.0)
        return {
            "rows": rows,
            "times": self.times.astype(np.float64),
            "mode": np.array([mode]),
            "dt": np.array([dt]),
        }

    @kernel
    def output(t, p, x, u, y):
        rows, times, n = p.rows, p.times, p.rows.shape[0]
        if p.mode[0] == 2.0:
            assign(y.y, rows[min(int(np.rint(t / p.dt[0])), n - 1)])
            return
        j = np.searchsorted(times, t, side="right") - 1
        if j < 0:
            assign(y.y, rows[0])
        elif j >= n - 1:
            assign(y.y, rows[n - 1])
        elif p.mode[0] == 1.0:
            w = (t - times[j]) / (times[j + 1] - times[j])
            for i in range(y.y.shape[0]):
                y.y[i] = (1.0 - w) * rows[j, i] + w * rows[j + 1, i]
        else:
            assign(y.y, rows[j])


@cache
def _function_kernel(function: Callable[[float], object]) -> Callable[..., None]:
    """An output kernel calling the user's njit function of time (one per function)."""

    @numba.njit(error_model="numpy")
    def output(t, p, x, u, y):
        assign(y.y, function(t))

    return output


@register
class Function(Block):
    """y = function(t), a user's njit function returning a float or a vector of `width`."""

    type_name = "function"
    function = Param(doc="njit function of time (or 'module:function')", kind="function")
    width = Param(
        1, "length of the returned vector (1 for a float)", kind="integer", minimum=1, maximum=10**6
    )
    feedthrough = {"y": ()}

    def output_widths(self) -> dict[str, int]:
        return {"y": self.width}

    def kernel_params(self, dt: float) -> dict[str, np.ndarray]:
        return {}

    def kernels(self) -> tuple[Callable[..., None], None]:
        return _function_kernel(self.function), None
