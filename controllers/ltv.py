"""The LTV inverse feedforward laws of docs/model.md sections 4.4-4.5 and their RK4 integration.

Both inverses are 2-state ODEs x' = f(t, x) driven by y_d'', integrated by fixed-step RK4 with
substeps per sample (docs/model.md section 6b; how many: controllers.stiffness). The numbers they
read at a stage time are in one LTVInverse namedtuple, which kernels build from their parameter
arrays; their functions are built around the POI evaluator (ltv_functions). Being closures,
these compile once per process; inside a diagram they are part of its cached loop.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.feedforward import eval_compliance
from controllers.poi import PoiEvaluator, chain_rule
from controllers.setpoint import phase_state

FloatArray = NDArray[np.float64]
Signals = tuple[float, float, float, float]  # y_d'', C, C', C'' at one time

COMPLIANCE_INVERSE = 0  # eq. 6: exact inverse of 1/(m p^2) + C(t), state [u, u']
RESONANT = 1  # eq. 7-15, corrected k1, state [v, v']
RESONANT_PRINTED_K1 = 2  # the paper's printed k1 (docs/model.md section 7.3), for comparison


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


@numba.njit(error_model="numpy")
def ltv_rates(inv: LTVInverse, signal: Signals, x0: float, x1: float) -> tuple[float, float]:
    """x' of the law's 2-state LTV inverse in state (x0, x1), given its signals at that time."""
    ydd, C, Cd, Cdd = signal
    if inv.law == COMPLIANCE_INVERSE:
        return compliance_inverse_rhs(x0, x1, ydd, C, Cd, Cdd, inv.mass)
    printed = inv.law == RESONANT_PRINTED_K1
    return resonant_rhs(x0, x1, ydd, C, Cd, Cdd, inv.mass, inv.omega_s, inv.zeta_s, printed)


class LTVFunctions(NamedTuple):
    """The njit functions of the LTV inverses, built around one POI evaluator (ltv_functions)."""

    signals: Callable[[LTVInverse, float], Signals]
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
    signals = _signals_along(poi)
    derivative, output, rk4_step = _integration(signals)
    return LTVFunctions(signals, derivative, output, rk4_step, _sample_loop(output, rk4_step))


def _signals_along(poi: PoiEvaluator) -> Callable[[LTVInverse, float], Signals]:
    """signals(inv, t): the reference and the compliance along the POI `poi` at time t."""

    @numba.njit(error_model="numpy")
    def signals(inv: LTVInverse, t: float) -> Signals:
        """y_d''(t), C(t), C'(t), C''(t): reference and compliance along the POI at time t."""
        ydd = phase_state(t, inv.phase_times, inv.phase_states, inv.phase_snaps)[2]
        r, rd, rdd = poi(t, inv.poi_params)
        C, C_r, C_rr = eval_compliance(inv.compliance, r)
        Cd, Cdd = chain_rule(C_r, C_rr, rd, rdd)
        return ydd, C, Cd, Cdd

    return signals


def _integration(
    signals: Callable[[LTVInverse, float], Signals],
) -> tuple[Callable[..., tuple[float, float]], Callable[..., float], Callable[..., None]]:
    """derivative, output and rk4_step of the LTV inverses whose signals are `signals`."""

    @numba.njit(error_model="numpy")
    def derivative(inv: LTVInverse, t: float, x0: float, x1: float) -> tuple[float, float]:
        """x' of the law's 2-state LTV inverse at time t and state (x0, x1)."""
        return ltv_rates(inv, signals(inv, t), x0, x1)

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
            a0, a1 = ltv_rates(inv, start, x0, x1)
            b0, b1 = ltv_rates(inv, middle, x0 + h / 2.0 * a0, x1 + h / 2.0 * a1)
            c0, c1 = ltv_rates(inv, middle, x0 + h / 2.0 * b0, x1 + h / 2.0 * b1)
            d0, d1 = ltv_rates(inv, end, x0 + h * c0, x1 + h * c1)
            x0 += h / 6.0 * (a0 + 2.0 * b0 + 2.0 * c0 + d0)
            x1 += h / 6.0 * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
            start = end
        x[0], x[1] = x0, x1

    return derivative, output, rk4_step


def _sample_loop(
    output: Callable[[LTVInverse, float, FloatArray], float],
    rk4_step: Callable[[LTVInverse, FloatArray, float, float, int], None],
) -> Callable[[LTVInverse, float, float, int, int], FloatArray]:
    """samples(inv, t0, Ts, n, substeps): the per-sample loop a feedforward block runs."""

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

    return samples
