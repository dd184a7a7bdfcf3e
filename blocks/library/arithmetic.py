"""Memoryless arithmetic: matrix gain, signed sum, elementwise product, saturation."""

from __future__ import annotations

import numpy as np

from ..block import Block, kernel
from ..errors import BuildError
from ..params import Param
from ..registry import register
from ._linalg import matvec


@register
class Gain(Block):
    """y = K u: a scalar gain (on `width` channels) or a matrix gain (out x in)."""

    type_name = "gain"
    gain = Param(1.0, "scalar or matrix", shape=None)
    width = Param(1, "channels of a scalar gain", kind="integer", minimum=1)

    def check(self) -> None:
        if self.gain.ndim > 2:
            raise BuildError(f"must be a scalar or a matrix, got shape {self.gain.shape}", "gain")

    def _matrix(self) -> np.ndarray:
        if self.gain.ndim == 0:
            return float(self.gain) * np.eye(self.width)
        return np.atleast_2d(self.gain).astype(np.float64)

    def input_widths(self) -> dict[str, int]:
        return {"u": self._matrix().shape[1]}

    def output_widths(self) -> dict[str, int]:
        return {"y": self._matrix().shape[0]}

    def kernel_params(self, dt: float) -> dict[str, np.ndarray]:
        return {"K": np.ascontiguousarray(self._matrix())}

    @kernel
    def output(t, p, x, u, y):
        matvec(p.K, u.u, y.y)


def _parse_signs(signs: str) -> np.ndarray:
    if not signs or any(c not in "+-" for c in signs):
        raise BuildError(f"must be a string of '+' and '-', one per input, got {signs!r}", "signs")
    return np.array([1.0 if c == "+" else -1.0 for c in signs])


@register
class Sum(Block):
    """y = sum of the inputs u1, u2, ... with the signs given as a string like '+-'."""

    type_name = "sum"
    signs = Param("++", "one '+' or '-' per input, e.g. '+-' for u1 - u2", kind="text")
    width = Param(1, "width of every input and of the output", kind="integer", minimum=1)

    def check(self) -> None:
        _parse_signs(self.signs)

    def input_widths(self) -> dict[str, int]:
        return {f"u{i + 1}": self.width for i in range(len(self.signs))}

    def output_widths(self) -> dict[str, int]:
        return {"y": self.width}

    def kernel_params(self, dt: float) -> dict[str, np.ndarray]:
        return {"signs": _parse_signs(self.signs)}

    @kernel
    def output(t, p, x, u, y):
        for i in range(y.y.shape[0]):
            acc = 0.0
            for j in range(len(u)):
                acc += p.signs[j] * u[j][i]
            y.y[i] = acc


@register
class Product(Block):
    """y = elementwise product of u1, u2, ..., each multiplied ('*') or divided ('/')."""

    type_name = "product"
    ops = Param("**", "one '*' or '/' per input, e.g. '*/' for u1 / u2", kind="text")
    width = Param(1, "width of every input and of the output", kind="integer", minimum=1)

    def check(self) -> None:
        if not self.ops or any(c not in "*/" for c in self.ops):
            raise BuildError(f"must be a string of '*' and '/', got {self.ops!r}", "ops")

    def input_widths(self) -> dict[str, int]:
        return {f"u{i + 1}": self.width for i in range(len(self.ops))}

    def output_widths(self) -> dict[str, int]:
        return {"y": self.width}

    def kernel_params(self, dt: float) -> dict[str, np.ndarray]:
        return {"divide": np.array([c == "/" for c in self.ops], dtype=np.float64)}

    @kernel
    def output(t, p, x, u, y):
        for i in range(y.y.shape[0]):
            acc = 1.0
            for j in range(len(u)):
                if p.divide[j] == 1.0:
                    acc /= u[j][i]
                else:
                    acc *= u[j][i]
            y.y[i] = acc


@register
class Saturation(Block):
    """y = u clipped to [lower, upper] (scalars or vectors of the width)."""

    type_name = "saturation"
    lower = Param(-1.0, "lower limit", shape=None)
    upper = Param(1.0, "upper limit", shape=None)
    width = Param(1, "width of input and output", kind="integer", minimum=1)

    def check(self) -> None:
        for name in ("lower", "upper"):
            if self.parameters[name].size not in (1, self.width) or self.parameters[name].ndim > 1:
                raise BuildError(f"must be a scalar or a vector of width {self.width}", name)
        lower, upper = self._limits()
        if np.any(lower > upper):
            raise BuildError("must not exceed upper", "lower")

    def _limits(self) -> tuple[np.ndarray, np.ndarray]:
        return tuple(
            np.broadcast_to(self.parameters[n].ravel(), (self.width,)).astype(np.float64)
            for n in ("lower", "upper")
        )  # type: ignore[return-value]

    def input_widths(self) -> dict[str, int]:
        return {"u": self.width}

    def output_widths(self) -> dict[str, int]:
        return {"y": self.width}

    def kernel_params(self, dt: float) -> dict[str, np.ndarray]:
        lower, upper = self._limits()
        return {"lower": lower, "upper": upper}

    @kernel
    def output(t, p, x, u, y):
        for i in range(y.y.shape[0]):
            y.y[i] = min(max(u.u[i], p.lower[i]), p.upper[i])
