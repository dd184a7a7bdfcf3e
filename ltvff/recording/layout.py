"""Where a recording puts things and how they look: timeline, entity paths, colours, views."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

TIMELINE = "sim_time"
SIGNALS = "signals"
# matplotlib's default colour cycle (tab10): the same colours as in the figures
PALETTE = (
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
)  # fmt: skip


def time_column(t: np.ndarray) -> rr.TimeColumn:
    """Sample times [s] on the timeline, as whole nanoseconds (rerun truncates float seconds)."""
    return rr.TimeColumn(TIMELINE, duration=np.rint(t * 1e9).astype("timedelta64[ns]"))


def log_static(stream: rr.RecordingStream, path: str, entity: Any) -> None:
    """Log what holds for the whole run (styles, axes), failing loudly on bad data."""
    stream.log(path, entity, static=True, strict=True)


def send(stream: rr.RecordingStream, path: str, times: list[rr.TimeColumn], columns: Any) -> None:
    """Send one column per component for a chunk of rows, failing loudly on bad data."""
    stream.send_columns(path, times, columns, strict=True)


def signal_path(signal: str) -> str:
    """Entity path of a signal's time series: 'loop.plant.y' -> 'signals/loop/plant/y'."""
    return "/".join([SIGNALS, *(rr.escape_entity_path_part(p) for p in signal.split("."))])


def series_names(signal: str, width: int) -> list[str]:
    """Legend names: the signal for width 1, 'signal[i]' for each component of a vector."""
    return [signal] if width == 1 else [f"{signal}[{i}]" for i in range(width)]


@dataclass(frozen=True)
class Track:
    """One time-series entity of a recording: `column` of `signal` (None: all of it), its
    legend `names`, and the `title` of its own plot (None: it goes in its block's plot)."""

    signal: str
    path: str
    column: int | None
    names: list[str]
    title: str | None


def tracks(
    signal: str, width: int, title: str | None, components: Sequence[tuple[str, str]] | None
) -> list[Track]:
    """The entities of one signal: one per declared (name, unit) component, each under the
    title (or the signal) and named with its unit; else one, named by the title if given."""
    parent = f"{SIGNALS}/{rr.escape_entity_path_part(title)}" if title else signal_path(signal)
    if components is None:
        return [Track(signal, parent, None, series_names(signal, width), title)]
    return [
        Track(
            signal,
            f"{parent}/{rr.escape_entity_path_part(f'{name} [{unit}]')}",
            i,
            [f"{signal}[{i}]"],
            f"{title or signal} {name} [{unit}]",
        )
        for i, (name, unit) in enumerate(components)
    ]


def colours(first: int, count: int) -> list[tuple[int, int, int]]:
    """`count` palette colours starting at series number `first` (cycling)."""
    return [PALETTE[(first + i) % len(PALETTE)] for i in range(count)]


def default_panels(recorded: Sequence[Track]) -> dict[str, list[Track]]:
    """A plot per titled track, and one per block ('loop.plant' for 'loop.plant.y') for the
    others, in the order the tracks come."""
    panels: dict[str, list[Track]] = {}
    for track in recorded:
        title = track.title or track.signal.rpartition(".")[0] or track.signal
        panels.setdefault(title, []).append(track)
    return panels


def time_series_view(title: str, shown: Sequence[Track]) -> rrb.TimeSeriesView:
    """A plot of the given tracks."""
    return rrb.TimeSeriesView(
        name=title, origin="/", contents=[f"+ /{track.path}" for track in shown]
    )


def blueprint(
    panels: Mapping[str, Sequence[Track]], spatial: Sequence[rrb.View] = ()
) -> rrb.Blueprint:
    """Time-series panels in a grid on the left, the spatial views stacked on the right."""
    columns: list[rrb.Container] = []
    if panels:
        columns.append(rrb.Grid(*(time_series_view(title, s) for title, s in panels.items())))
    if spatial:
        columns.append(rrb.Vertical(*spatial))
    shares = [3, 2] if len(columns) == 2 else None
    layout = rrb.Horizontal(*columns, column_shares=shares)
    return rrb.Blueprint(layout, rrb.TimePanel(timeline=TIMELINE), collapse_panels=False)
