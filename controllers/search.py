"""Searches over a time grid for the build-time checks: the grid itself, a function's minimum
refined between grid points, and the first time it is not positive."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
Trajectory = Callable[[FloatArray], FloatArray]
REFINE_XATOL = 1e-12  # [s], the refined times
MAX_EVALUATIONS = 500  # of f in one refinement (minimize_scalar's default maxiter)


def checked_times(times: ArrayLike) -> FloatArray:
    """A strictly increasing 1-D float grid of at least two times, or ValueError."""
    grid = np.asarray(times, dtype=float)
    if grid.ndim != 1 or grid.size < 2 or np.any(np.diff(grid) <= 0.0):
        raise ValueError("times must be a strictly increasing 1-D grid of at least two times")
    return grid


def _scalar(f: Trajectory) -> Callable[[float], float]:
    """f as a function of one float, for the scalar root finder and minimiser."""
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
    t, f_t = bounded_minimum(f_at, float(lo), float(hi), REFINE_XATOL)
    if f_t < value:
        return float(t), float(f_t)
    return float(times[i]), float(value)


def bounded_minimum(
    f: Callable[[float], float], a: float, b: float, xatol: float
) -> tuple[float, float]:
    """(x, f(x)) at a minimum of f on [a, b] to within xatol: scipy.optimize.minimize_scalar's
    "bounded" method (Brent's golden sections and parabolas) step for step, the same points to
    the bit, without the array calls of its every step (a refinement evaluates a few points)."""
    sqrt_eps, golden_mean = math.sqrt(2.2e-16), 0.5 * (3.0 - math.sqrt(5.0))
    fulc = nfc = xf = a + golden_mean * (b - a)
    rat = e = 0.0
    fx = ffulc = fnfc = f(xf)
    for _ in range(MAX_EVALUATIONS - 1):
        xm = 0.5 * (a + b)
        tol1 = sqrt_eps * abs(xf) + xatol / 3.0
        tol2 = 2.0 * tol1
        if not abs(xf - xm) > tol2 - 0.5 * (b - a):
            break
        parabola = None
        if abs(e) > tol1:
            parabola = _parabolic_step(xf, fx, nfc, fnfc, fulc, ffulc, e, a, b)
            e = rat
        if parabola is not None:
            rat = parabola
            if (xf + rat - a) < tol2 or (b - (xf + rat)) < tol2:
                rat = tol1 * _sign_or_one(xm - xf)
        else:
            e = (a - xf) if xf >= xm else (b - xf)
            rat = golden_mean * e
        x = xf + _sign_or_one(rat) * _maximum(abs(rat), tol1)
        fu = f(x)
        if fu <= fx:
            a, b = (xf, b) if x >= xf else (a, xf)
            fulc, ffulc, nfc, fnfc, xf, fx = nfc, fnfc, xf, fx, x, fu
        else:
            a, b = (x, b) if x < xf else (a, x)
            if fu <= fnfc or nfc == xf:
                fulc, ffulc, nfc, fnfc = nfc, fnfc, x, fu
            elif fu <= ffulc or fulc == xf or fulc == nfc:  # noqa: SIM109 (`in` is nan-blind)
                fulc, ffulc = x, fu
    return xf, fx


def _parabolic_step(
    xf: float, fx: float, nfc: float, fnfc: float, fulc: float, ffulc: float,
    e: float, a: float, b: float,
) -> float | None:  # fmt: skip
    """The step to the minimum of the parabola through the last three points, when it is
    acceptable (smaller than half the step before last, inside [a, b]), else None."""
    r = (xf - nfc) * (fx - ffulc)
    q = (xf - fulc) * (fx - fnfc)
    p = (xf - fulc) * q - (xf - nfc) * r
    q = 2.0 * (q - r)
    if q > 0.0:
        p = -p
    q = abs(q)
    if abs(p) < abs(0.5 * q * e) and p > q * (a - xf) and p < q * (b - xf):
        return (p + 0.0) / q
    return None


def _sign_or_one(x: float) -> float:
    """np.sign(x) + (x == 0): the sign of x, 1 at 0, nan at nan."""
    return 1.0 if x > 0.0 or x == 0.0 else -1.0 if x < 0.0 else x


def _maximum(x: float, y: float) -> float:
    """np.maximum(x, y): nan when either is."""
    return x if x >= y or x != x else y


def first_nonpositive(f: Trajectory, times: FloatArray, t_min: float) -> float:
    """Earliest t where f(t) <= 0, given f(t_min) <= 0: first bad grid sample, refined by brentq."""
    from scipy.optimize import brentq  # here: its import costs ~0.3 s of every build

    grid = np.union1d(times, [t_min])
    i = int(np.flatnonzero(f(grid) <= 0.0)[0])
    if i == 0:
        return float(grid[0])
    return float(brentq(_scalar(f), grid[i - 1], grid[i], xtol=REFINE_XATOL))
