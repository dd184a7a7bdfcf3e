"""RK4 stability of the LTV inverses: how many RK4 steps per sample their ODE needs, and where
along a trajectory it needs the most (stiffest_point).

Both inverses (controllers.ltv) are x' = A(t) x + B(t) y_d'' with x = [x0, x0'] and
A = [[0, 1], [k2, k1]] (controllers.ltv.inverse_gains): linear in x, so A(t) is the
Jacobian, and its eigenvalues (trace k1, determinant -k2) are lambda = k1/2 +- sqrt(k1^2/4 + k2).
One RK4 step of size h multiplies a mode of y' = lambda y by R(h lambda); the integration is
stable where |R| <= 1. Near D = 0 (or C = 0 for eq. 6) |lambda| grows like 1/D: the step must
shrink with it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import cache
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blocks.loop_cache import kernel_helper
from controllers.search import checked_times, refined_near

FloatArray = NDArray[np.float64]

RK4_MARGIN = 1.25
"""RK4 must be stable at RK4_MARGIN h lambda, i.e. h lambda at most 80% of the way to the edge of
its stability region. There |R| is 0.44 on the negative real axis (a stiff mode, which the exact
solution removes at once, still loses more than half per step; at the edge it would not decay),
0.57 on the imaginary axis and at most 0.63 between them; the margin also covers the change of
A(t) within a step, which the frozen eigenvalues leave out."""

_RK4_REACH = (2.0, 3.0)  # |R(z)| <= 1 at |z| = 2, > 1 at |z| = 3 on every ray of Re z <= 0
_BISECTIONS = 44  # halvings of that bracket: to 6e-14
_REACH_ANGLES = 4097  # tabulated reach over angles [pi/2, pi]: interpolated to 2e-7


def rk4_amplification(z: Any) -> Any:
    """R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24: the factor one classical RK4 step of
    y' = lambda y applies, z = h lambda (a complex, or _Complexes)."""
    return 1.0 + z * (1.0 + z / 2.0 * (1.0 + z / 3.0 * (1.0 + z / 4.0)))


class _Complexes:
    """Complex numbers as arrays of their real and imaginary parts, with Python's complex
    arithmetic operation for operation (NumPy's complex loops round differently): the table
    is then rk4_stability_radius to the bit."""

    __array_ufunc__ = None  # an array times _Complexes: _Complexes.__rmul__

    def __init__(self, real: FloatArray, imag: FloatArray) -> None:
        self.real, self.imag = real, imag

    def __radd__(self, x: float) -> _Complexes:
        return _Complexes(x + self.real, 0.0 + self.imag)

    def __mul__(self, other: _Complexes) -> _Complexes:
        a, b = self, other
        return _Complexes(a.real * b.real - a.imag * b.imag, a.real * b.imag + a.imag * b.real)

    def __rmul__(self, x: FloatArray) -> _Complexes:
        return _Complexes(x * self.real - 0.0 * self.imag, x * self.imag + 0.0 * self.real)

    def __truediv__(self, x: float) -> _Complexes:
        ratio = 0.0 / x
        denominator = x + 0.0 * ratio
        return _Complexes(
            (self.real + self.imag * ratio) / denominator,
            (self.imag - self.real * ratio) / denominator,
        )


def _within(z: Any) -> Any:
    """|R(z)| <= 1 (RK4 stable at z)."""
    R = rk4_amplification(z)
    return R.real * R.real + R.imag * R.imag <= 1.0


def _reach_along(unit: complex) -> float:
    """How far RK4's stability region reaches along the ray of a unit direction: bisection."""
    low, high = _RK4_REACH
    for _ in range(_BISECTIONS):
        middle = (low + high) / 2.0
        if _within(middle * unit):
            low = middle
        else:
            high = middle
    return low


def rk4_stability_radius(direction: ArrayLike) -> FloatArray:
    """How far RK4's stability region reaches along the ray of each direction (Re <= 0, != 0).

    In the closed left half-plane the region meets every ray from 0 in one segment, of length
    2.62 to 2.96 (2 sqrt 2 on the imaginary axis); its end is found by bisection on |R| = 1. A
    direction and its conjugate reach as far (R(conj z) = conj R(z), in floating point too).
    """
    directions = np.asarray(direction, dtype=np.complex128)
    units = directions / np.hypot(directions.real, directions.imag)  # C's hypot, as compiled
    upper = [(unit.real, abs(unit.imag)) for unit in units.ravel().tolist()]
    reach: dict[tuple[float, float], float] = {}
    for unit in upper:
        if unit not in reach:
            reach[unit] = _reach_along(complex(*unit))
    return np.array([reach[unit] for unit in upper]).reshape(directions.shape)


@cache
def _reach_table() -> tuple[FloatArray, FloatArray]:
    """RK4's reach at _REACH_ANGLES angles from pi/2 to pi (the region is symmetric in Re):
    the bisection of rk4_stability_radius, every angle at once."""
    angles = np.linspace(np.pi / 2.0, np.pi, _REACH_ANGLES)
    units = np.exp(1j * angles)
    unit = _Complexes(units.real, units.imag)
    low, high = (np.full(angles.shape, bound) for bound in _RK4_REACH)
    for _ in range(_BISECTIONS):
        middle = (low + high) / 2.0
        within = _within(middle * unit)
        low, high = np.where(within, middle, low), np.where(within, high, middle)
    return angles, low  # writeable: np.interp copies a read-only table at every call


def tabulated_stability_radius(direction: ArrayLike) -> FloatArray:
    """rk4_stability_radius interpolated in a table of it: for scanning long trajectories."""
    angles, reach = _reach_table()
    z = np.asarray(direction, dtype=np.complex128)
    return np.interp(np.abs(np.arctan2(z.imag, z.real)), angles, reach)


def inverse_eigenvalues(k1: ArrayLike, k2: ArrayLike) -> NDArray[np.complex128]:
    """Eigenvalues k1/2 +- sqrt(k1^2/4 + k2) of A = [[0, 1], [k2, k1]], stacked: shape (2, ...)."""
    half = np.asarray(k1, dtype=np.float64) / 2.0
    root = np.sqrt(half * half + np.asarray(k2, dtype=np.float64) + 0j)
    return np.array([half + root, half - root])


def rk4_steps_needed(
    eigenvalues: ArrayLike,
    Ts: float,
    radius: Callable[[ArrayLike], FloatArray] = rk4_stability_radius,
) -> FloatArray:
    """RK4 steps per Ts (unrounded) each eigenvalue needs: RK4_MARGIN (Ts / steps) lambda stable.

    A positive real part is dropped first: the inverse itself grows there (no step makes |R| <= 1
    then, and none need: RK4 follows growth no faster than it is), while its oscillation, the
    imaginary part, must stay inside the region.
    """
    lam = np.asarray(eigenvalues, dtype=np.complex128)
    kept = np.minimum(lam.real, 0.0) + 1j * lam.imag
    size = np.hypot(kept.real, kept.imag)  # C's hypot (np.abs's SIMD one differs by an ulp)
    reach = radius(np.where(size > 0.0, kept, -1.0))  # 0 needs no step at all
    return RK4_MARGIN * Ts * size / reach


class Stiffness(NamedTuple):
    """Where an LTV inverse needs the most RK4 steps per sample along its trajectory."""

    time: float  # [s]
    eigenvalue: complex  # of A(time) [rad/s]: the one that needs them
    steps: float  # RK4 steps per sample it needs (unrounded)

    def substeps(self) -> int:
        """The fewest whole RK4 steps per sample that are enough: at least 1."""
        return max(1, math.ceil(self.steps))


Gains = Callable[[Any], tuple[Any, Any]]
"""t -> (k1, k2) of an inverse's A(t) = [[0, 1], [k2, k1]] at the times t (any shape; a float
for one time, where scalars are cheaper than arrays, with the same values)."""


def stiffest_point(
    gains_at: Gains,
    Ts: float,
    times: ArrayLike,
    grid_gains: tuple[FloatArray, FloatArray] | None = None,
) -> Stiffness:
    """The Stiffness of an inverse whose A(t) has the gains (k1, k2) = gains_at(t), over a time
    grid (grid_gains: those at its times, when known), its worst sample refined between its
    neighbours (where D or C comes closest to 0); the grid is scanned with the tabulated radius,
    the worst point's steps are exact."""
    grid = checked_times(times)
    k1, k2 = gains_at(grid) if grid_gains is None else grid_gains
    evaluated: dict[float, tuple[Any, Any]] = {}  # the gains at the times refined_near tried

    def minus_steps(t: float) -> float:
        """Minus the steps per sample needed at the time t: minimised by refined_near."""
        evaluated[t] = gains_at(t)
        return -_most_steps_at(*evaluated[t], Ts)

    t_worst, _ = refined_near(minus_steps, grid, *_worst_sample(k1, k2, Ts))
    gains = evaluated[t_worst] if t_worst in evaluated else gains_at(t_worst)
    return Stiffness(t_worst, *_exact_steps_at(*gains, Ts))


def _exact_steps_at(k1: Any, k2: Any, Ts: float) -> tuple[complex, float]:
    """(eigenvalue, steps) of the eigenvalue of A(k1, k2) that needs the most RK4 steps, by
    the exact radius: rk4_steps_needed(inverse_eigenvalues(k1, k2), Ts) and its argmax, in
    compiled code on finite gains (the same bits), by the definition otherwise."""
    k1, k2 = float(k1), float(k2)
    if math.isfinite(k1) and math.isfinite(k2):
        real, imag, steps = _exact_steps(k1, k2, Ts)
        return complex(real, imag), float(steps)
    lam = inverse_eigenvalues(k1, k2)
    needed = rk4_steps_needed(lam, Ts)
    worst = int(np.argmax(needed))
    return complex(lam[worst]), float(needed[worst])


@kernel_helper
def _exact_steps(k1: float, k2: float, Ts: float) -> tuple[float, float, float]:
    """(Re, Im, steps) of the first eigenvalue of A = [[0, 1], [k2, k1]] of those that need the
    most RK4 steps per Ts (finite gains), the reach exact: inverse_eigenvalues, rk4_steps_needed
    and its argmax operation for operation (NumPy's complex square root of a real, its absolute
    value and its division by one, Python's complex arithmetic in _reach_along)."""
    half = k1 / 2.0
    discriminant = half * half + k2
    if discriminant >= 0.0:  # two real eigenvalues: half + root, half - root
        root = math.sqrt(discriminant)
        first, second = half + root, half - root
        steps_first = _exact_steps_of(min(first, 0.0), 0.0, Ts)
        steps_second = _exact_steps_of(min(second, 0.0), 0.0, Ts)
        if steps_second > steps_first:
            return second, 0.0, steps_second
        return first, 0.0, steps_first
    root = math.sqrt(-discriminant)  # conjugates half +- i root need as many: the first
    return half + 0.0, root, _exact_steps_of(min(half, 0.0), root, Ts)


@kernel_helper
def _exact_steps_of(real: float, imag: float, Ts: float) -> float:
    """rk4_steps_needed of one eigenvalue (its positive real part dropped already): its size
    over the reach along its direction (-1 for 0), the direction NumPy's complex division by
    (size + 0j), Smith's with 1 / denominator first."""
    size = math.hypot(real, imag)
    if size > 0.0:
        ratio = 0.0 / size
        scale = 1.0 / (size + 0.0 * ratio)
        unit_real, unit_imag = (real + imag * ratio) * scale, (imag - real * ratio) * scale
    else:
        unit_real, unit_imag = -1.0, 0.0
    return RK4_MARGIN * Ts * size / _bisected_reach(unit_real, abs(unit_imag))


@kernel_helper
def _bisected_reach(unit_real: float, unit_imag: float) -> float:
    """_reach_along(complex(unit_real, unit_imag)), in Python's complex arithmetic (CPython's
    products and quotients, a float taken as x + 0j) of _within and rk4_amplification."""
    low, high = _RK4_REACH
    for _ in range(_BISECTIONS):
        middle = (low + high) / 2.0
        z_real = middle * unit_real - 0.0 * unit_imag
        z_imag = middle * unit_imag + 0.0 * unit_real
        q_real, q_imag = _over(z_real, z_imag, 4.0)
        w_real, w_imag = 1.0 + q_real, 0.0 + q_imag  # 1 + z/4
        for divisor in (3.0, 2.0, 1.0):  # 1 + z/3 (...), 1 + z/2 (...), 1 + z (...)
            q_real, q_imag = _over(z_real, z_imag, divisor) if divisor != 1.0 else (z_real, z_imag)
            w_real, w_imag = (
                1.0 + (q_real * w_real - q_imag * w_imag),
                0.0 + (q_real * w_imag + q_imag * w_real),
            )
        if w_real * w_real + w_imag * w_imag <= 1.0:
            low = middle
        else:
            high = middle
    return low


@kernel_helper
def _over(real: float, imag: float, x: float) -> tuple[float, float]:
    """(real + i imag) / x as CPython divides by a float (x + 0j, x > 0)."""
    ratio = 0.0 / x
    denominator = x + 0.0 * ratio
    return (real + imag * ratio) / denominator, (imag - real * ratio) / denominator


_ROUNDING = 1e-9  # relative slack of the bound of _scan for its rounding: far above it
_SPACINGS = 2  # table spacings added on each side of a range of directions, for rounding


def _most_steps_at(k1: float, k2: float, Ts: float) -> float:
    """rk4_steps_needed(inverse_eigenvalues(k1, k2), Ts, tabulated_stability_radius).max() at
    one time (nan when either eigenvalue's is): for the refinement, which evaluates single
    times, where array calls cost more than the arithmetic."""
    k1, k2 = float(k1), float(k2)
    if not (math.isfinite(k1) and math.isfinite(k2)):
        return math.nan
    return float(_steps_at(k1, k2, Ts, *_reach_table()))


@kernel_helper
def _steps_at(k1: float, k2: float, Ts: float, angles: FloatArray, reach: FloatArray) -> float:
    """The RK4 steps per Ts that the eigenvalues of A = [[0, 1], [k2, k1]] need with the
    tabulated radius: rk4_steps_needed's arithmetic on finite gains, operation for operation."""
    real, imag = _kept_eigenvalue(k1, k2)
    size = math.hypot(real, imag)
    direction = abs(math.atan2(imag, real)) if size > 0.0 else math.pi  # 0: the direction -1
    return RK4_MARGIN * Ts * size / _interpolated(direction, angles, reach)


@kernel_helper
def _kept_eigenvalue(k1: float, k2: float) -> tuple[float, float]:
    """(Re, Im >= 0) of the eigenvalue of A = [[0, 1], [k2, k1]] that needs the most steps, its
    positive real part dropped: the one of larger size (conjugates: either). The square root
    of half^2 + k2 >= 0 is real, of a negative one imaginary, as complex square roots are."""
    half = k1 / 2.0
    discriminant = half * half + k2
    if discriminant >= 0.0:
        return min(half - math.sqrt(discriminant), 0.0), 0.0
    return min(half, 0.0), math.sqrt(-discriminant)


@kernel_helper
def _scan(
    k1: FloatArray, k2: FloatArray, Ts: float, angles: FloatArray, reach: FloatArray
) -> tuple[int, float]:
    """(i, -steps) of the grid sample whose gains need the most RK4 steps (tabulated radius),
    the first of equals; (-1, nan) when a gain is not finite.

    A sample's steps are RK4_MARGIN Ts size / reach, its reach at least the least over the
    directions of the grid's samples: a sample whose size is below that least reach times the
    steps of the largest size, over RK4_MARGIN Ts, needs fewer than those for certain (beyond
    rounding). Only the others' directions are looked up (an arctangent and the table each)."""
    squared = np.empty(k1.size)  # sizes squared
    steepest, flattest = math.inf, -math.inf  # cotangents of the directions, pi/2 + atan(cot)
    largest = 0
    for i in range(k1.size):
        if not (math.isfinite(k1[i]) and math.isfinite(k2[i])):
            return -1, math.nan
        real, imag = _kept_eigenvalue(k1[i], k2[i])
        squared[i] = real * real + imag * imag
        cot = -real / imag if imag > 0.0 else math.inf  # inf: on the real axis (pi), or at rest
        steepest, flattest = min(steepest, cot), max(flattest, cot)
        if squared[i] > squared[largest]:
            largest = i
    # the least reach over the directions pi/2 + atan(cot), the table widened for rounding
    low = _bisected(angles, math.pi / 2.0 + math.atan(steepest), False) - _SPACINGS
    high = _bisected(angles, math.pi / 2.0 + math.atan(flattest), False) + 1 + _SPACINGS
    least_reach = math.inf
    for j in range(max(low, 0), min(high, reach.size)):
        least_reach = min(least_reach, reach[j])
    needed = _steps_at(k1[largest], k2[largest], Ts, angles, reach) * least_reach
    size = needed / (RK4_MARGIN * Ts) * (1.0 - _ROUNDING)  # the least that may need as many
    worst, most = 0, -1.0
    for i in range(k1.size):
        if squared[i] >= size * size:
            steps = _steps_at(k1[i], k2[i], Ts, angles, reach)
            if steps > most:
                worst, most = i, steps
    return worst, -most


@kernel_helper
def _bisected(xp: FloatArray, x: float, right: bool) -> int:
    """np.searchsorted(xp, x, "right" if right else "left") of one x in an increasing xp."""
    low, high = 0, xp.size
    while low < high:
        middle = (low + high) // 2
        if xp[middle] < x or (right and xp[middle] == x):
            low = middle + 1
        else:
            high = middle
    return low


@kernel_helper
def _interpolated(x: float, xp: FloatArray, fp: FloatArray) -> float:
    """np.interp(x, xp, fp) of one x in a strictly increasing xp, its C loop's arithmetic
    operation for operation (numba's np.interp costs over a second to compile)."""
    if x != x:
        return x
    j = _bisected(xp, x, True) - 1  # xp[j] <= x < xp[j + 1]
    if j < 0:
        return fp[0]
    if j >= xp.size - 1 or xp[j] == x:
        return fp[min(j, xp.size - 1)]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    value = slope * (x - xp[j]) + fp[j]
    if value != value:  # nan one way: the other, as numpy does
        value = slope * (x - xp[j + 1]) + fp[j + 1]
        if value != value and fp[j] == fp[j + 1]:
            value = fp[j]
    return value


def _worst_sample(k1: FloatArray, k2: FloatArray, Ts: float) -> tuple[int, float]:
    """(i, -steps) at the sample of the grid whose gains need the most RK4 steps (tabulated
    radius), the first of equals, as a scan of every sample finds it (a nan first): compiled
    on finite gains, by the definition otherwise."""
    i, minus_steps = _scan(np.asarray(k1, float), np.asarray(k2, float), Ts, *_reach_table())
    if i < 0:
        needed = rk4_steps_needed(inverse_eigenvalues(k1, k2), Ts, tabulated_stability_radius)
        minus = -needed.max(axis=0)
        i = int(np.argmin(minus))
        minus_steps = minus[i]
    return int(i), float(minus_steps)
