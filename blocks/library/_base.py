"""Shared shapes of library blocks: one input u and one output y of a common width."""

from __future__ import annotations

import numpy as np

from ..block import Block
from ..errors import BuildError
from ..params import Param


class Elementwise(Block):
    """A block with input u and output y of `width`; per-channel parameters broadcast."""

    width = Param(1, "width of input and output", kind="integer", minimum=1, maximum=10**6)

    def input_widths(self) -> dict[str, int]:
        return {"u": self.width}

    def output_widths(self) -> dict[str, int]:
        return {"y": self.width}

    def per_channel(self, name: str) -> np.ndarray:
        """Parameter `name` (a scalar or a vector of the width) as a float vector of the width."""
        value = self.parameters[name]
        if value.ndim > 1 or value.size not in (1, self.width):
            raise BuildError(f"must be a scalar or a vector of width {self.width}", name)
        return np.broadcast_to(value.ravel(), (self.width,)).astype(np.float64)


class Combiner(Block):
    """Inputs u1..un of `width`, one per symbol of an operator string, and one output y.

    Subclasses set `operators` (the parameter holding the string), `codes` (symbol -> float
    handed to the kernel) and `array` (the kernel array's name).
    """

    operators = ""
    codes: dict[str, float] = {}
    array = ""
    width = Param(
        1, "width of every input and of the output", kind="integer", minimum=1, maximum=10**6
    )

    def coded(self) -> np.ndarray:
        """The operator string as kernel codes; a BuildError names the parameter if it is bad."""
        text = self.parameters[self.operators]
        if not text or any(c not in self.codes for c in text):
            symbols = " and ".join(f"'{c}'" for c in self.codes)
            raise BuildError(
                f"must be a string of {symbols}, one per input, got {text!r}", self.operators
            )
        return np.array([self.codes[c] for c in text])

    def check(self) -> None:
        self.coded()

    def input_widths(self) -> dict[str, int]:
        return {f"u{i + 1}": self.width for i in range(len(self.parameters[self.operators]))}

    def output_widths(self) -> dict[str, int]:
        return {"y": self.width}

    def kernel_params(self, dt: float) -> dict[str, np.ndarray]:
        return {self.array: self.coded()}
