"""What a feedforward block learns when its diagram is built: the blocks that drive its inputs.

A feedforward block evaluates the reference and the POI at times between its samples (t_k plus
the advance, and the RK4 stages of the LTV inverses), so the sampled values on its ports are not
enough: it needs the signals analytically. At build (Block.bind) it looks up the blocks
wired into `ref` and `poi` and keeps their description in a Drivers: the setpoint's phase table,
the POI block (its njit evaluator and trajectory), and the span of the run for the checks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from blocks import Block, BuildError, Wiring
from blocks.memory import FLOAT_BYTES, require
from controllers.poi import FloatArray
from controllers.poi_blocks import PoiSource
from controllers.setpoint import PhaseTable
from controllers.setpoint_blocks import PlannedSetpoint

# Fewest points of a build-time check grid: resolves the POI however coarse the sampling.
CHECK_POINTS = 2001
CHECK_ARRAYS = 8  # arrays over the grid that a check holds at once (times, C, C', D, ...)

B = TypeVar("B", bound=Block)


@dataclass(frozen=True)
class Drivers:
    """The analytic reference and POI behind a feedforward block's ports, and the run."""

    phase_table: PhaseTable
    poi: PoiSource | None
    Ts: float
    t_end: float | None

    def require_poi(self) -> PoiSource:
        """The POI block (blocks that use the POI are bound with one)."""
        if self.poi is None:
            raise BuildError("this block needs the POI block driving its poi input", "poi")
        return self.poi

    def span(self) -> float:
        """The span [0, T] the checks cover: the run's t_end, or the POI's own default span."""
        return self.t_end if self.t_end is not None else self.require_poi().default_span()

    def times(self, until: float, dt: float) -> FloatArray:
        """A check grid on [0, until], no coarser than the block's sample time dt."""
        n = max(CHECK_POINTS, math.ceil(until / dt) + 1)
        require(
            n * CHECK_ARRAYS * FLOAT_BYTES,
            "sim.t_end",
            f"checking the feedforward at every sample of [0, {until:g}] s ({n:.3g} samples at "
            f"{dt:g} s)",
            rooted=True,
        )
        return np.linspace(0.0, until, n)


def _driver(wiring: Wiring, port: str, kind: type[B], expected: str) -> B:
    """The block driving input `port`, or a BuildError unless it is of the expected kind."""
    block, output = wiring.source(port)
    if not isinstance(block, kind):
        path = wiring.flat.sources[(wiring.path, port)][0]
        raise BuildError(
            f"input {port} must be driven by {expected}, got {path}.{output} "
            f"({block.type_name or type(block).__name__}): feedforward evaluates its {port} "
            "analytically between samples, so it takes the block itself, not a signal",
            port,
        )
    return block


def bind_drivers(wiring: Wiring, uses_poi: bool) -> Drivers:
    """The Drivers of a feedforward block from its wiring (the POI only when it uses one)."""
    reference = _driver(
        wiring, "ref", PlannedSetpoint, "a setpoint block (setpoint, scan_sequence)"
    )
    poi = (
        _driver(wiring, "poi", PoiSource, "a POI block (poi_cosine, poi_function)")
        if uses_poi
        else None
    )
    return Drivers(reference.phase_table(wiring.Ts), poi, wiring.Ts, wiring.t_end)
