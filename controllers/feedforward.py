"""Feedforward laws of docs/model.md section 4 and their feasibility checks (section 5).

The per-sample parts are numba kernels on scalars: the static compliance from its coefficient array,
the reference from a setpoint phase table (controllers.setpoint.phase_state), the POI from an njit
evaluator poi(t, poi_params) -> (r_p, r_p', r_p'') (controllers.poi). The LTV inverses are 2-state
ODEs x' = f(t, x) driven by y_d'', integrated by fixed-step RK4 with substeps per sample
(docs/model.md section 6b), as many as their stiffness along the trajectory needs (stiffest_point);
the numbers they read at a stage time are in one LTVInverse namedtuple, which kernels can also build
from their parameter arrays, and their functions are built around the POI evaluator (ltv_functions;
the module-level ltv_* are those of the paper's cosine POI). Being closures, these compile once per
process; inside a diagram they are part of its cached loop.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import cache
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import brentq, minimize_scalar

from controllers.poi import OMEGA, R0, PoiEvaluator, chain_rule, poi_cosine_at, poi_position
from controllers.setpoint import PhaseTable, phase_state
from plants.compliance import StaticCompliance, compliance_model
from plants.modes import beam_modes
from plants.parameters import BeamParameters

FloatArray = NDArray[np.float64]
Trajectory = Callable[[FloatArray], FloatArray]

COMPLIANCE_INVERSE = 0  # eq. 6: exact inverse of 1/(m p^2) + C(t), state [u, u']
RESONANT = 1  # eq. 7-15, corrected k1, state [v, v']
RESONANT_PRINTED_K1 = 2  # the paper's printed k1 (docs/model.md section 7.3), for comparison
_REFINE_XATOL = 1e-12


def compliance_coefficients(model: StaticCompliance) -> FloatArray:
    """Coefficients of C(r) in ascending powers of r, for eval_compliance in kernels."""
    return np.ascontiguousarray(model.polynomial.convert().coef, dtype=np.float64)


@numba.njit(cache=True, error_model="numpy")
def eval_compliance(coeffs: FloatArray, r: float) -> tuple[float, float, float]:
    """C(r), C_r(r), C_rr(r) of the polynomial with ascending coefficients (Horner)."""
    c, c_r, c_rr = 0.0, 0.0, 0.0
    for k in range(coeffs.shape[0] - 1, -1, -1):
        c_rr = c_rr * r + 2.0 * c_r
        c_r = c_r * r + c
        c = c * r + coeffs[k]
    return c, c_r, c_rr


@numba.njit(cache=True, error_model="numpy")
def acceleration_feedforward(m: float, a: float) -> float:
    """Rigid-body feedforward u = m a_d."""
    return m * a


@numba.njit(cache=True, error_model="numpy")
def snap_feedforward(m: float, a: float, s: float, C: float) -> float:
    """Snap feedforward u = m a_d - m^2 C s_d: LTI with C = C0, LTV with C = C(t)."""
    return m * a - m * m * C * s


@numba.njit(cache=True, error_model="numpy")
def compliance_inverse_gains(C: float, Cd: float, Cdd: float, m: float) -> tuple[float, float]:
    """k1, k2 of eq. 6 written as u'' = k1 u' + k2 u + y_d''/C: -2 C'/C and -(1 + m C'')/(m C)."""
    return -(2.0 * Cd / C), -((1.0 + m * Cdd) / (m * C))


@numba.njit(cache=True, error_model="numpy")
def compliance_inverse_rhs(
    u: float, ud: float, ydd: float, C: float, Cd: float, Cdd: float, m: float
) -> tuple[float, float]:
    """(u', u'') of eq. 6, the exact inverse of 1/(m p^2) + C(t), driven by y_d''."""
    k1, k2 = compliance_inverse_gains(C, Cd, Cdd, m)
    return ud, k1 * ud + k2 * u + ydd / C


@numba.njit(cache=True, error_model="numpy")
def resonant_gains(
    C: float,
    Cd: float,
    Cdd: float,
    m: float,
    omega_s: float,
    zeta_s: float,
    printed_k1: bool = False,
) -> tuple[float, float, float]:
    """k1, k2, k3 of v'' = k1 v' + k2 v + k3 y_d'', D = 1 + omega_s^2 m C (docs/model.md 4.5)."""
    D = 1.0 + omega_s * omega_s * m * C
    damping = 1.0 if printed_k1 else zeta_s
    k1 = -2.0 * omega_s * (damping + omega_s * m * Cd) / D
    k2 = -omega_s * omega_s * (1.0 + m * Cdd) / D
    return k1, k2, omega_s * omega_s * m / D


@numba.njit(cache=True, error_model="numpy")
def resonant_rhs(
    v: float,
    vd: float,
    ydd: float,
    C: float,
    Cd: float,
    Cdd: float,
    m: float,
    omega_s: float,
    zeta_s: float,
    printed_k1: bool = False,
) -> tuple[float, float]:
    """(v', v'') = A(t) x + B(t) y_d'' of the resonant LTV inverse (eq. 15), x = [v, v']."""
    k1, k2, k3 = resonant_gains(C, Cd, Cdd, m, omega_s, zeta_s, printed_k1)
    return vd, k2 * v + k1 * vd + k3 * ydd


@numba.njit(cache=True, error_model="numpy")
def resonant_output(
    v: float,
    vd: float,
    ydd: float,
    C: float,
    Cd: float,
    Cdd: float,
    m: float,
    omega_s: float,
    zeta_s: float,
    printed_k1: bool = False,
) -> float:
    """u = C(t) x + D(t) y_d'' of eq. 15: C = [1 + k2/w^2, k1/w^2 + 2 zeta/w], D = k3/w^2."""
    k1, k2, k3 = resonant_gains(C, Cd, Cdd, m, omega_s, zeta_s, printed_k1)
    w2 = omega_s * omega_s
    return (1.0 + k2 / w2) * v + (k1 / w2 + 2.0 * zeta_s / omega_s) * vd + (k3 / w2) * ydd


class LTVInverse(NamedTuple):
    """What an LTV inverse ODE reads at any time: law, constants, C(r), POI and setpoint tables."""

    law: int
    mass: float
    omega_s: float
    zeta_s: float
    compliance: FloatArray
    poi_params: FloatArray
    phase_times: FloatArray
    phase_states: FloatArray
    phase_snaps: FloatArray


def make_ltv_inverse(
    law: int,
    params: BeamParameters,
    phase_table: PhaseTable,
    omega_s: float | None = None,
    zeta_s: float = 0.15,
    poi_params: ArrayLike = (R0, OMEGA),
) -> LTVInverse:
    """The LTVInverse of one law for a beam, a setpoint phase table and POI parameters.

    Defaults: omega_s the beam's first mode, poi_params [r0, w] of the paper's cosine POI.
    """
    if law not in (COMPLIANCE_INVERSE, RESONANT, RESONANT_PRINTED_K1):
        raise ValueError(f"unknown LTV feedforward law {law!r}")
    if omega_s is None:
        omega_s = float(beam_modes(params, 1).omega[0])
    times, states, snaps = (np.array(a, dtype=np.float64, order="C") for a in phase_table)
    return LTVInverse(
        int(law),
        params.mass,
        float(omega_s),
        float(zeta_s),
        compliance_coefficients(compliance_model(params)),
        np.array(poi_params, dtype=np.float64).ravel(),
        times,
        states,
        snaps,
    )


class LTVFunctions(NamedTuple):
    """The njit functions of the LTV inverses, built around one POI evaluator (ltv_functions)."""

    signals: Callable[[LTVInverse, float], tuple[float, float, float, float]]
    derivative: Callable[[LTVInverse, float, float, float], tuple[float, float]]
    output: Callable[[LTVInverse, float, FloatArray], float]
    rk4_step: Callable[[LTVInverse, FloatArray, float, float, int], None]
    samples: Callable[[LTVInverse, float, float, int, int], FloatArray]


@cache
def ltv_functions(poi: PoiEvaluator) -> LTVFunctions:
    """The LTV inverse's signals, derivative, output, RK4 step and sample loop for one POI.

    They call `poi` as a constant, which a diagram's loop compiles in (and can cache); a
    function passed as an argument would be a run-time pointer, which numba cannot cache.
    """

    @numba.njit(error_model="numpy")
    def signals(inv: LTVInverse, t: float) -> tuple[float, float, float, float]:
        """y_d''(t), C(t), C'(t), C''(t): reference and compliance along the POI at time t."""
        ydd = phase_state(t, inv.phase_times, inv.phase_states, inv.phase_snaps)[2]
        r, rd, rdd = poi(t, inv.poi_params)
        C, C_r, C_rr = eval_compliance(inv.compliance, r)
        Cd, Cdd = chain_rule(C_r, C_rr, rd, rdd)
        return ydd, C, Cd, Cdd

    @numba.njit(error_model="numpy")
    def rates(
        inv: LTVInverse, signal: tuple[float, float, float, float], x0: float, x1: float
    ) -> tuple[float, float]:
        """x' of the law's 2-state LTV inverse in state (x0, x1), given signals() at that time."""
        ydd, C, Cd, Cdd = signal
        if inv.law == COMPLIANCE_INVERSE:
            return compliance_inverse_rhs(x0, x1, ydd, C, Cd, Cdd, inv.mass)
        printed = inv.law == RESONANT_PRINTED_K1
        return resonant_rhs(x0, x1, ydd, C, Cd, Cdd, inv.mass, inv.omega_s, inv.zeta_s, printed)

    @numba.njit(error_model="numpy")
    def derivative(inv: LTVInverse, t: float, x0: float, x1: float) -> tuple[float, float]:
        """x' of the law's 2-state LTV inverse at time t and state (x0, x1)."""
        return rates(inv, signals(inv, t), x0, x1)

    @numba.njit(error_model="numpy")
    def output(inv: LTVInverse, t: float, x: FloatArray) -> float:
        """The feedforward force u(t) from the inverse's state x at time t."""
        if inv.law == COMPLIANCE_INVERSE:
            return x[0]
        ydd, C, Cd, Cdd = signals(inv, t)
        printed = inv.law == RESONANT_PRINTED_K1
        w, z = inv.omega_s, inv.zeta_s
        return resonant_output(x[0], x[1], ydd, C, Cd, Cdd, inv.mass, w, z, printed)

    @numba.njit(error_model="numpy")
    def rk4_step(inv: LTVInverse, x: FloatArray, t: float, Ts: float, substeps: int) -> None:
        """Advance the state x in place from t to t + Ts by `substeps` classical RK4 steps.

        The signals are evaluated once per distinct stage time (start, middle, end of a step;
        one step's end is the next one's start): 2 substeps + 1 evaluations instead of 4.
        """
        h = Ts / substeps
        x0, x1 = x[0], x[1]
        start = signals(inv, t)
        for i in range(substeps):
            ti = t + i * h
            middle = signals(inv, ti + h / 2.0)
            end = signals(inv, ti + h)
            a0, a1 = rates(inv, start, x0, x1)
            b0, b1 = rates(inv, middle, x0 + h / 2.0 * a0, x1 + h / 2.0 * a1)
            c0, c1 = rates(inv, middle, x0 + h / 2.0 * b0, x1 + h / 2.0 * b1)
            d0, d1 = rates(inv, end, x0 + h * c0, x1 + h * c1)
            x0 += h / 6.0 * (a0 + 2.0 * b0 + 2.0 * c0 + d0)
            x1 += h / 6.0 * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
            start = end
        x[0], x[1] = x0, x1

    @numba.njit(error_model="numpy")
    def samples(inv: LTVInverse, t0: float, Ts: float, n: int, substeps: int) -> FloatArray:
        """u at t0 + k Ts, k < n, from rest at t0: the per-sample loop a feedforward block runs."""
        x = np.zeros(2)
        u = np.empty(n)
        for k in range(n):
            t = t0 + k * Ts
            u[k] = output(inv, t, x)
            rk4_step(inv, x, t, Ts, substeps)
        return u

    return LTVFunctions(signals, derivative, output, rk4_step, samples)


# The LTV inverse's functions for the paper's cosine POI (poi_params = [r0, w]).
ltv_signals, ltv_derivative, ltv_output, ltv_rk4_step, ltv_feedforward_samples = ltv_functions(
    poi_cosine_at
)


def _scalar(f: Trajectory) -> Callable[[float], float]:
    """f as a function of one float, for scipy's scalar root finders and minimisers."""
    return lambda t: float(f(np.asarray(t, dtype=float)))


def _refined_minimum(f: Trajectory, times: FloatArray) -> tuple[float, float]:
    """(t, f(t)) at the minimum of f over a dense time grid, refined between its neighbours."""
    values = f(times)
    i = int(np.argmin(values))
    lo, hi = times[max(i - 1, 0)], times[min(i + 1, times.size - 1)]
    refined = minimize_scalar(
        _scalar(f), bounds=(lo, hi), method="bounded", options={"xatol": _REFINE_XATOL}
    )
    if refined.fun < values[i]:
        return float(refined.x), float(refined.fun)
    return float(times[i]), float(values[i])


def _first_nonpositive(f: Trajectory, times: FloatArray, t_min: float) -> float:
    """Earliest t where f(t) <= 0, given f(t_min) <= 0: first bad grid sample, refined by brentq."""
    grid = np.union1d(times, [t_min])
    i = int(np.flatnonzero(f(grid) <= 0.0)[0])
    if i == 0:
        return float(grid[0])
    return float(brentq(_scalar(f), grid[i - 1], grid[i], xtol=_REFINE_XATOL))


def _checked_times(times: ArrayLike) -> FloatArray:
    """A strictly increasing 1-D float grid of at least two times, or ValueError."""
    grid = np.asarray(times, dtype=float)
    if grid.ndim != 1 or grid.size < 2 or np.any(np.diff(grid) <= 0.0):
        raise ValueError("times must be a strictly increasing 1-D grid of at least two times")
    return grid


def _compliance_along(model: StaticCompliance, r_of_t: Trajectory) -> Trajectory:
    """t -> C(r_p(t))."""
    return lambda t: model(r_of_t(t))


def check_feasibility(
    model: StaticCompliance,
    m: float,
    omega_s: float,
    times: ArrayLike,
    r_of_t: Trajectory = poi_position,
) -> None:
    """ValueError unless D(t) = 1 + omega_s^2 m C(r_p(t)) > 0 over the trajectory (eq. 16)."""
    if not (np.isfinite(omega_s) and omega_s > 0.0 and np.isfinite(m) and m > 0.0):
        raise ValueError(f"omega_s and m must be finite and > 0, got {omega_s!r}, {m!r}")
    grid = _checked_times(times)
    compliance = _compliance_along(model, r_of_t)
    t_min, C_min = _refined_minimum(compliance, grid)
    if 1.0 + omega_s**2 * m * C_min > 0.0:
        return
    t_bad = _first_nonpositive(lambda t: 1.0 + omega_s**2 * m * compliance(t), grid, t_min)
    raise ValueError(
        f"resonant feedforward infeasible: D(t) = 1 + omega_s^2 m C(t) <= 0 from t = "
        f"{t_bad:.6g} s (r_p = {float(r_of_t(np.asarray(t_bad))):.6g} m) with omega_s = "
        f"{omega_s:.6g} rad/s; largest admissible omega_s = {1.0 / np.sqrt(-m * C_min):.6g} "
        f"rad/s (set by C = {C_min:.6g} m/N at t = {t_min:.6g} s, "
        f"r_p = {float(r_of_t(np.asarray(t_min))):.6g} m)"
    )


def check_compliance_invertible(
    model: StaticCompliance, times: ArrayLike, r_of_t: Trajectory = poi_position
) -> None:
    """ValueError if C(r_p(t)) reaches zero over the trajectory: eq. 6 divides by C."""
    grid = _checked_times(times)
    compliance = _compliance_along(model, r_of_t)
    sign = float(np.sign(compliance(grid[:1])[0]))

    def signed(t: FloatArray) -> FloatArray:
        """C(t) with the sign of C(t0): reaches zero where C does."""
        return sign * compliance(t)

    t_min, value = _refined_minimum(signed, grid)
    if value > 0.0:
        return
    t_bad = _first_nonpositive(signed, grid, t_min)
    raise ValueError(
        f"compliance inverse (eq. 6) singular: C(t) reaches zero at t = {t_bad:.6g} s "
        f"(r_p = {float(r_of_t(np.asarray(t_bad))):.6g} m), where 1/C is unbounded"
    )


def nominal_compliance(
    model: StaticCompliance, times: ArrayLike, r_of_t: Trajectory = poi_position
) -> float:
    """Default C0 of the LTI snap feedforward: the time mean of C(r_p(t)) over the times."""
    grid = _checked_times(times)
    return float(np.trapezoid(model(r_of_t(grid)), grid) / (grid[-1] - grid[0]))


# RK4 stability of the LTV inverses. Both are x' = A(t) x + B(t) y_d'' with x = [x0, x0'] and
# A = [[0, 1], [k2, k1]] (compliance_inverse_gains, resonant_gains): linear in x, so A(t) is the
# Jacobian, and its eigenvalues (trace k1, determinant -k2) are lambda = k1/2 +- sqrt(k1^2/4 + k2).
# One RK4 step of size h multiplies a mode of y' = lambda y by R(h lambda); the integration is
# stable where |R| <= 1. Near D = 0 (or C = 0 for eq. 6) |lambda| grows like 1/D: the step must
# shrink with it.

RK4_MARGIN = 1.25
"""RK4 must be stable at RK4_MARGIN h lambda, i.e. h lambda at most 80% of the way to the edge of
its stability region. There |R| is 0.44 on the negative real axis (a stiff mode, which the exact
solution removes at once, still loses more than half per step; at the edge it would not decay),
0.57 on the imaginary axis and at most 0.63 between them; the margin also covers the change of
A(t) within a step, which the frozen eigenvalues leave out."""

_RK4_REACH = (2.0, 3.0)  # |R(z)| <= 1 at |z| = 2, > 1 at |z| = 3 on every ray of Re z <= 0
_BISECTIONS = 44  # halvings of that bracket: to 6e-14
_REACH_ANGLES = 4097  # tabulated reach over angles [pi/2, pi]: interpolated to 2e-7


@numba.njit(cache=True, error_model="numpy")
def rk4_amplification(z: complex | NDArray[np.complex128]) -> complex | NDArray[np.complex128]:
    """R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24 (complex, or an array of them): the factor one
    classical RK4 step of y' = lambda y applies, z = h lambda."""
    return 1.0 + z * (1.0 + z / 2.0 * (1.0 + z / 3.0 * (1.0 + z / 4.0)))


@numba.njit(cache=True, error_model="numpy")
def _rk4_reach(units: NDArray[np.complex128]) -> FloatArray:
    """How far RK4's stability region reaches along the ray of each unit direction: bisection."""
    reach = np.empty(units.size)
    for i in range(units.size):
        low, high = _RK4_REACH
        for _ in range(_BISECTIONS):
            middle = (low + high) / 2.0
            R = rk4_amplification(middle * units[i])
            if R.real * R.real + R.imag * R.imag <= 1.0:
                low = middle
            else:
                high = middle
        reach[i] = low
    return reach


def rk4_stability_radius(direction: ArrayLike) -> FloatArray:
    """How far RK4's stability region reaches along the ray of each direction (Re <= 0, != 0).

    In the closed left half-plane the region meets every ray from 0 in one segment, of length
    2.62 to 2.96 (2 sqrt 2 on the imaginary axis); its end is found by bisection on |R| = 1.
    """
    directions = np.asarray(direction, dtype=np.complex128)
    units = np.ascontiguousarray((directions / np.abs(directions)).ravel())
    return _rk4_reach(units).reshape(directions.shape)


@cache
def _reach_table() -> tuple[FloatArray, FloatArray]:
    """RK4's reach at _REACH_ANGLES angles from pi/2 to pi (the region is symmetric in Re)."""
    angles = np.linspace(np.pi / 2.0, np.pi, _REACH_ANGLES)
    return angles, _rk4_reach(np.exp(1j * angles))


def tabulated_stability_radius(direction: ArrayLike) -> FloatArray:
    """rk4_stability_radius interpolated in a table of it: for scanning long trajectories."""
    angles, reach = _reach_table()
    return np.interp(np.abs(np.angle(np.asarray(direction, dtype=np.complex128))), angles, reach)


def inverse_gains(
    law: int,
    C: ArrayLike,
    Cd: ArrayLike,
    Cdd: ArrayLike,
    m: float,
    omega_s: float = 0.0,
    zeta_s: float = 0.0,
) -> tuple[FloatArray, FloatArray]:
    """k1, k2 of the law's inverse x0'' = k1 x0' + k2 x0 + ... at samples of C, C', C''."""
    C, Cd, Cdd = (np.asarray(a, dtype=np.float64) for a in (C, Cd, Cdd))
    if law == COMPLIANCE_INVERSE:
        return compliance_inverse_gains.py_func(C, Cd, Cdd, m)
    printed = law == RESONANT_PRINTED_K1
    k1, k2, _ = resonant_gains.py_func(C, Cd, Cdd, m, omega_s, zeta_s, printed)
    return k1, k2


def inverse_eigenvalues(k1: ArrayLike, k2: ArrayLike) -> NDArray[np.complex128]:
    """Eigenvalues k1/2 +- sqrt(k1^2/4 + k2) of A = [[0, 1], [k2, k1]], stacked: shape (2, ...)."""
    half = np.asarray(k1, dtype=np.float64) / 2.0
    root = np.sqrt(half * half + np.asarray(k2, dtype=np.float64) + 0j)
    return np.stack([half + root, half - root])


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


def stiffest_point(
    eigenvalues_at: Callable[[FloatArray], NDArray[np.complex128]], Ts: float, times: ArrayLike
) -> Stiffness:
    """The Stiffness of an inverse whose A(t) has eigenvalues_at(t) (shape (2, ...)), over a time
    grid, its worst sample refined between its neighbours (where D or C comes closest to 0); the
    grid is scanned with the tabulated radius, the worst point's steps are exact."""

    def steps(t: FloatArray) -> FloatArray:
        """Minus the steps per sample needed at the times t: minimised by _refined_minimum."""
        needed = rk4_steps_needed(eigenvalues_at(t), Ts, tabulated_stability_radius)
        return -needed.max(axis=0)

    t_worst, _ = _refined_minimum(steps, _checked_times(times))
    lam = eigenvalues_at(np.array([t_worst]))[:, 0]
    needed = rk4_steps_needed(lam, Ts)
    worst = int(np.argmax(needed))
    return Stiffness(t_worst, complex(lam[worst]), float(needed[worst]))
