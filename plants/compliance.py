"""Static compliance C(r) of the beam from its quasi-static solution (docs/model.md section 3).

A unit force at r = 0 accelerates the beam rigidly at a = 1/m, so the flexible part w(r) of the
deflection carries the distributed inertial load -rhoA a = -1/L:
    EI w'''' = -1/L,  w'(0) = 0,  EI w'''(0) = 1,  w''(L) = 0,  w'''(L) = 0,
and C = w minus its mean (the rigid-body motion). Integrating four times:
    C(r) = (L^3/20 - L r^2/4 + r^3/6 - r^4/(24 L)) / EI.
"""

from __future__ import annotations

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

    def __call__(self, r: ArrayLike, derivative: int = 0) -> FloatArray:
        """d^derivative C / dr^derivative at r (zero for derivative > 4)."""
        if derivative < 0:
            raise ValueError(f"derivative must be >= 0, got {derivative}")
        return np.asarray(self.polynomial.deriv(derivative)(np.asarray(r, dtype=float)))

    def derivatives(self, r: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """C(r), C'(r) and C''(r), the inputs of the LTV feedforward."""
        return self(r), self(r, 1), self(r, 2)


def compliance_model(params: BeamParameters) -> StaticCompliance:
    """The static compliance of the beam, from the closed-form quasi-static solution."""
    L = params.L
    coefficients = np.array([L**3 / 20.0, 0.0, -L / 4.0, 1.0 / 6.0, -1.0 / (24.0 * L)])
    return StaticCompliance(Polynomial(coefficients / params.EI))


def static_compliance(params: BeamParameters, r: ArrayLike, derivative: int = 0) -> FloatArray:
    """d^derivative C / dr^derivative [m/N per m^derivative] at positions r."""
    return compliance_model(params)(r, derivative)
