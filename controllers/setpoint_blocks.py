"""Setpoint blocks: the snap-limited move and the back-and-forth scan as one [p, v, a, j, s] port.

The output kernel evaluates the planner's phase table analytically at every sample
(controllers.setpoint.phase_state_in, in the row phase_row finds from the one found last).
Feedforward blocks read the same table through `phase_table(Ts)` to evaluate the reference at
times of their own (advance, RK4 stages).
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from typing import TypeVar, cast

import numpy as np

from blocks import Block, BuildError, Param, kernel, register
from controllers.setpoint import (
    PhaseTable,
    ScanSequence,
    SnapProfile,
    phase_row,
    phase_state_in,
    plan_scan_sequence,
    plan_snap_profile,
)

V = TypeVar("V")

# The default scenario's move (docs/model.md section 8).
DEFAULT_BOUNDS = {"distance": 0.03, "v_max": 0.125, "a_max": 5.0, "j_max": 500.0, "s_max": 1e5}


class PlannedSetpoint(Block):
    """Base of the setpoint blocks: bounds, start, rounding to samples, the `ref` port, kernel.

    Subclasses plan with `_plan(Ts)`, Ts the sample time to round to or None.
    """

    distance = Param(DEFAULT_BOUNDS["distance"], "distance of a move [m]")
    v_max = Param(DEFAULT_BOUNDS["v_max"], "velocity bound [m/s]")
    a_max = Param(DEFAULT_BOUNDS["a_max"], "acceleration bound [m/s^2]")
    j_max = Param(DEFAULT_BOUNDS["j_max"], "jerk bound [m/s^3]")
    s_max = Param(DEFAULT_BOUNDS["s_max"], "snap bound [m/s^4]")
    t0 = Param(0.01, "start of the (first) move [s]")
    round_to_samples = Param(
        False,
        "round every phase up to whole samples of the block (bounds lowered, distance exact)",
        kind="bool",
    )
    outputs = {"ref": 5}
    feedthrough = {"ref": ()}
    components = {
        "ref": (
            ("position", "m"),
            ("velocity", "m/s"),
            ("acceleration", "m/s^2"),
            ("jerk", "m/s^3"),
            ("snap", "m/s^4"),
        )
    }

    def _plan(self, Ts: float | None) -> SnapProfile | ScanSequence:
        raise NotImplementedError

    def _bounds(self) -> dict[str, float]:
        """The planner's bounds and start time as floats."""
        return {name: float(self.parameters[name]) for name in (*DEFAULT_BOUNDS, "t0")}

    def check(self) -> None:
        try:
            self._kept_plan(None)
        except ValueError as exc:  # the planner's messages start with the argument's name
            raise BuildError(str(exc), str(exc).split()[0]) from None

    def _planned(self, dt: float | None) -> SnapProfile | ScanSequence:
        """The plan at the block's sample time dt (used only when rounding to samples)."""
        if not self.round_to_samples:
            return self._kept_plan(None)
        if dt is None:
            raise ValueError("round_to_samples needs the sample time: pass Ts")
        return self._kept_plan(dt)

    def _kept_plan(self, Ts: float | None) -> SnapProfile | ScanSequence:
        """_plan(Ts), made once per block and sample time (a frozen plan of read-only arrays):
        a sweep's every run reads it."""
        return self._kept(("plan", Ts), lambda: self._plan(Ts))

    def _kept(self, key: Hashable, make: Callable[[], V]) -> V:
        """make(), made once per block for `key`: what a block derives from its values stays
        right, for a new value makes a new block."""
        kept = self.__dict__.setdefault("_derived", {})
        if key not in kept:
            kept[key] = make()
        return cast(V, kept[key])

    def plan(self, Ts: float | None = None) -> SnapProfile | ScanSequence:
        """The setpoint as planned in a diagram of base sample time Ts (needed when rounding)."""
        return self._planned(None if Ts is None else self.rate * Ts)

    def phase_table(self, Ts: float | None = None) -> PhaseTable:
        """The phase table the kernel evaluates, in a diagram of base sample time Ts."""
        return self.plan(Ts).phase_table

    def kernel_params(self, dt: float) -> dict[str, np.ndarray]:
        times, states, snaps = (
            np.array(a, dtype=np.float64) for a in self._planned(dt).phase_table
        )
        row = np.zeros(1, dtype=np.int64)  # the row the kernel found last (phase_row)
        return {"times": times, "states": states, "snaps": snaps, "row": row}

    @kernel
    def output(t, p, x, u, y):
        p.row[0] = row = phase_row(t, p.times, p.row[0])
        y.ref[0], y.ref[1], y.ref[2], y.ref[3], y.ref[4] = phase_state_in(
            t, p.times, p.states, p.snaps, row
        )


@register
class Setpoint(PlannedSetpoint):
    """One snap-limited point-to-point move (controllers.setpoint.plan_snap_profile)."""

    type_name = "setpoint"

    def _plan(self, Ts: float | None) -> SnapProfile:
        return plan_snap_profile(**self._bounds(), Ts=Ts)

    def scan_interval(self, Ts: float | None = None) -> tuple[float, float]:
        """(start, end) of the constant-velocity phase [s], in a diagram of sample time Ts."""
        return self._kept(("scan_interval", Ts), lambda: self.plan(Ts).scan_interval)


@register
class ScanSequenceSetpoint(PlannedSetpoint):
    """n_moves alternating moves of +distance and -distance, each after a dwell at rest."""

    type_name = "scan_sequence"
    n_moves = Param(
        2,
        "number of moves (forward, back, forward, ...)",
        kind="integer",
        maximum=10**6,
        structural=True,
    )
    dwell = Param(0.05, "rest between the end of a move and the start of the next [s]")

    def _plan(self, Ts: float | None) -> ScanSequence:
        return plan_scan_sequence(
            **self._bounds(), n_moves=self.n_moves, dwell=float(self.dwell), Ts=Ts
        )

    def scan_intervals(self, Ts: float | None = None) -> list[tuple[float, float]]:
        """(start, end) of every move's constant-velocity phase [s], at sample time Ts."""
        return self.plan(Ts).scan_intervals
