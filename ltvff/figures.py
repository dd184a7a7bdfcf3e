"""The figures of runs: the tracking error (one run, every variant on a log scale), the
logged signals of a plain diagram, and for the paper's study Fig. 6, 7, 8a, 8b and the
plant's Bode plot.

Every function draws one matplotlib Figure (no pyplot: no GUI backend, nothing to close) and
returns it, starting from an empty figure of ltvff.figure_panels (made ahead by the drawing
worker while it waits); `save` writes it as PNG atomically (figure_panels.write_png: laid out
once, drawn once). `draw` draws a FigureTask (how a job hands its figures to ltvff.drawing)
into the temporary file ltvff.drawing moves into place. Titles say what a figure shows; a
"Fig. N" title is given by the caller only for the paper's study.
"""

from __future__ import annotations

import functools
import io
from collections.abc import Callable, Mapping, Sequence
from importlib import import_module
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from blocks import Results
from blocks.files import atomic_write
from ltvff.bode import BodeResponse, FrozenPlant, bode_response
from ltvff.figure_panels import (
    BODE,
    ERROR_ALL,
    ONE_PANEL,
    SETPOINT,
    TRACKING,
    new_figure,
    write_png,
)

if TYPE_CHECKING:
    from ltvff.drawing import FigureTask

SCAN_COLOUR = "#f2d7a6"
DERIVATIVES = (
    ("position", "m"),
    ("velocity", "m/s"),
    ("acceleration", "m/s$^2$"),
    ("jerk", "m/s$^3$"),
    ("snap", "m/s$^4$"),
)
PREFIXES = ((1e9, "n"), (1e6, "µ"), (1e3, "m"), (1.0, ""), (1e-3, "k"))  # factor, prefix
MARGIN = 0.1  # of the data's span, around the data of a zoomed panel
DECADES_BELOW_BEST = 2  # a log panel of |e| shows this far below the best variant's peak
LABELLED_COLUMNS = 10  # a wider logged signal is drawn as an image
ENVELOPE_POINTS = 300  # chunks of a log panel of |e|


def save(figure: Figure, path: Path) -> Path:
    """Write the figure as PNG atomically."""
    with atomic_write(path, suffix=".png") as tmp:
        write_png(figure, tmp)
    return path


def si_scale(peak: float, unit: str) -> tuple[float, str]:
    """The factor and prefixed unit (n to k) that show values up to |peak| [unit] as numbers
    from 1 to 1000: a 1 m error in m, a 0.3 nm one in nm."""
    magnitude = abs(peak)
    factor, prefix = PREFIXES[0]
    for candidate, name in PREFIXES:
        if magnitude * candidate >= 1.0:
            factor, prefix = candidate, name
    return factor, f"{prefix}{unit}"


def _peak(values: Sequence[np.ndarray]) -> float:
    """The largest finite |value| of the arrays (0 when there is none)."""
    finite = [np.abs(v[np.isfinite(v)]) for v in values]
    return max((float(f.max()) for f in finite if f.size), default=0.0)


def _shade(ax: Axes, scan: tuple[float, float]) -> None:
    ax.axvspan(*scan, color=SCAN_COLOUR, alpha=0.6, lw=0, label="scanning interval")


def _zoom_limits(values: Sequence[np.ndarray]) -> tuple[float, float]:
    """y limits around the data (its min to max, MARGIN of the span beyond each end)."""
    data = np.concatenate([v[np.isfinite(v)] for v in values])
    low, high = float(data.min()), float(data.max())
    pad = MARGIN * (high - low) or MARGIN * max(abs(high), 1.0)
    return low - pad, high + pad


def compliance_over_trajectory(
    t: np.ndarray, r_p: np.ndarray, compliance: np.ndarray, title: str
) -> Figure:
    """The static compliance C(r_p(t)) [m/N] seen along the POI trajectory (Fig. 6), and
    r_p(t)."""
    figure, (ax,) = new_figure(ONE_PANEL)
    ax.plot(t, compliance * 1e9, color="C0", label="C(r_p(t))")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("compliance C [nm/N]", color="C0")
    twin = ax.twinx()
    twin.plot(t, r_p * 1e3, color="C1", ls="--", label="r_p(t)")
    twin.set_ylabel("POI position r_p [mm]", color="C1")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    return figure


def setpoint(t: np.ndarray, reference: np.ndarray, scan: tuple[float, float], title: str) -> Figure:
    """The 4th-order setpoint and its derivatives (Fig. 7), scanning interval shaded."""
    figure, axes = new_figure(SETPOINT)
    for ax, column, (name, unit) in zip(axes, reference.T, DERIVATIVES, strict=True):
        _shade(ax, scan)
        ax.plot(t, column, color="C0")
        ax.set_ylabel(f"{name}\n[{unit}]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="lower right")
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title(title)
    return figure


def feedforward_difference(
    t: np.ndarray,
    forces: Mapping[str, np.ndarray],
    acceleration_force: np.ndarray,
    scan: tuple[float, float],
) -> Figure:
    """Fig. 8a: what each feedforward adds to acceleration feedforward, u_ff - m a_d."""
    figure, (ax,) = new_figure(ONE_PANEL)
    _shade(ax, scan)
    for name, force in forces.items():
        ax.plot(t, (force - acceleration_force) * 1e3, label=name)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("u_ff - u_acc [mN]")
    ax.set_title("Fig. 8a: feedforward beyond the rigid body")
    ax.legend()
    ax.grid(alpha=0.3)
    return figure


def tracking_error(
    t: np.ndarray,
    errors: Mapping[str, np.ndarray],
    scan: tuple[float, float],
    title: str,
    signal: str = "e",
) -> Figure:
    """The error [m] of each run over the move, and zoomed (time and value) on the scanning
    interval; in the SI unit that suits its size."""
    figure, (whole, zoom) = new_figure(TRACKING)
    inside = (t >= scan[0]) & (t <= scan[1])
    factor, unit = si_scale(_peak(list(errors.values())), "m")
    for ax in (whole, zoom):
        _shade(ax, scan)
        for name, error in errors.items():
            ax.plot(t, error * factor, label=name, lw=1)
        ax.set_ylabel(f"error {signal} [{unit}]")
        ax.grid(alpha=0.3)
    zoom.set_xlim(*scan)
    zoom.set_ylim(*_zoom_limits([e[inside] * factor for e in errors.values()]))
    zoom.set_xlabel("time [s]")
    whole.set_title(title)
    zoom.set_title("zoom on the scanning interval")
    whole.legend(loc="upper right", fontsize="small")
    return figure


def _log_floor(errors: Mapping[str, np.ndarray]) -> float:
    """The bottom of a log panel of |e|: DECADES_BELOW_BEST under the smallest variant's peak."""
    peaks = [p for p in (_peak([e]) for e in errors.values()) if p > 0]
    return min(peaks, default=1.0) * 10.0**-DECADES_BELOW_BEST


def _envelope(t: np.ndarray, size: np.ndarray, points: int) -> tuple[np.ndarray, np.ndarray]:
    """The start times and the largest value of `size` in consecutive chunks of samples (at
    most `points` chunks; NaN where the largest is 0, which a log axis cannot show)."""
    chunk = max(1, -(-len(t) // points))
    padded = np.full(-(-len(t) // chunk) * chunk, np.nan)
    padded[: len(t)] = size
    peaks = np.nanmax(padded.reshape(-1, chunk), axis=1)
    return t[::chunk], np.where(peaks > 0, peaks, np.nan)


def _log_panel(
    ax: Axes, t: np.ndarray, errors: Mapping[str, np.ndarray], factor: float, floor: float
) -> float:
    """The envelope of |e| of every variant on a log axis from `floor` up; returns the
    envelope's chunk length [s]."""
    top = floor
    for name, error in errors.items():
        start, peaks = _envelope(t, np.abs(error) * factor, ENVELOPE_POINTS)
        ax.plot(start, peaks, label=name, lw=1.2, drawstyle="steps-post")
        top = max(top, _peak([peaks]))
    ax.set_yscale("log")
    ax.set_ylim(floor, top * 2.0)
    ax.grid(True, which="major", alpha=0.3)
    return (start[1] - start[0]) if len(start) > 1 else 0.0


def error_all(
    t: np.ndarray, errors: Mapping[str, np.ndarray], scan: tuple[float, float], signal: str = "e"
) -> Figure:
    """|e| of every variant on a log scale (its largest value over short chunks: a line per
    variant, not a band), over the move and over the scanning interval alone: variants 10^5
    apart stay legible on one figure."""
    figure, (whole, zoom) = new_figure(ERROR_ALL)
    factor, unit = si_scale(min(_peak([e]) for e in errors.values()) or 1.0, "m")
    inside = (t >= scan[0]) & (t <= scan[1])
    _shade(whole, scan)
    scanned = {name: e[inside] for name, e in errors.items()}
    panels = ((whole, t, errors), (zoom, t[inside], scanned))
    for ax, times, shown in panels:
        chunk = _log_panel(ax, times, shown, factor, _log_floor(shown) * factor)
        ax.set_ylabel(f"max |{signal}| per {chunk * 1e3:.2g} ms [{unit}]")
    zoom.set_xlim(*scan)
    zoom.set_xlabel("time [s]")
    whole.set_title("Tracking error of every variant")
    zoom.set_title("the scanning interval alone", fontsize="medium")
    figure.legend(*whole.get_legend_handles_labels(), loc="outside right upper", fontsize="small")
    return figure


def _bode_axes(
    axes: Sequence[Axes], freqs: np.ndarray, positions: np.ndarray, response: np.ndarray
) -> None:
    """Magnitude [dB] and phase [deg] of each frozen r_p's response, a line each; the phase
    unwrapped relative to the rigid body's -180 deg, so that it reads -180 at low frequency."""
    magnitude, phase = axes
    for r_p, g in zip(positions, response, strict=True):
        label = f"r_p = {r_p:g} m"
        magnitude.semilogx(freqs, 20.0 * np.log10(np.abs(g)), label=label)
        phase.semilogx(freqs, np.degrees(np.unwrap(np.angle(-g))) - 180.0, label=label)
    phase.set_ylabel("phase [deg]")
    phase.set_xlabel("frequency [Hz]")


def plant_bode(plant: FrozenPlant, positions: Sequence[float], Ts: float, name: str) -> Figure:
    """The plant `name` from force u [N] to the POI position y(r_p) [m], frozen at several r_p
    (magnitude and phase), with the Nyquist frequency of its sample time Ts marked."""
    return bode(bode_response(plant, positions, Ts), name)


def bode(data: BodeResponse, name: str) -> Figure:
    """plant_bode's figure of a response computed beforehand (ltvff.bode)."""
    nyquist, n_modes = data.nyquist_hz, data.modes
    figure, axes = new_figure(BODE)
    _bode_axes(axes, data.freqs_hz, data.positions, data.response)
    axes[0].legend(title=f"{n_modes} modes")
    for ax in axes:
        ax.axvline(nyquist, color="0.3", ls=":", lw=1.2)
    axes[0].text(
        nyquist,
        0.97,
        f" Nyquist 1/(2 Ts)\n = {nyquist:g} Hz",
        transform=axes[0].get_xaxis_transform(),
        va="top",
        fontsize="small",
        color="0.3",
    )
    axes[0].set_ylabel("|y(r_p) / u| [dB re 1 m/N]")
    axes[0].set_title(
        f"{name}: force u [N] -> POI position y(r_p) [m], frozen at each r_p ({n_modes} modes)",
        fontsize="medium",
    )
    return figure


def _signal_panel(figure: Figure, ax: Axes, t: np.ndarray, name: str, values: np.ndarray) -> None:
    """One logged signal against time: a line per column, labelled when there are a few; a
    wider signal as an image of its columns over time, with a colour bar."""
    columns = values.reshape(len(t), -1)
    if columns.shape[1] > LABELLED_COLUMNS:
        extent = (float(t[0]), float(t[-1]), -0.5, columns.shape[1] - 0.5)
        image = ax.imshow(columns.T, aspect="auto", origin="lower", extent=extent)
        figure.colorbar(image, ax=ax, label=name)
        ax.set_ylabel(f"{name}\ncolumn")
        return
    for i, column in enumerate(columns.T):
        ax.plot(t, column, lw=1, label=f"{name}[{i}]")
    if columns.shape[1] > 1:
        ax.legend(fontsize="x-small", loc="upper right", ncols=2)
    ax.set_ylabel(name)
    ax.grid(alpha=0.3)


def logged_signals(results: Results, title: str) -> Figure:
    """Every logged signal of a run against time, a panel each (a plain diagram's figure:
    without a [study] nothing says which signal is an error, nor its unit)."""
    names = list(results)
    figure = Figure(figsize=(7, 1.2 + 1.6 * len(names)), layout="constrained")
    axes = np.atleast_1d(figure.subplots(len(names), 1, sharex=True, squeeze=False)[:, 0])
    for ax, name in zip(axes, names, strict=True):
        _signal_panel(figure, ax, results.t, name, results[name])
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title(title)
    return figure


DRAWINGS: dict[str, Callable[..., Figure]] = {
    function.__name__: function
    for function in (
        tracking_error,
        setpoint,
        compliance_over_trajectory,
        feedforward_difference,
        error_all,
        bode,
        logged_signals,
    )
}


# Relative drawing times (measured on the paper's figures): how ltvff.drawing shares them out.
COSTS = {
    "tracking_error": 1.2,
    "setpoint": 1.6,
    "compliance_over_trajectory": 1.0,
    "feedforward_difference": 0.8,
    "error_all": 2.0,
    "bode": 2.0,
    "logged_signals": 1.0,
}


def figure_of(task: FigureTask) -> Figure:
    """A task's figure: the DRAWINGS[task.drawing] of its module (this one's, or the one the
    task names) of its arguments."""
    drawings = DRAWINGS if task.module == __name__ else import_module(task.module).DRAWINGS
    return drawings[task.drawing](*task.args)


def draw(task: FigureTask, tmp: Path) -> None:
    """Write a task's figure as PNG to `tmp` (ltvff.drawing moves it to task.path)."""
    write_png(figure_of(task), tmp)


def warm_up(asked: Callable[[], bool] = lambda: False) -> None:
    """Load what some figures use beyond text and lines, each by drawing a small figure once,
    unsaved: the math-text parser (labels such as m/s$^2$, a log axis's 10^k) and a log axis
    with its legend. Once per process (one forked from a warm process, as the warm server's
    commands are, is warm); between the two it stops when `asked()`: a drawing that waits
    loads what it needs itself (error.png needs neither, and waits for no warm-up)."""
    for warm in WARM_UPS:
        if asked():
            return
        warm()


def warmed_up() -> bool:
    """Whether this process is warm: every warm-up of WARM_UPS done."""
    return all(warm.cache_info().currsize for warm in WARM_UPS)


@functools.cache
def _warm_math_text() -> None:
    figure = Figure(figsize=(2, 2), layout="constrained")
    ax = figure.subplots()
    ax.set_ylabel("a [m/s$^2$]")
    write_png(figure, io.BytesIO())


@functools.cache
def _warm_log_axis() -> None:
    figure = Figure(figsize=(2, 2), layout="constrained")
    ax = figure.subplots()
    ax.semilogy([1.0, 2.0], [1.0, 10.0], label="a")
    ax.set_title("warm-up")
    ax.legend()
    write_png(figure, io.BytesIO())


WARM_UPS = (_warm_math_text, _warm_log_axis)


def linearized_bode(
    freqs_hz: np.ndarray,
    times: Sequence[float],
    magnitude: np.ndarray,
    phase_deg: np.ndarray,
    inputs: Sequence[str],
    outputs: Sequence[str],
    title: str,
    loop: bool = False,
) -> Figure:
    """Magnitude [dB] and phase [deg] of a linearized diagram's responses (|G| and phase, each
    (times, outputs, inputs, frequencies)), a column per output/input pair (titled when there
    are several) and a line per time; a loop gain gets its 0 dB and -180 deg lines."""
    pairs = [(i, j) for i in range(len(outputs)) for j in range(len(inputs))]
    figure = Figure(figsize=(4 + 3 * len(pairs), 6), layout="constrained")
    axes = figure.subplots(2, len(pairs), sharex=True, squeeze=False)
    for column, (i, j) in enumerate(pairs):
        gain, phase = axes[:, column]
        for t, g, p in zip(times, magnitude[:, i, j], phase_deg[:, i, j], strict=True):
            with np.errstate(divide="ignore"):  # a pair the input does not reach: -inf dB
                decibels = 20.0 * np.log10(g)
            gain.semilogx(freqs_hz, decibels, label=f"t = {t:.4g} s")
            phase.semilogx(freqs_hz, p)
        if len(pairs) > 1:
            gain.set_title(f"{inputs[j]} -> {outputs[i]}", fontsize="medium")
        gain.set_ylabel("magnitude [dB]")
        phase.set_ylabel("phase [deg]")
        phase.set_xlabel("frequency [Hz]")
        if loop:
            gain.axhline(0.0, color="0.3", ls=":", lw=1.2)
            phase.axhline(-180.0, color="0.3", ls=":", lw=1.2)
        for ax in (gain, phase):
            ax.grid(alpha=0.3, which="both")
    axes[0, 0].legend(fontsize="small")
    figure.suptitle(title)
    return figure


def learning_curve(trials: np.ndarray, metrics: Mapping[str, np.ndarray], title: str) -> Figure:
    """Each metric [nm] of each trial on a log scale against the trial number, a line each
    (`metrics` maps a metric's label to its value per trial): how fast learning converges."""
    figure = Figure(figsize=(7, 4.5), layout="constrained")
    ax = figure.subplots()
    for label, values in metrics.items():
        shown = np.where(np.asarray(values) > 0, values, np.nan)  # a log axis cannot show 0
        ax.semilogy(trials, shown, marker="o", ms=3, lw=1.2, label=label)
    ax.xaxis.get_major_locator().set_params(integer=True)
    ax.set_xlabel("trial")
    ax.set_ylabel("metric [nm]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    ax.set_title(title)
    return figure


DRAWINGS[learning_curve.__name__] = learning_curve
COSTS[learning_curve.__name__] = 0.8
