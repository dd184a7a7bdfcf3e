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
    def _coefficients(self) -> tuple[FloatArray, ...]:
        """The coefficients of C and of its derivatives up to the fourth, derived once: the
        build-time searches evaluate them thousands of times."""
        return tuple(self.polynomial.deriv(m).coef for m in range(5))

    def __call__(self, r: ArrayLike, derivative: int = 0) -> FloatArray:
        """d^derivative C / dr^derivative at r (zero for derivative > 4)."""
        if derivative < 0:
            raise ValueError(f"derivative must be >= 0, got {derivative}")
        coefficients = self._coefficients[derivative] if derivative < 5 else np.zeros(1)
        return _horner(np.asarray(r, dtype=float), coefficients)

    def derivatives(self, r: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """C(r), C'(r) and C''(r), the inputs of the LTV feedforward."""
        return self(r), self(r, 1), self(r, 2)


def _horner(x: FloatArray, coefficients: FloatArray) -> FloatArray:
    """numpy.polynomial.polynomial.polyval's Horner scheme, operation for operation (the same
    values to the bit), without its argument handling, which costs more than the arithmetic
    at the sizes the build-time searches evaluate (tens of points, thousands of times)."""
    value = coefficients[-1] + x * 0
    for coefficient in coefficients[-2::-1]:
        value = coefficient + value * x
    return np.asarray(value)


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
