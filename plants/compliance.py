"""Static compliance C(r) of the beam from its quasi-static solution (docs/model.md section 3).

A unit force at r = 0 accelerates the beam rigidly at a = 1/m, so the flexible part w(r) of the
deflection carries the distributed inertial load -rhoA a = -1/L:
    EI w'''' = -1/L,  w'(0) = 0,  EI w'''(0) = 1,  w''(L) = 0,  w'''(L) = 0,
and C = w minus its mean (the rigid-body motion). Integrating four times:
    C(r) = (L^3/20 - L r^2/4 + r^3/6 - r^4/(24 L)) / EI.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import Polynomial
from numpy.typing import ArrayLike, NDArray

from plants.parameters import BeamParameters

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class StaticCompliance:
    """C(r) [m/N] of one beam as a quartic in r, with its r-derivatives."""

    polynomial: Polynomial

    @functools.cached_property
    def _coefficients(self) -> tuple[tuple[float, ...], ...]:
        """The coefficients of C and of its derivatives up to the fourth (and the zero beyond),
        derived once: the build-time searches evaluate them thousands of times."""
        derived = [self.polynomial.deriv(m).coef for m in range(5)]
        return tuple(tuple(float(c) for c in coefficients) for coefficients in [*derived, [0.0]])

    @functools.cached_property
    def power_coefficients(self) -> FloatArray:
        """The coefficients of C in ascending powers of r (read-only), converted once: every
        bind of a feedforward block hands them to its kernels."""
        coefficients = np.array(self.polynomial.convert().coef, dtype=np.float64)
        coefficients.setflags(write=False)
        return coefficients

    @functools.cached_property
    def key(self) -> tuple[bytes, ...]:
        """The polynomial to the bit (coefficients, domain, window): equal keys, equal values
        everywhere, for caches of what the model gives along a trajectory."""
        polynomial = self.polynomial
        arrays = (np.asarray(a) for a in (polynomial.coef, polynomial.domain, polynomial.window))
        return tuple(part for a in arrays for part in (a.dtype.str.encode(), a.tobytes()))

    def __call__(self, r: ArrayLike, derivative: int = 0) -> FloatArray:
        """d^derivative C / dr^derivative at r (zero for derivative > 4)."""
        if derivative < 0:
            raise ValueError(f"derivative must be >= 0, got {derivative}")
        return np.asarray(_horner(_operand(r), self._coefficients[min(derivative, 5)]))

    def derivatives(self, r: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """C(r), C'(r) and C''(r), the inputs of the LTV feedforward (float64 scalars at one
        position: what is computed from them stays scalar arithmetic)."""
        x = _operand(r)
        return (
            _horner(x, self._coefficients[0]),
            _horner(x, self._coefficients[1]),
            _horner(x, self._coefficients[2]),
        )


def _operand(r: ArrayLike) -> FloatArray | np.float64:
    """r as a float array, or as a float64 scalar when it is one number: the refinements of
    the build-time searches evaluate single times, where scalar arithmetic is ten times
    cheaper than arithmetic on 0-d arrays (and the same to the bit)."""
    x = np.asarray(r, dtype=float)
    return x[()] if x.ndim == 0 else x


def _horner(x: FloatArray | np.float64, coefficients: tuple[float, ...]) -> FloatArray | np.float64:
    """numpy.polynomial.polynomial.polyval's Horner scheme, operation for operation (the same
    values to the bit), without its argument handling, which costs more than the arithmetic
    at the sizes the build-time searches evaluate (single points, thousands of times)."""
    value = coefficients[-1] + x * 0
    for coefficient in coefficients[-2::-1]:
        value = coefficient + value * x
    return value


@functools.cache
def compliance_model(params: BeamParameters) -> StaticCompliance:
    """The static compliance of the beam, from the closed-form quasi-static solution (one
    per beam: a sweep binds its blocks again for every run)."""
    L = params.L
    coefficients = np.array([L**3 / 20.0, 0.0, -L / 4.0, 1.0 / 6.0, -1.0 / (24.0 * L)])
    return StaticCompliance(Polynomial(coefficients / params.EI))


def static_compliance(params: BeamParameters, r: ArrayLike, derivative: int = 0) -> FloatArray:
    """d^derivative C / dr^derivative [m/N per m^derivative] at positions r."""
    return compliance_model(params)(r, derivative)
