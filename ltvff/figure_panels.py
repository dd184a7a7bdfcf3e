"""The empty figures the drawings of ltvff.figures start from, made ahead, and how a figure is
written as PNG.

Creating a figure's axes and ticks is up to a fifth of drawing it: the drawing worker
(ltvff.drawing) makes the figures of AHEAD while it waits for a job's, and a drawing takes one
(`new_figure`) made under the same rcParams, which its ticks took their style from, else a
new one. `write_png` lays a figure out once, by the renderer that draws it.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import matplotlib as mpl
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

DPI = 130
PNG_COMPRESSION = 3  # zlib level: 40% faster to write than the default 6, files 10-20% larger
MAJOR_TICKS_AHEAD = 12  # per axis of a figure made ahead: as many as a linear or log axis shows
TICKS_A_STEP = 12  # made between two looks at whether a drawing waits: ~10 ms


@dataclass(frozen=True)
class Panels:
    """The empty figure a drawing starts from: its size [in] and a column of `rows` axes (x
    shared or not), with `minor_ticks` per x axis made ahead (a log axis has 8 a decade)."""

    size: tuple[float, float]
    rows: int = 1
    sharex: bool = False
    minor_ticks: int = 0


ONE_PANEL = Panels((7, 3.6))
TRACKING = Panels((7, 6), rows=2)
SETPOINT = Panels((7, 8), rows=5, sharex=True)
BODE = Panels((7, 6), rows=2, sharex=True, minor_ticks=50)
ERROR_ALL = Panels((8.5, 7), rows=2)
AHEAD = (TRACKING, SETPOINT, ONE_PANEL, BODE, ERROR_ALL)  # a run's figures, then compare's

FigureAxes = tuple[Figure, list[Axes]]
TickStep = tuple[Callable[[int], object], int]  # an axis's method making ticks up to a count
_MADE: dict[Panels, list[tuple[dict[str, object], FigureAxes]]] = {}  # (rcParams, figure) each


def _panels(panels: Panels) -> FigureAxes:
    """A new figure of the panels and its axes (top to bottom)."""
    figure = Figure(figsize=panels.size, layout="constrained")
    axes = figure.subplots(panels.rows, 1, sharex=panels.sharex, squeeze=False)[:, 0]
    return figure, list(axes)


def make_ahead(panels: Panels, asked: Callable[[], bool] = lambda: False) -> Figure:
    """Make a figure of the panels, with its ticks, for a drawing to start from later
    (ltvff.drawing's worker, while it waits for a job's figures): creating the ticks and axes
    is up to a fifth of drawing a figure. The figure drawn is the one it would be without.
    Between steps of about 10 ms it stops when `asked()` (a drawing waits): the figure is kept
    with the ticks made so far, and a drawing makes the others as it would anyway."""
    figure, axes = made = _panels(panels)
    _MADE.setdefault(panels, []).append((copy.deepcopy(dict(mpl.rcParams)), made))
    for make, count in _tick_steps(axes, panels.minor_ticks):
        if asked():
            break
        make(count)
    return figure


def _tick_steps(axes: list[Axes], minor_ticks: int) -> Iterator[TickStep]:
    """The ticks of a figure made ahead, in steps of at most TICKS_A_STEP ticks each."""
    for ax in axes:
        for make, total in (
            (ax.xaxis.get_major_ticks, MAJOR_TICKS_AHEAD),
            (ax.yaxis.get_major_ticks, MAJOR_TICKS_AHEAD),
            (ax.xaxis.get_minor_ticks, minor_ticks),
        ):
            for count in range(TICKS_A_STEP, total + TICKS_A_STEP, TICKS_A_STEP):
                yield make, min(count, total)


def missing_ahead() -> list[Panels]:
    """The panels of AHEAD that no figure is made ahead of (or all taken), in AHEAD's order: a
    process forked from one that made them (the warm server) has them already."""
    return [panels for panels in AHEAD if not _MADE.get(panels)]


def new_figure(panels: Panels) -> FigureAxes:
    """A figure of the panels: one made ahead under the same rcParams (which its ticks and
    texts took their style from) when there is one, else a new one."""
    made = _MADE.get(panels, [])
    while made:
        rc, ready = made.pop()
        if rc == dict(mpl.rcParams):
            return ready
    return _panels(panels)


def write_png(figure: Figure, target: Path | BinaryIO) -> None:
    """Write the figure as PNG at DPI, drawn once: its layout (constrained) computed here, at
    DPI and by the renderer that draws it, and then switched off (the figure stays laid out),
    so that savefig does not draw it a first time, unrendered, only to lay it out."""
    layout = figure.get_layout_engine()
    if layout is not None:
        FigureCanvasAgg(figure)
        figure.set_dpi(DPI)
        layout.execute(figure)
        figure.set_layout_engine(None)
    figure.savefig(target, dpi=DPI, format="png", pil_kwargs={"compress_level": PNG_COMPRESSION})
