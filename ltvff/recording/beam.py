"""The beam drawn deforming over time in a recording, with its POI and sensors as points.

Views are 3D with y up (rerun's 2D views draw y downwards): r along x, the exaggerated
deflection along y. The rigid-body motion is removed from the beam and shown at true scale in
a view of its own, as a marker on its track. Frames are drawn at a display rate (default a
frame every 0.1 ms of simulated time: every sample for Ts >= 0.1 ms), decimated from the
chunks on the run's sample grid, in columns: one send per entity and chunk.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from blocks import LtvffError

from .layout import PALETTE, log_static, send, time_column

BEAM, RIGID = "beam", "rigid"
_LINE = rr.components.Radius.ui_points(2.0)
_MARKER = rr.components.Radius.ui_points(6.0)
_ON_RATE = 1.0 + 1e-9  # a frame interval this close to 1 / rate_hz is on it (rounding of Ts)


@dataclass(frozen=True)
class BeamPoints:
    """Points on the beam: `signal` their displacement (rigid motion included, like the plant's
    y and y_sensors), `positions` where they sit: a signal of r [m] (the POI) or fixed r [m]."""

    signal: str
    positions: str | Sequence[float]
    label: str = ""


@dataclass(frozen=True)
class BeamView:
    """What to draw: `shape` the deflection (rigid motion excluded) at `positions` r [m],
    multiplied by `exaggeration`; `rigid` the rigid-body position; frames at `rate_hz` or
    faster: every stride-th sample with stride Ts <= 1 / rate_hz, every sample at coarser Ts."""

    shape: str
    positions: Sequence[float]
    exaggeration: float
    rigid: str | None = None
    points: Sequence[BeamPoints] = ()
    rate_hz: float = 1e4

    def drawing(self, widths: Mapping[str, int], Ts: float) -> BeamDrawing:
        """Check the view against the run's logged signals (name -> width) and sample time."""
        positions = np.asarray(self.positions, dtype=np.float64)
        if _width(widths, self.shape, "beam.shape") != positions.size or positions.ndim != 1:
            raise LtvffError(
                f"needs one position per component of {self.shape!r} "
                f"({widths[self.shape]}); got {positions.size}",
                "beam.positions",
            )
        if positions.size < 2 or not np.all(np.isfinite(positions)):
            raise LtvffError("must be two or more finite positions [m]", "beam.positions")
        if not (math.isfinite(self.exaggeration) and self.exaggeration > 0):
            raise LtvffError(
                f"must be a positive factor, got {self.exaggeration!r}", "beam.exaggeration"
            )
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise LtvffError(f"must be a positive rate [Hz], got {self.rate_hz!r}", "beam.rate_hz")
        if self.rigid is not None and _width(widths, self.rigid, "beam.rigid") != 1:
            raise LtvffError(
                f"must be a width-1 signal, {self.rigid!r} has {widths[self.rigid]}", "beam.rigid"
            )
        for i, group in enumerate(self.points):
            _check_points(group, widths, f"beam.points[{i}]")
        stride = max(1, math.floor(_ON_RATE / (self.rate_hz * Ts)))
        return BeamDrawing(self, positions, stride, Ts, [widths[g.signal] for g in self.points])


def _width(widths: Mapping[str, int], signal: str, key: str) -> int:
    """Width of a logged signal; the error names `key` when it is not logged."""
    if signal not in widths:
        raise LtvffError(f"{signal!r} is not logged; logged: {', '.join(widths)}", key)
    return widths[signal]


def _check_points(group: BeamPoints, widths: Mapping[str, int], key: str) -> None:
    count = _width(widths, group.signal, f"{key}.signal")
    if isinstance(group.positions, str):
        ok = _width(widths, group.positions, f"{key}.positions") in (1, count)
    else:
        fixed = np.asarray(group.positions, dtype=np.float64)
        ok = fixed.shape == (count,) and bool(np.all(np.isfinite(fixed)))
    if not ok:
        raise LtvffError(
            f"must give one finite r per point of {group.signal!r} ({count}), or one moving r",
            f"{key}.positions",
        )


def _columns(values: np.ndarray) -> np.ndarray:
    """A signal as (samples, width), width-1 signals included."""
    return values.reshape(values.shape[0], -1)


class BeamDrawing:
    """The beam of one recording: static parts once, then frames from each chunk."""

    def __init__(
        self,
        view: BeamView,
        positions: np.ndarray,
        stride: int,
        Ts: float,
        counts: Sequence[int],
    ) -> None:
        self.view = view
        self.positions = positions
        self.stride = stride
        self.Ts = Ts
        self.counts = counts  # points in each group
        self.track = (math.inf, -math.inf)  # the rigid body's range so far

    def point_path(self, i: int) -> str:
        """Entity path of points group i."""
        group = self.view.points[i]
        return f"{BEAM}/points/{rr.escape_entity_path_part(group.label or group.signal)}"

    def views(self) -> list[rrb.View]:
        """The beam's view (eye square-on, y up) and, with a rigid signal, the rigid body's."""
        low, high = float(self.positions.min()), float(self.positions.max())
        middle, span = (low + high) / 2, high - low
        removed = ", rigid motion removed" if self.view.rigid else ""
        beam = rrb.Spatial3DView(
            origin=BEAM,
            name=f"beam: r [m] across, deflection [m] x {self.view.exaggeration:g} up{removed}",
            eye_controls=rrb.EyeControls3D(
                position=[middle, 0.0, 1.5 * span], look_target=[middle, 0.0, 0.0], eye_up=[0, 1, 0]
            ),
        )
        if self.view.rigid is None:
            return [beam]
        return [
            beam,
            rrb.Spatial3DView(
                origin=RIGID, name=f"rigid-body position {self.view.rigid} [m] (true scale)"
            ),
        ]

    def setup(self, stream: rr.RecordingStream) -> None:
        """Log what does not change: axes, the beam at rest, colours, sizes and labels."""
        ends = [[self.positions.min(), 0.0, 0.0], [self.positions.max(), 0.0, 0.0]]
        log_static(stream, BEAM, rr.ViewCoordinates.RIGHT_HAND_Y_UP)
        log_static(stream, f"{BEAM}/rest", rr.LineStrips3D([ends], colors=PALETTE[7], radii=_LINE))
        log_static(
            stream, f"{BEAM}/shape", rr.LineStrips3D.from_fields(colors=PALETTE[0], radii=_LINE)
        )
        for i, (group, count) in enumerate(zip(self.view.points, self.counts, strict=True)):
            label = group.label or group.signal
            labels = [label] if count == 1 else [f"{label}[{j}]" for j in range(count)]
            style = rr.Points3D.from_fields(
                colors=PALETTE[(i + 1) % len(PALETTE)], radii=_MARKER, labels=labels
            )
            log_static(stream, self.point_path(i), style)
        if self.view.rigid is not None:
            log_static(stream, RIGID, rr.ViewCoordinates.RIGHT_HAND_Y_UP)
            style = rr.Points3D.from_fields(
                colors=PALETTE[3], radii=_MARKER, labels=[self.view.rigid]
            )
            log_static(stream, f"{RIGID}/body", style)

    def chunk(
        self, stream: rr.RecordingStream, t: np.ndarray, signals: Mapping[str, np.ndarray]
    ) -> None:
        """Draw the frames of this chunk that fall on the display grid (every stride-th sample)."""
        keep = np.rint(t / self.Ts).astype(np.int64) % self.stride == 0
        frames = int(np.count_nonzero(keep))
        if frames == 0:
            return
        times = [time_column(t[keep])]
        factor = self.view.exaggeration
        shape = _columns(signals[self.view.shape])[keep]
        strips = np.stack(np.broadcast_arrays(self.positions, factor * shape, 0.0), axis=-1)
        send(stream, f"{BEAM}/shape", times, rr.LineStrips3D.columns(strips=strips))
        rigid = None if self.view.rigid is None else signals[self.view.rigid][keep]
        for i, group in enumerate(self.view.points):
            deflection = _columns(signals[group.signal])[keep]
            if rigid is not None:
                deflection = deflection - rigid[:, None]
            r = (
                _columns(signals[group.positions])[keep]
                if isinstance(group.positions, str)
                else group.positions
            )
            points = np.stack(np.broadcast_arrays(r, factor * deflection, 0.0), axis=-1)
            columns = rr.Points3D.columns(positions=points.reshape(-1, 3)).partition(
                np.full(frames, deflection.shape[1])
            )
            send(stream, self.point_path(i), times, columns)
        if rigid is not None:
            self._rigid(stream, times, rigid)

    def _rigid(
        self, stream: rr.RecordingStream, times: list[rr.TimeColumn], rigid: np.ndarray
    ) -> None:
        """The rigid body's marker over time, and its track so far (static: it only grows)."""
        zeros = np.zeros_like(rigid)
        markers = np.stack([zeros, rigid, zeros], axis=-1)
        send(stream, f"{RIGID}/body", times, rr.Points3D.columns(positions=markers))
        self.track = (
            min(self.track[0], float(rigid.min())),
            max(self.track[1], float(rigid.max())),
        )
        ends = [[0.0, self.track[0], 0.0], [0.0, self.track[1], 0.0]]
        log_static(
            stream, f"{RIGID}/track", rr.LineStrips3D([ends], colors=PALETTE[7], radii=_LINE)
        )
