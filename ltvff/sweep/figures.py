"""The figure of a sweep: the metric against a 1-D grid (a line per variant; with random
draws, their median and range), a heat map over a 2-D grid (a panel per variant), the metric
against each key of a random sweep, or a bar per variant. Failed runs leave gaps (grey cells
in a heat map). A variant that does not take a swept key (its rows have no value there) is
the reference over it: a dashed horizontal line across that axis, a uniform heat map. Every
axis says its unit: the metric's nm, a swept key's as its parameter declares it."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure
from matplotlib.ticker import FormatStrFormatter, NullLocator

from .figure_plan import figure_shape

if TYPE_CHECKING:
    from .job import SweepResult

NM = 1e9
MAX_TICKS = 10
PLAIN = FormatStrFormatter("%.3g")


def _label(metric: str) -> str:
    return f"{metric} [nm]"


def _key_label(key: str, units: Mapping[str, str]) -> str:
    """An axis label for a swept key: with its unit when known, never a guessed one."""
    return f"{key} [{units[key]}]" if key in units else key


def _numeric(values: Sequence[Any]) -> bool:
    return all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)


def _finished(rows: list[dict[str, Any]], metric: str) -> list[float]:
    """The metric [nm] of the finished rows among `rows`."""
    return [row[metric] * NM for row in rows if row["status"] == "ok"]


def _metric(rows: list[dict[str, Any]], metric: str) -> float:
    """The median metric [nm] of the finished rows among `rows` (one, without random draws),
    NaN when none finished."""
    values = _finished(rows, metric)
    return float(np.median(values)) if values else math.nan


def _at(rows: list[dict[str, Any]], key: str, value: Any) -> list[dict[str, Any]]:
    """The rows at `value` of `key`, with the rows that set no value there (a reference run
    stands for every value of a key its variant does not take)."""
    return [row for row in rows if row.get(key) is None or row[key] == value]


def _reference(rows: list[dict[str, Any]], key: str) -> bool:
    """Whether these rows (one variant's) set no value of `key`."""
    return all(row.get(key) is None for row in rows)


def _by_variant(result: SweepResult) -> dict[str | None, list[dict[str, Any]]]:
    groups: dict[str | None, list[dict[str, Any]]] = {}
    for row in result.rows:
        groups.setdefault(row.get("variant"), []).append(row)
    return groups


def _x_positions(ax: Axes, values: Sequence[Any], label: str) -> np.ndarray:
    """Numbers on the x axis when the values are numbers (log when they span 100x), else
    one tick per value."""
    ax.set_xlabel(label)
    if _numeric(values):
        if min(values) > 0 and max(values) >= 100 * min(values):
            ax.set_xscale("log")
        return np.asarray(values, dtype=float)
    positions = np.arange(len(values), dtype=float)
    ax.set_xticks(positions, [str(v) for v in values])
    return positions


def _line(result: SweepResult, units: Mapping[str, str]) -> Figure:
    """The metric against the one grid axis, a line per variant; with random draws, the
    median over the draws and their range shaded (robustness of each grid point)."""
    plan = result.plan
    axis, metric = plan.grid[0], plan.metric
    figure = Figure(figsize=(7, 4.2), layout="constrained")
    ax = figure.add_subplot()
    x = _x_positions(ax, axis.values, _key_label(axis.key, units))
    for variant, rows in _by_variant(result).items():
        at = [_at(rows, axis.key, v) for v in axis.values]
        reference = _reference(rows, axis.key)
        (line,) = ax.plot(
            x,
            [_metric(r, metric) for r in at],
            "--" if reference else "o-",
            label=f"{variant or metric}{' (reference)' if reference else ''}",
        )
        if plan.random:
            values = [_finished(r, metric) for r in at]
            low = [min(v) if v else math.nan for v in values]
            high = [max(v) if v else math.nan for v in values]
            ax.fill_between(x, low, high, color=line.get_color(), alpha=0.2, lw=0)
    ax.set_yscale("log")
    ax.set_ylabel(_label(metric))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    drawn = ", ".join(a.key for a in plan.random)
    spread = f": median and range over {plan.samples} draws of {drawn}" if plan.random else ""
    ax.set_title(f"{metric} against {axis.key}{spread}", fontsize=9)
    return figure


def _heat_map(result: SweepResult, units: Mapping[str, str]) -> Figure:
    first, second = result.plan.grid
    metric = result.plan.metric
    groups = _by_variant(result)
    figure = Figure(figsize=(5.2 * len(groups) + 1, 4.4))
    tables = {}
    for variant, rows in groups.items():
        tables[variant] = np.array(
            [
                [_metric(_at(_at(rows, first.key, a), second.key, b), metric) for a in first.values]
                for b in second.values
            ]
        )
    finite = np.concatenate([t[np.isfinite(t)] for t in tables.values()])
    norm = LogNorm(finite.min(), finite.max()) if finite.size and finite.min() > 0 else None
    for i, (variant, table) in enumerate(tables.items()):
        ax = figure.add_subplot(1, len(tables), i + 1)
        ax.set_facecolor("#cccccc")  # failed runs
        mesh = ax.pcolormesh(table, norm=norm, cmap="viridis")
        _ticks(ax.set_xticks, first.values)
        _ticks(ax.set_yticks, second.values)
        ax.set_xlabel(_key_label(first.key, units))
        ax.set_ylabel(_key_label(second.key, units))
        ax.set_title(variant or metric, fontsize=9)
        if table.size <= 144:
            for (row, col), value in np.ndenumerate(table):
                text = "failed" if not math.isfinite(value) else f"{value:.3g}"
                ax.text(
                    col + 0.5, row + 0.5, text, ha="center", va="center", fontsize=7, color="white"
                )
    bar = figure.colorbar(mesh, ax=figure.axes, label=_label(metric))
    if norm is not None:  # 1-2-5 ticks as plain numbers: readable, and no mathtext to lay out
        bar.set_ticks(_one_two_five(norm.vmin, norm.vmax), labels=None)
        bar.ax.yaxis.set_major_formatter(PLAIN)
        bar.ax.yaxis.set_minor_locator(NullLocator())
    return figure


def _one_two_five(low: float, high: float) -> list[float]:
    """1, 2, 5 times powers of ten between low and high (both ends if none fall between)."""
    decades = range(math.floor(math.log10(low)), math.ceil(math.log10(high)) + 1)
    ticks = [m * 10.0**d for d in decades for m in (1, 2, 5) if low <= m * 10.0**d <= high]
    return ticks if len(ticks) >= 2 else [low, high]


def _ticks(set_ticks: Any, values: Sequence[Any]) -> None:
    """Cell-centred tick labels, at most MAX_TICKS of them."""
    step = math.ceil(len(values) / MAX_TICKS)
    shown = range(0, len(values), step)
    set_ticks([i + 0.5 for i in shown], [_tick(values[i]) for i in shown])


def _tick(value: Any) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def _scatter(result: SweepResult, units: Mapping[str, str]) -> Figure:
    axes, metric = result.plan.random, result.plan.metric
    figure = Figure(figsize=(4.2 * len(axes) + 1, 4), layout="constrained")
    for i, axis in enumerate(axes):
        ax = figure.add_subplot(1, len(axes), i + 1, sharey=figure.axes[0] if i else None)
        for n, (variant, rows) in enumerate(_by_variant(result).items()):
            if _reference(rows, axis.key):  # its median over the draws of its other keys
                label = f"{variant} (reference)"
                ax.axhline(_metric(rows, metric), ls="--", color=f"C{n}", label=label)
                continue
            done = [r for r in rows if r["status"] == "ok"]
            ax.plot(
                [r[axis.key] for r in done],
                [r[metric] * NM for r in done],
                ".",
                color=f"C{n}",
                label=variant or metric,
            )
        ax.set_xscale("log" if axis.log else "linear")
        ax.set_yscale("log")
        ax.set_xlabel(_key_label(axis.key, units))
        ax.grid(True, which="both", alpha=0.3)
    figure.axes[0].set_ylabel(_label(metric))
    figure.axes[0].legend(fontsize=8)
    return figure


def _bars(result: SweepResult) -> Figure:
    metric = result.plan.metric
    figure = Figure(figsize=(7, 4), layout="constrained")
    ax = figure.add_subplot()
    groups = _by_variant(result)
    heights = [_metric(rows, metric) for rows in groups.values()]
    ax.bar([str(v) for v in groups], heights)
    ax.set_yscale("log")
    ax.set_ylabel(_label(metric))
    ax.set_xlabel("variant")
    ax.tick_params(axis="x", labelrotation=30)
    return figure


def sweep_figure(result: SweepResult, units: Mapping[str, str] | None = None) -> Figure | None:
    """The figure that suits the sweep's shape (figure_plan.figure_shape), or None; `units`:
    of the swept keys (figure_plan.axis_units), for the axis labels."""
    shape = figure_shape(result)
    return None if shape is None else SHAPES[shape](result, units or {})


SHAPES: dict[str, Callable[[SweepResult, Mapping[str, str]], Figure]] = {
    "line": _line,
    "heat_map": _heat_map,
    "scatter": _scatter,
    "bars": lambda result, _: _bars(result),
}
DRAWINGS = {sweep_figure.__name__: sweep_figure}  # what ltvff.drawing draws of this module
