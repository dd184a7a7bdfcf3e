"""What a feedforward block learns when its diagram is built: the blocks that drive its inputs.

A feedforward block evaluates the reference and the POI at times between its samples (t_k plus
the advance, and the RK4 stages of the LTV inverses), so the sampled values on its ports are not
enough: it needs the signals analytically. At build (Block.bind) it looks up the blocks
wired into `ref` and `poi` and keeps their description in a Drivers: the setpoint's phase table,
the POI block (its njit evaluator and trajectory), and the span of the run for the checks.

Binding again for a new value of the block's own parameters (a sweep's runs) finds the same
drivers: their phase table and the compliance along the POI over a check grid (a CheckGrid)
are kept for the last few blocks driving them, keyed by those blocks (immutable: a changed
value makes a new block) and by everything else they are computed from.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from functools import cached_property
from typing import Generic, TypeVar

import numpy as np
from numpy.typing import ArrayLike

from blocks import Block, BuildError, Wiring
from blocks.memory import FLOAT_BYTES, require
from controllers.feasibility import ComplianceAlong
from controllers.ltv import MEMO_FIELDS
from controllers.poi import FloatArray, compliance_in_time
from controllers.poi_blocks import PoiSource
from controllers.setpoint import PhaseTable
from controllers.setpoint_blocks import PlannedSetpoint
from plants.compliance import StaticCompliance

# Fewest points of a build-time check grid: resolves the POI however coarse the sampling.
CHECK_POINTS = 2001
CHECK_ARRAYS = 8  # arrays over the grid that a check holds at once (times, C, C', D, ...)
KEPT = 8  # phase tables and check grids kept: a sweep binds one again per run, compare a few
KEPT_POINTS = 2**18  # a longer check grid is not kept (4 arrays of it: 8 MiB)
MEMO_BYTES = 2**22  # a feedforward's memo holds the run's first samples up to this size
KEPT_MEMOS = 4  # memos kept: 16 MiB at most

B = TypeVar("B", bound=Block)
V = TypeVar("V")


class _Recent(Generic[V]):
    """The values last computed for the KEPT most recent keys. A key names the objects a value
    is computed from by id(): the value must hold them, so that no other object takes their id
    while it is kept."""

    def __init__(self, kept: int = KEPT) -> None:
        self._kept = kept
        self._values: OrderedDict[Hashable, V] = OrderedDict()
        self._lock = threading.Lock()  # runs of a sweep may bind in threads of one process

    def get(self, key: Hashable, compute: Callable[[], V]) -> V:
        """The value kept for `key`, or compute() kept for it."""
        with self._lock:
            if key in self._values:
                self._values.move_to_end(key)
                return self._values[key]
            value = self._values[key] = compute()
            if len(self._values) > self._kept:
                self._values.popitem(last=False)
            return value


@dataclass(frozen=True, eq=False)
class CheckGrid:
    """A grid of times over a run with one model's compliance along one POI over it: what the
    build-time checks of a feedforward block read, each part found when first asked and kept
    with the grid for the binds that share it (Drivers.checks)."""

    poi: PoiSource
    model: StaticCompliance
    times: FloatArray  # read-only

    @cached_property
    def compliance(self) -> ComplianceAlong:
        """C(r_p(t)) along the POI's trajectory, with the least values the checks compare."""
        return ComplianceAlong(self.model, self.poi.trajectory, self.times)

    @cached_property
    def rates(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """C, C', C'' at the grid's times (read-only)."""
        rates = self.rates_at(self.times)
        for array in rates:
            array.setflags(write=False)
        return rates

    def rates_at(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """C, C', C'' at the times t, by the chain rule along the POI's r_p, r_p', r_p''."""
        return compliance_in_time(self.model, *self.poi.states(t))


_PHASE_TABLES: _Recent[tuple[PlannedSetpoint, PhaseTable]] = _Recent()
_CHECK_GRIDS: _Recent[CheckGrid] = _Recent()
_MEMOS: _Recent[tuple[PoiSource, PhaseTable, FloatArray]] = _Recent(KEPT_MEMOS)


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
        n = _grid_points(until, dt)
        require(
            n * CHECK_ARRAYS * FLOAT_BYTES,
            "sim.t_end",
            f"checking the feedforward at every sample of [0, {until:g}] s ({n:.3g} samples at "
            f"{dt:g} s)",
            rooted=True,
        )
        return np.linspace(0.0, until, n)

    def checks(self, model: StaticCompliance, until: float, dt: float) -> CheckGrid:
        """The check grid `times(until, dt)` with the compliance of `model` along the POI: the
        one kept for this POI block, a model equal to the bit and this grid when there is one
        (its memory was checked when it was made)."""
        poi, n = self.require_poi(), _grid_points(until, dt)

        def made() -> CheckGrid:
            times = self.times(until, dt)
            times.setflags(write=False)
            return CheckGrid(poi, model, times)

        if n > KEPT_POINTS:
            return made()
        return _CHECK_GRIDS.get((id(poi), model.key, until, n), made)

    def memo(self, model: StaticCompliance, advance: float, dt: float, stages: int) -> FloatArray:
        """The memo of the reference and the compliance of `model` along the POI at `stages`
        stage times of each sample of dt (controllers.ltv.recalled), advanced by `advance`:
        the one kept for these drivers, shared by the blocks bound to them. Its entries are
        NaN until a kernel writes them; its rows are the run's first samples, as many as
        MEMO_BYTES holds (none without a POI: the block does not use one)."""
        rows = 0
        if self.poi is not None:  # (span() needs it when the run has no t_end)
            entry = stages * MEMO_FIELDS * FLOAT_BYTES
            rows = min(math.ceil(self.span() / dt) + 1, MEMO_BYTES // entry)
        if rows == 0:
            return np.full((0, stages, MEMO_FIELDS), np.nan)
        poi, table = self.poi, self.phase_table

        def made() -> tuple[PoiSource, PhaseTable, FloatArray]:
            return poi, table, np.full((rows, stages, MEMO_FIELDS), np.nan)

        return _MEMOS.get((id(poi), id(table), model.key, advance, dt, stages, rows), made)[2]


def _grid_points(until: float, dt: float) -> int:
    """Points of the check grid on [0, until] at the block's sample time dt."""
    return max(CHECK_POINTS, math.ceil(until / dt) + 1)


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
    return Drivers(_phase_table(reference, wiring.Ts), poi, wiring.Ts, wiring.t_end)


def _phase_table(reference: PlannedSetpoint, Ts: float) -> PhaseTable:
    """reference.phase_table(Ts) (read-only arrays), kept for the block."""
    kept = _PHASE_TABLES.get((id(reference), Ts), lambda: (reference, reference.phase_table(Ts)))
    return kept[1]
