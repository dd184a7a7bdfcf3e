"""Analytic modes of the guided-free beam (docs/model.md section 2), stable for many modes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from plants.parameters import BeamParameters

FloatArray = NDArray[np.float64]


def characteristic(x: float) -> float:
    """tan(x) + tanh(x) times cos(x): zero at the modal beta L, free of poles and overflow."""
    return float(np.sin(x) + np.cos(x) * np.tanh(x))


def modal_wavenumbers(params: BeamParameters, n_modes: int) -> FloatArray:
    """beta_i [1/m] of the first n_modes flexible modes, one root per branch of tan."""
    if n_modes < 0:
        raise ValueError(f"n_modes must be >= 0, got {n_modes}")
    return characteristic_roots(n_modes) / params.L


NEWTON_STEPS = 30  # at most; from the asymptote, 2-6 steps reach rounding


def characteristic_roots(n: int) -> FloatArray:
    """The first n roots x_i of characteristic, x_i in ((i - 1/2) pi, i pi), by Newton's method
    from the asymptote x = (i - 1/4) pi (tan x = -1 = -tanh x), all at once. Here rather than
    scipy's brentq because importing scipy.optimize costs ~0.3 s of every build of a beam."""
    i = np.arange(1, n + 1, dtype=float)
    x = (i - 0.25) * np.pi
    for _ in range(NEWTON_STEPS):
        sin, cos, tanh = np.sin(x), np.cos(x), np.tanh(x)
        step = (sin + cos * tanh) / (cos - sin * tanh + cos * (1.0 - tanh * tanh))
        x = x - step
        if np.all(np.abs(step) <= 4.0 * np.finfo(float).eps * x):
            break
    if not np.all(((i - 0.5) * np.pi < x) & (x < i * np.pi)):  # a root of another branch
        raise ArithmeticError(f"Newton's method left the bracket of a root among the first {n}")
    return x


def modal_damping(params: BeamParameters, omega: FloatArray) -> FloatArray:
    """Damping ratio per mode: Kelvin-Voigt c_d omega / (2 EI), or the user's list."""
    if params.damping == "kelvin_voigt":
        return params.c_d * omega / (2.0 * params.EI)
    ratios = np.asarray(params.damping, dtype=float)
    if ratios.size < omega.size:
        raise ValueError(f"{omega.size} modes need {omega.size} damping ratios, got {ratios.size}")
    return ratios[: omega.size]


def _sech(x: FloatArray) -> FloatArray:
    """1/cosh(x) for x >= 0 without overflow."""
    return 2.0 * np.exp(-x) / (1.0 + np.exp(-2.0 * x))


def _hyperbolic_ratio(s: FloatArray, x: FloatArray, odd: bool) -> FloatArray:
    """cosh(s)/cosh(x) (or sinh(s)/cosh(x) if odd) for 0 <= s <= x, without overflow."""
    sign = -1.0 if odd else 1.0
    return (np.exp(s - x) + sign * np.exp(-s - x)) / (1.0 + np.exp(-2.0 * x))


def _trig_derivative(s: FloatArray, order: int) -> FloatArray:
    """order-th derivative of cos evaluated at s."""
    return np.cos(s + order * np.pi / 2.0)


@dataclass(frozen=True)
class BeamModes:
    """The first flexible modes of one beam: frequencies, damping and mass-normalised shapes."""

    params: BeamParameters
    beta: FloatArray
    omega: FloatArray
    zeta: FloatArray
    k: FloatArray

    @property
    def n_modes(self) -> int:
        """Number of flexible modes held."""
        return int(self.beta.size)

    def _positions(self, r: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Checked positions r and, broadcast per mode, s = beta r and x = beta L."""
        r = np.asarray(r, dtype=float)
        tol = 1e-12 * self.params.L
        if np.any((r < -tol) | (r > self.params.L + tol)):
            raise ValueError(f"positions must lie on the beam [0, {self.params.L}] m")
        r = np.clip(r, 0.0, self.params.L)
        beta = self.beta.reshape(-1, *([1] * r.ndim))
        return r, beta * r, beta * self.params.L

    def shape_derivative(self, r: ArrayLike, order: int) -> FloatArray:
        """d^order phi_i / dr^order at r, shape (n_modes, *r.shape), for Hermite and chain rule."""
        if order < 0:
            raise ValueError(f"derivative order must be >= 0, got {order}")
        _, s, x = self._positions(r)
        hyperbolic = _hyperbolic_ratio(s, x, odd=order % 2 == 1)
        trig = _trig_derivative(s, order) / np.cos(x)
        scale = (self.k * self.beta**order).reshape(x.shape)
        return scale * (hyperbolic + trig)

    def shape(self, r: ArrayLike) -> FloatArray:
        """Mass-normalised mode shapes phi_i(r), shape (n_modes, *r.shape)."""
        return self.shape_derivative(r, 0)

    def compliance(self, r: ArrayLike, order: int = 0) -> FloatArray:
        """Modal compliances c_i(r) = phi_i(0) phi_i(r) / omega_i^2 [m/N], or their r-derivative."""
        gain = (self.shape(0.0) / self.omega**2).reshape(-1, *([1] * np.ndim(r)))
        return gain * self.shape_derivative(r, order)

    def compliance_derivatives(self, r: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """d c_i/dr and d^2 c_i/dr^2 at r, for the chain rule along a moving POI."""
        return self.compliance(r, 1), self.compliance(r, 2)


def beam_modes(params: BeamParameters, n_modes: int) -> BeamModes:
    """The first n_modes flexible modes of the beam, normalised so that rhoA int phi^2 = 1."""
    beta = modal_wavenumbers(params, n_modes)
    omega = beta**2 * np.sqrt(params.EI / params.rhoA)
    x = beta * params.L
    # int_0^L phi^2 = k^2 L (sech^2 x + sec^2 x) / 2 when tan x + tanh x = 0.
    k = np.sqrt(2.0 / (params.mass * (_sech(x) ** 2 + 1.0 / np.cos(x) ** 2)))
    return BeamModes(params, beta, omega, modal_damping(params, omega), k)
