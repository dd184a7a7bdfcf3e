"""Searches over a time grid for the build-time checks: the grid itself, a function's minimum
refined between grid points, and the first time it is not positive."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import brentq, minimize_scalar

FloatArray = NDArray[np.float64]
Trajectory = Callable[[FloatArray], FloatArray]
REFINE_XATOL = 1e-12  # [s], the refined times


def checked_times(times: ArrayLike) -> FloatArray:
    """A strictly increasing 1-D float grid of at least two times, or ValueError."""
    grid = np.asarray(times, dtype=float)
    if grid.ndim != 1 or grid.size < 2 or np.any(np.diff(grid) <= 0.0):
        raise ValueError("times must be a strictly increasing 1-D grid of at least two times")
    return grid


def _scalar(f: Trajectory) -> Callable[[float], float]:
    """f as a function of one float, for scipy's scalar root finders and minimisers."""
    return lambda t: float(f(np.asarray(t, dtype=float)))


def refined_minimum(f: Trajectory, times: FloatArray) -> tuple[float, float]:
    """(t, f(t)) at the minimum of f over a dense time grid, refined between its neighbours."""
    values = f(times)
    i = int(np.argmin(values))
    return refined_near(_scalar(f), times, i, values[i])


def refined_near(
    f_at: Callable[[float], float], times: FloatArray, i: int, value: float
) -> tuple[float, float]:
    """(t, f(t)) at the minimum of f between the neighbours of grid point i, the grid's least
    (f = value there), or that point when refining finds nothing less; f_at(t) evaluates f at
    one time."""
    lo, hi = times[max(i - 1, 0)], times[min(i + 1, times.size - 1)]
    refined = minimize_scalar(
        f_at, bounds=(lo, hi), method="bounded", options={"xatol": REFINE_XATOL}
    )
    if refined.fun < value:
        return float(refined.x), float(refined.fun)
    return float(times[i]), float(value)


def first_nonpositive(f: Trajectory, times: FloatArray, t_min: float) -> float:
    """Earliest t where f(t) <= 0, given f(t_min) <= 0: first bad grid sample, refined by brentq."""
    grid = np.union1d(times, [t_min])
    i = int(np.flatnonzero(f(grid) <= 0.0)[0])
    if i == 0:
        return float(grid[0])
    return float(brentq(_scalar(f), grid[i - 1], grid[i], xtol=REFINE_XATOL))
