"""The paper's figures from runs: Fig. 6, 7, 8a, 8b and the plant's Bode plot.

Every function draws one matplotlib Figure (no pyplot: no GUI backend, nothing to close) and
returns it; `save` writes it as PNG atomically.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from blocks.files import atomic_write
from plants.compliance import static_compliance
from plants.lti import plot_bode
from plants.parameters import BeamParameters

SCAN_COLOUR = "#f2d7a6"
DERIVATIVES = (
    ("position", "m"),
    ("velocity", "m/s"),
    ("acceleration", "m/s$^2$"),
    ("jerk", "m/s$^3$"),
    ("snap", "m/s$^4$"),
)


def save(figure: Figure, path: Path) -> Path:
    """Write the figure as PNG atomically."""
    with atomic_write(path, suffix=".png") as tmp:
        figure.savefig(tmp, dpi=130)
    return path


def _shade(ax: Axes, scan: tuple[float, float]) -> None:
    ax.axvspan(*scan, color=SCAN_COLOUR, alpha=0.6, lw=0, label="scanning interval")


def compliance_over_trajectory(params: BeamParameters, t: np.ndarray, r_p: np.ndarray) -> Figure:
    """Fig. 6: the static compliance C(r_p(t)) seen along the POI trajectory, and r_p(t)."""
    figure = Figure(figsize=(7, 3.6), layout="constrained")
    ax = figure.subplots()
    ax.plot(t, static_compliance(params, r_p) * 1e9, color="C0", label="C(r_p(t))")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("compliance C [nm/N]", color="C0")
    twin = ax.twinx()
    twin.plot(t, r_p * 1e3, color="C1", ls="--", label="r_p(t)")
    twin.set_ylabel("POI position r_p [mm]", color="C1")
    ax.set_title("Fig. 6: compliance at the moving point of interest")
    ax.grid(alpha=0.3)
    return figure


def setpoint(t: np.ndarray, reference: np.ndarray, scan: tuple[float, float]) -> Figure:
    """Fig. 7: the 4th-order setpoint and its derivatives, scanning interval shaded."""
    figure = Figure(figsize=(7, 8), layout="constrained")
    axes = figure.subplots(5, 1, sharex=True)
    for ax, column, (name, unit) in zip(axes, reference.T, DERIVATIVES, strict=True):
        _shade(ax, scan)
        ax.plot(t, column, color="C0")
        ax.set_ylabel(f"{name}\n[{unit}]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="lower right")
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title("Fig. 7: setpoint (snap-limited, 4th order)")
    return figure


def feedforward_difference(
    t: np.ndarray,
    forces: Mapping[str, np.ndarray],
    acceleration_force: np.ndarray,
    scan: tuple[float, float],
) -> Figure:
    """Fig. 8a: what each feedforward adds to acceleration feedforward, u_ff - m a_d."""
    figure = Figure(figsize=(7, 3.6), layout="constrained")
    ax = figure.subplots()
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
    t: np.ndarray, errors: Mapping[str, np.ndarray], scan: tuple[float, float]
) -> Figure:
    """Fig. 8b: closed-loop error of each variant over the move, and zoomed on the scan."""
    figure = Figure(figsize=(7, 6), layout="constrained")
    whole, zoom = figure.subplots(2, 1)
    inside = (t >= scan[0]) & (t < scan[1])
    for ax in (whole, zoom):
        _shade(ax, scan)
        for name, error in errors.items():
            ax.plot(t, error * 1e9, label=name, lw=1)
        ax.set_ylabel("error e [nm]")
        ax.grid(alpha=0.3)
    zoom.set_xlim(*scan)
    peak = max(float(np.max(np.abs(e[inside]))) for e in errors.values()) * 1e9
    zoom.set_ylim(-1.2 * peak, 1.2 * peak)
    zoom.set_xlabel("time [s]")
    whole.set_title("Fig. 8b: closed-loop error")
    zoom.set_title("zoom on the scanning interval")
    whole.legend(loc="upper right", fontsize="small")
    return figure


def plant_bode(params: BeamParameters, n_modes: int, positions: Sequence[float]) -> Figure:
    """The plant u -> y(r_p) frozen at several r_p (magnitude and phase)."""
    figure = Figure(figsize=(7, 6), layout="constrained")
    axes = figure.subplots(2, 1, sharex=True)
    plot_bode(params, n_modes, positions, ax=axes)
    axes[0].set_title(f"plant, {n_modes} modes, frozen at several POI positions")
    return figure
