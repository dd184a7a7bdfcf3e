"""Stability and margins of the sampled loop C(z) P(z, r_p) with the POI frozen at r_p.

The plant (the modal model of plants.lti) is ZOH-discretised at Ts, the controller is a discrete
state space (controllers.pid.tustin). Stability comes from the eigenvalues of the discrete closed
loop (negative feedback of y on e = y_d - y); margins from L(e^{j w Ts}) on a dense grid up to
Nyquist, each crossing refined by scipy's brentq, the modulus minimum by Brent's bounded search
(controllers.search). Conventions follow python-control: the gain
margin is the one nearest to 1 (in log) over the -180 deg crossings, the phase margin the smallest
in magnitude over the unit-gain crossings, the modulus margin min |1 + L|.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from controllers.pid import DiscreteStateSpace
from controllers.search import bounded_minimum
from plants.lti import output_matrix
from plants.modes import beam_modes
from plants.parameters import BeamParameters
from plants.zoh import oscillator_zoh, rigid_zoh

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]
Loop = Callable[[FloatArray], ComplexArray]
_XTOL = 1e-10  # rad/s, crossing frequencies


@dataclass(frozen=True)
class LoopMargins:
    """Margins of the loop at one frozen r_p; frequencies in Hz, inf where no crossing exists."""

    r_p: float
    stable: bool
    spectral_radius: float
    gain_margin: float
    gain_margin_hz: float
    phase_margin_deg: float
    crossover_hz: float
    modulus_margin: float
    modulus_margin_hz: float


def discrete_plants(
    params: BeamParameters, n_modes: int, positions: Iterable[float], Ts: float
) -> list[DiscreteStateSpace]:
    """Exact ZOH discretisations at Ts of the frozen-POI modal plants u -> y(r_p), one per r_p.

    Only the output row depends on r_p, so A and B are discretised once, mode by mode as the
    modal_beam block does (one expm of the whole state matrix loses the stiff modes' precision
    and costs O(n^3)).
    """
    r = [float(value) for value in positions]
    if not r:
        return []
    modes = beam_modes(params, n_modes)
    Phi, Gamma = oscillator_zoh(modes.omega, modes.zeta, modes.omega**2, Ts)
    rigid_Phi, rigid_Gamma = rigid_zoh(params.mass, Ts)
    A = scipy.linalg.block_diag(rigid_Phi, *Phi)
    B = np.concatenate([rigid_Gamma, Gamma.ravel()])[:, None]
    C, D = output_matrix(modes, np.array(r)), np.zeros((1, 1))
    return [DiscreteStateSpace(A, B, C[i : i + 1], D) for i in range(len(r))]


def closed_loop_matrix(plant: DiscreteStateSpace, controller: DiscreteStateSpace) -> FloatArray:
    """State matrix of the loop u = K(y_d - y) on [plant state, controller state] (D_plant = 0)."""
    if np.any(plant.D != 0.0):
        raise ValueError("the sampled plant must be strictly proper (ZOH of a strictly proper P)")
    Ap, Bp, Cp = plant.A, plant.B, plant.C
    Ak, Bk, Ck, Dk = controller
    return np.block([[Ap - Bp @ Dk @ Cp, Bp @ Ck], [-Bk @ Cp, Ak]])


def spectral_radius(plant: DiscreteStateSpace, controller: DiscreteStateSpace) -> float:
    """Largest |eigenvalue| of the sampled closed loop: stable when below 1."""
    return float(np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(plant, controller)))))


def _response(system: DiscreteStateSpace, z: ComplexArray) -> ComplexArray:
    """SISO C (zI - A)^-1 B + D at the points z, by batched solves."""
    eye = np.eye(system.A.shape[0])
    resolvent = np.linalg.solve(z[:, None, None] * eye - system.A, system.B[None, :, :])
    return (system.C[None, :, :] @ resolvent)[:, 0, 0] + system.D[0, 0]


def loop_response(
    plant: DiscreteStateSpace, controller: DiscreteStateSpace, omega: FloatArray, Ts: float
) -> ComplexArray:
    """L(e^{j omega Ts}) = C(z) P(z) at angular frequencies omega [rad/s]."""
    z = np.exp(1j * np.asarray(omega, dtype=float) * Ts)
    return _response(controller, z) * _response(plant, z)


def _roots(f: Callable[[float], float], omega: FloatArray, values: FloatArray) -> FloatArray:
    """Every root of f between grid points where its sampled values change sign (brentq)."""
    from scipy.optimize import brentq  # here: its import costs ~0.3 s of every PID's build

    crossings = np.flatnonzero(np.sign(values[:-1]) * np.sign(values[1:]) < 0.0)
    return np.array([brentq(f, omega[i], omega[i + 1], xtol=_XTOL) for i in crossings])


def gain_margin(loop: Loop, omega: FloatArray, values: ComplexArray) -> tuple[float, float]:
    """(margin, omega) at the -180 deg crossing with 1/|L| nearest 1 in log, or (inf, inf)."""
    candidates = _roots(lambda w: float(loop(np.array([w]))[0].imag), omega, values.imag)
    at_candidates = loop(candidates) if candidates.size else np.empty(0, complex)
    negative = at_candidates.real < 0.0
    if not negative.any():
        return math.inf, math.inf
    margins = 1.0 / np.abs(at_candidates[negative])
    best = int(np.argmin(np.abs(np.log(margins))))
    return float(margins[best]), float(candidates[negative][best])


def phase_margin(loop: Loop, omega: FloatArray, values: ComplexArray) -> tuple[float, float]:
    """(degrees, omega) of the unit-gain crossing with the smallest |phase margin|."""
    crossings = _roots(
        lambda w: math.log(abs(loop(np.array([w]))[0])), omega, np.log(np.abs(values))
    )
    if crossings.size == 0:
        return math.inf, math.inf
    margins = np.remainder(np.degrees(np.angle(loop(crossings))), 360.0) - 180.0
    best = int(np.argmin(np.abs(margins)))
    return float(margins[best]), float(crossings[best])


def modulus_margin(loop: Loop, omega: FloatArray, values: ComplexArray) -> tuple[float, float]:
    """(min |1 + L|, omega) from the grid minimum refined between its neighbours."""
    distance = np.abs(1.0 + values)
    i = int(np.argmin(distance))
    lo, hi = omega[max(i - 1, 0)], omega[min(i + 1, omega.size - 1)]
    x, fun = bounded_minimum(lambda w: float(np.abs(1.0 + loop(np.array([w])))[0]), lo, hi, _XTOL)
    if fun < distance[i]:
        return fun, x
    return float(distance[i]), float(omega[i])


def frequency_grid(Ts: float, f_min_hz: float = 0.1, n_points: int = 6000) -> FloatArray:
    """Log-spaced angular frequencies from f_min_hz up to Nyquist pi/Ts [rad/s]."""
    return np.logspace(math.log10(2.0 * math.pi * f_min_hz), math.log10(math.pi / Ts), n_points)


def margins_at(
    plant: DiscreteStateSpace,
    controller: DiscreteStateSpace,
    Ts: float,
    r_p: float,
    omega: FloatArray,
) -> LoopMargins:
    """Stability and margins of one sampled loop (r_p only labels the result)."""
    radius = spectral_radius(plant, controller)

    def loop(w: FloatArray) -> ComplexArray:
        """L at angular frequencies w."""
        return loop_response(plant, controller, w, Ts)

    values = loop(omega)
    hz = 1.0 / (2.0 * math.pi)
    gm, w_gm = gain_margin(loop, omega, values)
    pm, w_pm = phase_margin(loop, omega, values)
    mm, w_mm = modulus_margin(loop, omega, values)
    return LoopMargins(r_p, radius < 1.0, radius, gm, w_gm * hz, pm, w_pm * hz, mm, w_mm * hz)


def unstable_positions(
    params: BeamParameters,
    controller: DiscreteStateSpace,
    Ts: float,
    positions: Iterable[float],
    n_modes: int = 5,
) -> list[float]:
    """The r_p values whose frozen sampled closed loop has an eigenvalue on or outside |z| = 1.

    Remembered for the last inputs seen: every build of a diagram checks its loop, and the
    runs of a sweep mostly repeat the plant and controller (2-3 ms per build)."""
    matrices = tuple((m.shape, np.ascontiguousarray(m, dtype=float).tobytes()) for m in controller)
    r = tuple(float(value) for value in positions)
    return list(_unstable_positions(params, matrices, float(Ts), r, int(n_modes)))


@functools.lru_cache(maxsize=32)
def _unstable_positions(
    params: BeamParameters,
    matrices: tuple[tuple[tuple[int, ...], bytes], ...],
    Ts: float,
    r: tuple[float, ...],
    n_modes: int,
) -> tuple[float, ...]:
    controller = DiscreteStateSpace(
        *(np.frombuffer(data).reshape(shape) for shape, data in matrices)
    )
    plants = discrete_plants(params, n_modes, r, Ts)
    return tuple(
        r_p
        for r_p, plant in zip(r, plants, strict=True)
        if spectral_radius(plant, controller) >= 1.0
    )
