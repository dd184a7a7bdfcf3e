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
from functools import cache, lru_cache
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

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
    units = directions / np.abs(directions)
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
    size = np.abs(kept)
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
    lam = inverse_eigenvalues(*gains)
    needed = rk4_steps_needed(lam, Ts)
    worst = int(np.argmax(needed))
    return Stiffness(t_worst, complex(lam[worst]), float(needed[worst]))


def _most_steps_at(k1: float, k2: float, Ts: float) -> float:
    """rk4_steps_needed(inverse_eigenvalues(k1, k2), Ts, tabulated_stability_radius).max() at
    one time, to the bit (nan when either eigenvalue's is): the same operations on scalars, for
    the refinement, which evaluates single times, where array calls cost more than arithmetic."""
    half = float(k1) / 2.0
    root = complex(np.sqrt(half * half + float(k2) + 0j))
    plus = _steps_tabulated(half + root, Ts)
    if root.real == 0.0:  # conjugate eigenvalues (or a double one): the same steps
        return plus
    minus = _steps_tabulated(half - root, Ts)
    return plus if plus >= minus or plus != plus else minus


def _steps_tabulated(eigenvalue: complex, Ts: float) -> float:
    """rk4_steps_needed of one eigenvalue with the tabulated radius, in scalar arithmetic (the
    sign of a zero real part, where Python's min and np.minimum differ, changes no step)."""
    kept = min(eigenvalue.real, 0.0) + 1j * eigenvalue.imag
    size = float(np.abs(kept))
    direction = kept if size > 0.0 else -1.0 + 0j
    reach = _tabulated_reach(abs(float(np.arctan2(direction.imag, direction.real))))
    return RK4_MARGIN * Ts * size / reach


@lru_cache(maxsize=4)
def _tabulated_reach(angle: float) -> float:
    """tabulated_stability_radius of a direction at `angle` from the positive real axis (kept
    for the next call: a conjugate eigenvalue, or a real one, asks for the same angle)."""
    return float(np.interp(angle, *_reach_table()))


def _worst_sample(k1: FloatArray, k2: FloatArray, Ts: float) -> tuple[int, float]:
    """(i, -steps) at the sample of the grid whose gains need the most RK4 steps (tabulated
    radius), the first of equals, as a scan of every sample finds it: the same arithmetic, on
    the samples that _may_be_worst leaves."""
    scanned = _may_be_worst(k1, k2)
    lam = inverse_eigenvalues(k1[scanned], k2[scanned])
    minus_steps = -rk4_steps_needed(lam, Ts, tabulated_stability_radius).max(axis=0)
    j = int(np.argmin(minus_steps))
    return int(scanned[j]), float(minus_steps[j])


_ROUNDING = 1e-9  # relative slack of the estimates below for their rounding: far above it
_SPACINGS = 2  # table spacings added on each side of a range of directions, for rounding


def _may_be_worst(k1: FloatArray, k2: FloatArray) -> NDArray[np.intp]:
    """The samples, in order, whose steps may be the most: all but those that need fewer than
    another one for certain (all when a gain is not finite or a size overflows).

    A sample's steps are RK4_MARGIN Ts size / reach: size = |lambda| of its larger eigenvalue
    with the positive real part dropped, reach the tabulated radius in its direction, which
    lies between the least and the largest reach over the directions of the grid's samples. A
    sample whose size over the least reach is below the largest size over the largest reach is
    not the worst; of the others, whose reach is looked up, the worst is within rounding of the
    largest estimate.
    """
    half = k1 / 2.0
    discriminant = half * half + k2
    root = np.sqrt(np.abs(discriminant))
    complex_ = discriminant < 0.0  # lambda = half +- i root, else half +- root (the lesser)
    kept = np.minimum(np.where(complex_, half, half - root), 0.0)
    squared = kept * kept - np.where(complex_, discriminant, 0.0)  # size^2
    largest = squared.max()
    if not np.isfinite(largest):
        return np.arange(squared.size)
    # the direction pi/2 + atan(-Re / Im): pi (cot = inf) on the real axis and at rest
    cot = np.divide(-kept, root, out=np.full(squared.shape, np.inf), where=complex_)
    reach_range = _reach_range(float(cot.min()), float(cot.max()))
    candidates = np.flatnonzero(squared >= largest * (reach_range * (1.0 - _ROUNDING)) ** 2)
    kept, size = kept[candidates], np.sqrt(squared[candidates])
    imag = np.where(complex_[candidates], root[candidates], 0.0)
    direction = np.where(size > 0.0, np.abs(np.arctan2(imag, kept)), np.pi)
    estimate = size / np.interp(direction, *_reach_table())
    return candidates[estimate >= estimate.max() * (1.0 - _ROUNDING)]


def _reach_range(steepest: float, flattest: float) -> float:
    """The least over the largest tabulated reach over the directions pi/2 + atan(cot) of the
    cotangents from the steepest to the flattest."""
    angles, reach = _reach_table()
    low = np.searchsorted(angles, np.pi / 2.0 + np.arctan(steepest)) - _SPACINGS
    high = np.searchsorted(angles, np.pi / 2.0 + np.arctan(flattest)) + 1 + _SPACINGS
    spanned = reach[max(int(low), 0) : int(high)]
    return float(spanned.min() / spanned.max())
