"""Finite-difference plant of the damped Euler-Bernoulli beam (docs/model.md sections 1, 7.6, 9).

PDE on r in [0, L], N intervals, N + 1 nodes r_j = j h, every FD degree of freedom kept:
    rhoA y_tt + EI y_rrrr + c_d y_trrrr = 0,
guided end with the actuator force at r = 0 and free end at r = L:
    y_r(0) = 0,  (EI y_rrr + c_d y_trrr)(0) = u,  y_rr(L) = 0,  y_rrr(L) = 0.

Shear boundary condition: the Kelvin-Voigt-consistent one (docs/model.md section 7.6), in which the
force balances the whole internal shear (elastic plus viscous). The paper's EI y_rrr(0) = u would
put the derivative of u into the viscous ghost-node term (an impulse for a ZOH force) and break the
proportional damping; the modal plant is the same either way.

Discretisation: central differences, both ghost nodes at each end eliminated with the central
difference forms of the boundary conditions, lumped trapezoid mass (end weights h/2). Scaled by the
nodal mass weights the operator is symmetric, so
    M y'' + (c_d/EI) K y' + K y = b u,   M = diag(mass),   b = e_0,
with K symmetric, positive semi-definite, K 1 = 0 (rigid mode) and 1^T K = 0, 1^T b = 1: the
momentum balance 1^T M y'' = u holds exactly for every state. Second-order accurate.

The rigid motion (centimetres) dwarfs the deflection (nanometres), so time stepping carries the
rigid body separately (y_rb'' = u/m, exact ZOH) and integrates only the deflection q = y - y_rb 1,
which has zero mass-weighted mean: M q'' + D q' + K q = (b - M 1 / m) u.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from plants.parameters import BeamParameters
from plants.zoh import oscillator_zoh, rigid_zoh

_MIN_INTERVALS = 4  # the five-point slope stencils and the boundary rows of K need N >= 4
_BANDWIDTH = 2  # K and the stepper matrix are pentadiagonal


@dataclass(frozen=True)
class FDBeam:
    """FD matrices of M y'' + damping_factor K y' + K y = b u (lumped mass kept as a vector)."""

    r: np.ndarray
    mass: np.ndarray
    K: np.ndarray
    b: np.ndarray
    damping_factor: float

    @property
    def total_mass(self) -> float:
        """Sum of the nodal masses, equal to rho A L."""
        return float(self.mass.sum())

    @property
    def damping_matrix(self) -> np.ndarray:
        """Kelvin-Voigt damping matrix (c_d/EI) K: same mode shapes as K."""
        return self.damping_factor * self.K

    @property
    def K_banded(self) -> np.ndarray:
        """K in the upper banded storage of scipy.linalg.cholesky_banded, shape (3, N + 1)."""
        return upper_banded(self.K)


def _check_sample_time(Ts: float) -> None:
    """Reject a sample time that is not a finite positive number."""
    if not (np.isfinite(Ts) and Ts > 0):
        raise ValueError(f"sample time Ts must be finite and > 0, got {Ts!r}")


def _check_intervals(n_intervals: int) -> None:
    """Reject grids too coarse for the boundary stencils."""
    if int(n_intervals) != n_intervals or n_intervals < _MIN_INTERVALS:
        raise ValueError(f"n_intervals must be an integer >= {_MIN_INTERVALS}, got {n_intervals!r}")


def _stiffness_stencil(n_nodes: int) -> np.ndarray:
    """Integer matrix of h^4 y_rrrr times the nodal weights / h, ghost nodes eliminated."""
    main = np.full(n_nodes, 6.0)
    main[[0, 1, -2, -1]] = 3.0, 7.0, 5.0, 1.0
    first = np.full(n_nodes - 1, -4.0)
    first[-1] = -2.0
    second = np.ones(n_nodes - 2)
    return (
        np.diag(main)
        + np.diag(first, 1)
        + np.diag(first, -1)
        + np.diag(second, 2)
        + np.diag(second, -2)
    )


def upper_banded(matrix: np.ndarray) -> np.ndarray:
    """Upper banded storage ab[2 + i - j, j] = a[i, j] of a symmetric pentadiagonal matrix."""
    n = matrix.shape[0]
    ab = np.zeros((_BANDWIDTH + 1, n))
    for k in range(_BANDWIDTH + 1):
        ab[_BANDWIDTH - k, k:] = np.diagonal(matrix, k)
    return ab


def symmetric_banded_matvec(ab: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Product of a symmetric matrix in upper banded storage with x (reference for kernels)."""
    y = ab[-1] * x
    for k in range(1, ab.shape[0]):
        diagonal = ab[-1 - k, k:]
        y[:-k] += diagonal * x[k:]
        y[k:] += diagonal * x[:-k]
    return y


def fd_beam_matrices(params: BeamParameters, n_intervals: int) -> FDBeam:
    """Lumped mass, stiffness and input vector of the FD beam on n_intervals intervals."""
    _check_intervals(n_intervals)
    h = params.L / n_intervals
    weights = np.full(n_intervals + 1, h)
    weights[[0, -1]] = h / 2
    b = np.zeros(n_intervals + 1)
    b[0] = 1.0
    return FDBeam(
        r=np.linspace(0.0, params.L, n_intervals + 1),
        mass=params.rhoA * weights,
        K=params.EI / h**3 * _stiffness_stencil(n_intervals + 1),
        b=b,
        damping_factor=params.c_d / params.EI,
    )


@dataclass(frozen=True)
class FDModes:
    """Flexible FD modes: omega ascending, Phi^T M Phi = I, input gains Phi^T b (all > 0)."""

    r: np.ndarray
    omega: np.ndarray
    shapes: np.ndarray
    input_gain: np.ndarray
    zeta: np.ndarray


def _flexible_basis(mass: np.ndarray) -> np.ndarray:
    """M-orthonormal basis of the complement of the constant vector (Householder reflector)."""
    unit = np.sqrt(mass / mass.sum())
    v = unit.copy()
    v[0] += 1.0
    reflector_tail = np.eye(mass.size)[:, 1:] - (2.0 / (v @ v)) * np.outer(v, v[1:])
    return reflector_tail / np.sqrt(mass)[:, None]


def _flexible_eigh(
    beam: FDBeam, subset_by_index: tuple[int, int] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues omega^2 and M-normalised vectors of K restricted to the flexible subspace."""
    basis = _flexible_basis(beam.mass)
    eigenvalues, vectors = sla.eigh(basis.T @ beam.K @ basis, subset_by_index=subset_by_index)
    return eigenvalues, basis @ vectors


def modal_damping_ratios(params: BeamParameters, omega: np.ndarray) -> np.ndarray:
    """Damping ratios per mode: c_d omega/(2 EI), or the given list, its last value repeated."""
    if params.damping == "kelvin_voigt":
        return params.c_d * omega / (2.0 * params.EI)
    ratios = np.asarray(params.damping, dtype=float)
    return ratios[np.minimum(np.arange(omega.size), ratios.size - 1)]


def fd_modes(params: BeamParameters, n_intervals: int) -> FDModes:
    """All N flexible FD modes, the rigid mode split off exactly before the eigen-solve."""
    beam = fd_beam_matrices(params, n_intervals)
    eigenvalues, shapes = _flexible_eigh(beam)
    shapes = shapes * np.sign(shapes[0])
    omega = np.sqrt(eigenvalues)
    return FDModes(
        r=beam.r,
        omega=omega,
        shapes=shapes,
        input_gain=shapes.T @ beam.b,
        zeta=modal_damping_ratios(params, omega),
    )


def _derivative_weights(offsets: np.ndarray) -> np.ndarray:
    """Weights w with sum w_k p(offsets_k) = p'(0) for every polynomial p of degree < len."""
    powers = np.arange(offsets.size)
    rhs = (powers == 1).astype(float)
    return np.linalg.solve(offsets[None, :] ** powers[:, None], rhs)


def _slope_row(r_nodes: np.ndarray, j: int) -> np.ndarray:
    """Row of nodal weights for the slope at node j (five-point stencil, exact for quartics)."""
    start = min(max(j - 2, 0), r_nodes.size - 5)
    stencil = slice(start, start + 5)
    scale = r_nodes[1] - r_nodes[0]
    row = np.zeros(r_nodes.size)
    row[stencil] = _derivative_weights((r_nodes[stencil] - r_nodes[j]) / scale) / scale
    return row


def hermite_output_row(r_nodes: np.ndarray, r_p: float) -> tuple[np.ndarray, np.ndarray]:
    """Weights w, dw/dr_p with y(r_p) = w @ y_nodes: cubic Hermite, C1 in r_p (moving POI)."""
    if not r_nodes[0] <= r_p <= r_nodes[-1]:
        raise ValueError(f"r_p = {r_p!r} outside the beam [{r_nodes[0]}, {r_nodes[-1]}]")
    j = min(int(np.searchsorted(r_nodes, r_p, side="right")) - 1, r_nodes.size - 2)
    h = r_nodes[j + 1] - r_nodes[j]
    t = (r_p - r_nodes[j]) / h
    values = np.array(
        [2 * t**3 - 3 * t**2 + 1, t**3 - 2 * t**2 + t, 3 * t**2 - 2 * t**3, t**3 - t**2]
    )
    slopes = np.array(
        [(6 * t**2 - 6 * t) / h, 3 * t**2 - 4 * t + 1, (6 * t - 6 * t**2) / h, 3 * t**2 - 2 * t]
    )
    values[[1, 3]] *= h  # the slope terms of the Hermite basis carry the interval length
    rows = np.zeros((4, r_nodes.size))
    rows[0, j] = rows[2, j + 1] = 1.0
    rows[1], rows[3] = _slope_row(r_nodes, j), _slope_row(r_nodes, j + 1)
    return values @ rows, slopes @ rows


@dataclass(frozen=True)
class FDModalZOH:
    """Exact ZOH of the FD plant in its mode basis; rigid body separate (cm vs nm scales)."""

    modes: FDModes
    Ts: float
    Phi: np.ndarray
    Gamma: np.ndarray
    rigid_Phi: np.ndarray
    rigid_Gamma: np.ndarray


def fd_modal_zoh(params: BeamParameters, n_intervals: int, Ts: float) -> FDModalZOH:
    """Per-mode exact ZOH blocks of the FD deflection and of the rigid body, sample time Ts."""
    _check_sample_time(Ts)
    modes = fd_modes(params, n_intervals)
    phi, gamma = oscillator_zoh(modes.omega, modes.zeta, modes.input_gain, Ts)
    rigid_phi, rigid_gamma = rigid_zoh(params.mass, Ts)
    return FDModalZOH(modes, Ts, phi, gamma, rigid_phi, rigid_gamma)


def cn_frequency_error(omega: float | np.ndarray, h: float) -> float | np.ndarray:
    """Relative frequency error 1 - 2 arctan(omega h/2)/(omega h) of Crank-Nicolson (undamped)."""
    x = np.asarray(omega) * h
    return 1.0 - 2.0 * np.arctan(x / 2.0) / x


def cn_substeps_needed(omega: float, Ts: float, max_frequency_error: float) -> int:
    """Fewest CN substeps per sample Ts keeping the frequency error of omega within the bound."""
    if not 0.0 < max_frequency_error < 1.0:
        raise ValueError(f"max_frequency_error must be in (0, 1), got {max_frequency_error!r}")
    from scipy.optimize import brentq  # here: its import costs ~0.3 s of every build

    x_max = brentq(lambda x: cn_frequency_error(x, 1.0) - max_frequency_error, 1e-12, 1e6)
    return max(1, math.ceil(omega * Ts / x_max))


@dataclass(frozen=True)
class FDStepper:
    """Banded data of the CN (Newmark average acceleration) deflection stepper, for kernels."""

    # Per substep h, force u held: S dv = h (f u - K (q + (damping_factor + h/2) v)),
    # q += h v + h dv / 2, v += dv, S = M + (damping_factor h/2 + h^2/4) K (S_factor: its upper
    # banded Cholesky factor, cho_solve_banded form). f = b - M 1 / m keeps 1^T M q = 0 in exact
    # arithmetic; rounding leaks momentum at the 1e-16 level per substep, which would integrate
    # into a drift of q growing linearly in time, so each sample ends by removing the
    # mass-weighted mean of q and v (the rigid motion, carried exactly apart).
    # The rigid body [y_rb, y_rb'] advances once per sample with the exact ZOH rigid_Phi, Gamma.

    r: np.ndarray
    Ts: float
    substeps: int
    h: float
    damping_factor: float
    K_banded: np.ndarray
    S_factor: np.ndarray
    f: np.ndarray
    mass: np.ndarray
    rigid_Phi: np.ndarray
    rigid_Gamma: np.ndarray


def _warn_if_coarse(omega_1: float, Ts: float, substeps: int, max_frequency_error: float) -> None:
    """Warn when the lowest mode's CN frequency error exceeds the bound, naming the fix."""
    error = cn_frequency_error(omega_1, Ts / substeps)
    if error > max_frequency_error:
        needed = cn_substeps_needed(omega_1, Ts, max_frequency_error)
        warnings.warn(
            f"CN stepper: omega_1 = {omega_1:.4g} rad/s with {substeps} substep(s) of "
            f"Ts = {Ts:g} s is {error:.2e} off in frequency (> {max_frequency_error:g}); "
            f"use substeps >= {needed}",
            stacklevel=3,
        )


def fd_cn_stepper(
    params: BeamParameters,
    n_intervals: int,
    Ts: float,
    substeps: int = 1,
    max_frequency_error: float = 1e-3,
) -> FDStepper:
    """Factorise the CN deflection stepper once (Kelvin-Voigt damping, the PDE's own)."""
    if params.damping != "kelvin_voigt":
        raise ValueError(
            "the FD stepper integrates the PDE, whose damping is Kelvin-Voigt; use fd_modal_zoh "
            f"for modal damping ratios {params.damping!r}"
        )
    _check_sample_time(Ts)
    if int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
    beam = fd_beam_matrices(params, n_intervals)
    eigenvalues, _ = _flexible_eigh(beam, subset_by_index=(0, 0))
    _warn_if_coarse(math.sqrt(eigenvalues[0]), Ts, substeps, max_frequency_error)
    h = Ts / substeps
    K_banded = beam.K_banded
    S_banded = (beam.damping_factor * h / 2 + h**2 / 4) * K_banded
    S_banded[-1] += beam.mass
    rigid_phi, rigid_gamma = rigid_zoh(beam.total_mass, Ts)
    return FDStepper(
        r=beam.r,
        Ts=Ts,
        substeps=int(substeps),
        h=h,
        damping_factor=beam.damping_factor,
        K_banded=K_banded,
        S_factor=sla.cholesky_banded(S_banded),
        f=beam.b - beam.mass / beam.total_mass,
        mass=beam.mass,
        rigid_Phi=rigid_phi,
        rigid_Gamma=rigid_gamma,
    )


def fd_cn_step(
    stepper: FDStepper, rigid: np.ndarray, q: np.ndarray, v: np.ndarray, u: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One sample Ts under a held force u: new [y_rb, y_rb'], deflection q and its rate v."""
    h, lag = stepper.h, stepper.damping_factor + stepper.h / 2
    for _ in range(stepper.substeps):
        rhs = h * (stepper.f * u - symmetric_banded_matvec(stepper.K_banded, q + lag * v))
        dv = sla.cho_solve_banded((stepper.S_factor, False), rhs)
        q = q + h * v + (h / 2) * dv
        v = v + dv
    q, v = (w - (stepper.mass @ w) / stepper.mass.sum() for w in (q, v))
    return stepper.rigid_Phi @ rigid + stepper.rigid_Gamma * u, q, v
