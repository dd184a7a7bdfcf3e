"""Memoryless arithmetic: matrix gain, signed sum, elementwise product, saturation."""

from __future__ import annotations

import numpy as np

from ..block import Block, kernel
from ..errors import BuildError
from ..params import Param
from ..registry import register
from ._base import Combiner, Elementwise


@register
class Gain(Block):
    """y = K u: a scalar gain (on `width` channels) or a matrix gain (out x in)."""

    affine = True

    type_name = "gain"
    gain = Param(1.0, "scalar or matrix", shape=None)
    width = Param(1, "channels of a scalar gain", kind="integer", minimum=1, maximum=4096)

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
        K = p.K
        for i in range(K.shape[0]):
            acc = 0.0
            for j in range(K.shape[1]):
                acc += K[i, j] * u.u[j]
            y.y[i] = acc


@register
class Sum(Combiner):
    """y = sum of the inputs u1, u2, ... with the signs given as a string like '+-'."""

    affine = True

    type_name = "sum"
    signs = Param("++", "one '+' or '-' per input, e.g. '+-' for u1 - u2", kind="text")
    operators, codes, array = "signs", {"+": 1.0, "-": -1.0}, "signs"

    @kernel
    def output(t, p, x, u, y):
        for i in range(y.y.shape[0]):
            acc = 0.0
            for j in range(len(u)):
                acc += p.signs[j] * u[j][i]
            y.y[i] = acc


@register
class Product(Combiner):
    """y = elementwise product of u1, u2, ..., each multiplied ('*') or divided ('/')."""

    type_name = "product"
    ops = Param("**", "one '*' or '/' per input, e.g. '*/' for u1 / u2", kind="text")
    operators, codes, array = "ops", {"*": 0.0, "/": 1.0}, "divide"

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
class Saturation(Elementwise):
    """y = u clipped to [lower, upper] (scalars or vectors of the width)."""

    type_name = "saturation"
    lower = Param(-1.0, "lower limit", shape=None)
    upper = Param(1.0, "upper limit", shape=None)

    def check(self) -> None:
        if np.any(self.per_channel("lower") > self.per_channel("upper")):
            raise BuildError("must not exceed upper", "lower")

    def kernel_params(self, dt: float) -> dict[str, np.ndarray]:
        return {"lower": self.per_channel("lower"), "upper": self.per_channel("upper")}

    @kernel
    def output(t, p, x, u, y):
        for i in range(y.y.shape[0]):
            y.y[i] = min(max(u.u[i], p.lower[i]), p.upper[i])
