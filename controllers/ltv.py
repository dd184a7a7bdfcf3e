"""The LTV inverse feedforward laws of docs/model.md sections 4.4-4.5 and their RK4 integration.

Both inverses are 2-state ODEs x' = f(t, x) driven by y_d'', integrated by fixed-step RK4 with
substeps per sample (docs/model.md section 6b; how many: controllers.stiffness). The numbers they
read at a stage time are in one LTVInverse namedtuple, which kernels build from their parameter
arrays; their functions are built around the POI evaluator (ltv_functions). Kernels keep the
setpoint row found last (it moves forward with time), and a sample's RK4 step starts from the
stage its output evaluated: each stage time is evaluated once, for what it changes. Being
closures, these compile once per process; inside a diagram they are part of its cached loop.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from blocks.loop_cache import kernel_helper
from controllers.feedforward import eval_compliance
from controllers.poi import PoiEvaluator, chain_rule
from controllers.setpoint import bisected_row, phase_acceleration_in, phase_row

FloatArray = NDArray[np.float64]
Signals = tuple[float, float, float, float]  # y_d'', C, C', C'' at one time
Resonance = tuple[float, float, float]  # m, omega_s, zeta_s of an inverse's model

COMPLIANCE_INVERSE = 0  # eq. 6: exact inverse of 1/(m p^2) + C(t), state [u, u']
RESONANT = 1  # eq. 7-15, corrected k1, state [v, v']
RESONANT_PRINTED_K1 = 2  # the paper's printed k1 (docs/model.md section 7.3), for comparison


@kernel_helper
def compliance_inverse_gains(C: float, Cd: float, Cdd: float, m: float) -> tuple[float, float]:
    """k1, k2 of eq. 6 written as u'' = k1 u' + k2 u + y_d''/C: -2 C'/C and -(1 + m C'')/(m C)."""
    return -(2.0 * Cd / C), -((1.0 + m * Cdd) / (m * C))


@numba.njit(cache=True, error_model="numpy")
def compliance_inverse_rhs(
    u: float, ud: float, ydd: float, C: float, Cd: float, Cdd: float, m: float
) -> tuple[float, float]:
    """(u', u'') of eq. 6, the exact inverse of 1/(m p^2) + C(t), driven by y_d''."""
    k1, k2 = compliance_inverse_gains(C, Cd, Cdd, m)
    return compliance_inverse_rates(k1, k2, ydd / C, u, ud)


@kernel_helper
def compliance_inverse_rates(
    k1: float, k2: float, forcing: float, u: float, ud: float
) -> tuple[float, float]:
    """compliance_inverse_rhs from its gains and its input term y_d''/C."""
    return ud, k1 * ud + k2 * u + forcing


@kernel_helper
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
    return resonant_rates(k1, k2, k3 * ydd, v, vd)


@kernel_helper
def resonant_rates(
    k1: float, k2: float, forcing: float, v: float, vd: float
) -> tuple[float, float]:
    """resonant_rhs from its gains and its input term k3 y_d''."""
    return vd, k2 * v + k1 * vd + forcing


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
    return resonant_output_of(v, vd, ydd, k1, k2, k3, omega_s, zeta_s)


@kernel_helper
def resonant_output_of(
    v: float, vd: float, ydd: float, k1: float, k2: float, k3: float, omega_s: float, zeta_s: float
) -> float:
    """resonant_output from the gains k1, k2, k3 at that time."""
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


@kernel_helper
def gains_at_state(
    law: int, state: tuple[float, float, float], coefficients: FloatArray, resonance: Resonance
) -> tuple[float, float]:
    """k1, k2 of the law's inverse at one POI state (r_p, r_p', r_p''), C(r) of ascending
    `coefficients` as the kernels evaluate it, resonance (m, omega_s, zeta_s): for the
    build-time searches' refinements, which evaluate single times, where array calls cost
    more than the arithmetic."""
    r, rd, rdd = state
    m, omega_s, zeta_s = resonance
    C, C_r, C_rr = eval_compliance(coefficients, r)
    Cd, Cdd = chain_rule(C_r, C_rr, rd, rdd)
    if law == COMPLIANCE_INVERSE:
        return compliance_inverse_gains(C, Cd, Cdd, m)
    k1, k2, _ = resonant_gains(C, Cd, Cdd, m, omega_s, zeta_s, law == RESONANT_PRINTED_K1)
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


class InverseLaw(NamedTuple):
    """The scalars of an LTVInverse: which law, and its constants."""

    law: int
    mass: float
    omega_s: float
    zeta_s: float


# What the inverse's ODE reads at one time: its gains k1, k2, the gain g of y_d'' (k3 for the
# resonant inverse, C for the compliance inverse, whose input is y_d''/C) and y_d''.
Stage = tuple[float, float, float, float]

MEMO_FIELDS = 5  # an entry of an inverse's memo: its stage time, then y_d'', C, C', C'' there


@kernel_helper
def memo_row(memo: FloatArray, t: float, dt: float) -> int:
    """The memo's row of the block's sample at loop time t (t = j dt), or -1 past its end."""
    j = int(t / dt + 0.5)
    return j if j < memo.shape[0] else -1


@kernel_helper
def recalled(memo: FloatArray, j: int, slot: int, t: float) -> tuple[bool, Signals]:
    """Whether entry `slot` of memo row j holds the signals at stage time t, and them: not
    when it holds another time or none (NaN), nor a NaN value (a run of another thread may
    be writing it: it writes the values, then the time; a value is NaN or its own)."""
    if j < 0 or memo[j, slot, 0] != t:
        return False, (np.nan, np.nan, np.nan, np.nan)
    signal = (memo[j, slot, 1], memo[j, slot, 2], memo[j, slot, 3], memo[j, slot, 4])
    whole = signal[0] == signal[0] and signal[1] == signal[1]
    whole = whole and signal[2] == signal[2] and signal[3] == signal[3]
    return whole, signal


@kernel_helper
def remember(memo: FloatArray, j: int, slot: int, t: float, signal: Signals) -> None:
    """Keep the signals at stage time t in entry `slot` of memo row j (none when j < 0)."""
    if j >= 0:
        memo[j, slot, 1], memo[j, slot, 2] = signal[0], signal[1]
        memo[j, slot, 3], memo[j, slot, 4] = signal[2], signal[3]
        memo[j, slot, 0] = t


# Inlined into the calling kernel as numba IR (the closures over a POI evaluator, which numba's
# disk cache cannot key; the others are blocks.loop_cache.kernel_helper): no call boundary, on
# whose error path numba would keep the reference counts of every array the kernel holds.
inline = numba.njit(inline="always", error_model="numpy")


@kernel_helper
def law_of(inv: LTVInverse) -> InverseLaw:
    """The law and constants of an inverse."""
    return InverseLaw(inv.law, inv.mass, inv.omega_s, inv.zeta_s)


@kernel_helper
def stage_of(law: InverseLaw, signal: Signals) -> Stage:
    """The law's gains at one time from its signals there (docs/model.md sections 4.4-4.5)."""
    ydd, C, Cd, Cdd = signal
    if law.law == COMPLIANCE_INVERSE:
        k1, k2 = compliance_inverse_gains(C, Cd, Cdd, law.mass)
        return k1, k2, C, ydd
    printed = law.law == RESONANT_PRINTED_K1
    k1, k2, k3 = resonant_gains(C, Cd, Cdd, law.mass, law.omega_s, law.zeta_s, printed)
    return k1, k2, k3, ydd


@kernel_helper
def forcing_of(law: InverseLaw, stage: Stage) -> float:
    """The input term of x1' at a stage: y_d''/C (compliance inverse) or k3 y_d''."""
    _, _, g, ydd = stage
    return ydd / g if law.law == COMPLIANCE_INVERSE else g * ydd


@kernel_helper
def rates_at(
    law: InverseLaw, stage: Stage, forcing: float, x0: float, x1: float
) -> tuple[float, float]:
    """x' of the law's 2-state LTV inverse in state (x0, x1) at a stage."""
    if law.law == COMPLIANCE_INVERSE:
        return compliance_inverse_rates(stage[0], stage[1], forcing, x0, x1)
    return resonant_rates(stage[0], stage[1], forcing, x0, x1)


@kernel_helper
def output_at(law: InverseLaw, stage: Stage, x0: float, x1: float) -> float:
    """The feedforward force from the inverse's state (x0, x1) at a stage: u = x0 for eq. 6,
    eq. 15's output for the resonant inverse."""
    if law.law == COMPLIANCE_INVERSE:
        return x0
    k1, k2, k3, ydd = stage
    return resonant_output_of(x0, x1, ydd, k1, k2, k3, law.omega_s, law.zeta_s)


class LTVFunctions(NamedTuple):
    """The njit functions of the LTV inverses, built around one POI evaluator (ltv_functions).

    signals_from, step_from are what kernels run: the setpoint row found last is handed in
    and the one found now handed back, and a sample's step starts from the stage its output
    evaluated (stage_of, output_at)."""

    signals: Callable[[LTVInverse, float], Signals]
    derivative: Callable[[LTVInverse, float, float, float], tuple[float, float]]
    output: Callable[[LTVInverse, float, FloatArray], float]
    rk4_step: Callable[[LTVInverse, FloatArray, float, float, int], None]
    samples: Callable[[LTVInverse, float, float, int, int], FloatArray]
    signals_from: Callable[[LTVInverse, float, int], tuple[Signals, int]]
    step_from: Callable[
        [LTVInverse, Stage, FloatArray, float, float, int, int, FloatArray, int], int
    ]


@cache
def ltv_functions(poi: PoiEvaluator) -> LTVFunctions:
    """The LTV inverse's signals, derivative, output, RK4 step and sample loop for one POI.

    They call `poi` as a constant, which a diagram's loop compiles in (and can cache); a
    function passed as an argument would be a run-time pointer, which numba cannot cache.
    """
    signals_from = _signals_along(poi)
    step_from = _rk4_from(poi)

    @numba.njit(error_model="numpy")
    def signals(inv: LTVInverse, t: float) -> Signals:
        """y_d''(t), C(t), C'(t), C''(t): reference and compliance along the POI at time t."""
        return signals_from(inv, t, bisected_row(t, inv.phase_times))[0]

    @numba.njit(error_model="numpy")
    def derivative(inv: LTVInverse, t: float, x0: float, x1: float) -> tuple[float, float]:
        """x' of the law's 2-state LTV inverse at time t and state (x0, x1)."""
        law = law_of(inv)
        stage = stage_of(law, signals(inv, t))
        return rates_at(law, stage, forcing_of(law, stage), x0, x1)

    @numba.njit(error_model="numpy")
    def output(inv: LTVInverse, t: float, x: FloatArray) -> float:
        """The feedforward force u(t) from the inverse's state x at time t."""
        if inv.law == COMPLIANCE_INVERSE:
            return x[0]
        law = law_of(inv)
        return output_at(law, stage_of(law, signals(inv, t)), x[0], x[1])

    @numba.njit(error_model="numpy")
    def rk4_step(inv: LTVInverse, x: FloatArray, t: float, Ts: float, substeps: int) -> None:
        """Advance the state x in place from t to t + Ts by `substeps` classical RK4 steps."""
        signal, row = signals_from(inv, t, bisected_row(t, inv.phase_times))
        memo = np.full((0, 1, MEMO_FIELDS), np.nan)
        step_from(inv, stage_of(law_of(inv), signal), x, t, Ts, substeps, row, memo, -1)

    @numba.njit(error_model="numpy")
    def samples(inv: LTVInverse, t0: float, Ts: float, n: int, substeps: int) -> FloatArray:
        """u at t0 + k Ts, k < n, from rest at t0: the per-sample loop a feedforward block runs."""
        law = law_of(inv)
        x = np.zeros(2)
        u = np.empty(n)
        row = 0
        memo = np.full((0, 1, MEMO_FIELDS), np.nan)
        for k in range(n):
            t = t0 + k * Ts
            signal, row = signals_from(inv, t, row)
            stage = stage_of(law, signal)
            u[k] = output_at(law, stage, x[0], x[1])
            row = step_from(inv, stage, x, t, Ts, substeps, row, memo, -1)
        return u

    return LTVFunctions(signals, derivative, output, rk4_step, samples, signals_from, step_from)


def _signals_along(poi: PoiEvaluator) -> Callable[[LTVInverse, float, int], tuple[Signals, int]]:
    """signals_from(inv, t, row): the reference and the compliance along the POI `poi` at
    time t, and the setpoint row holding t, searched from `row`."""

    @inline
    def signals_from(inv: LTVInverse, t: float, row: int) -> tuple[Signals, int]:
        """(y_d''(t), C(t), C'(t), C''(t)) and the setpoint row holding t."""
        return signals_at(inv, t, row, poi(t, inv.poi_params))

    return signals_from


@kernel_helper
def signals_at(
    inv: LTVInverse, t: float, row: int, at: tuple[float, float, float]
) -> tuple[Signals, int]:
    """signals_from at time t with the POI there, at = (r_p, r_p', r_p''), already evaluated."""
    times = inv.phase_times
    row = phase_row(t, times, row)
    ydd = phase_acceleration_in(t, times, inv.phase_states, inv.phase_snaps, row)
    r, rd, rdd = at
    C, C_r, C_rr = eval_compliance(inv.compliance, r)
    Cd, Cdd = chain_rule(C_r, C_rr, rd, rdd)
    return (ydd, C, Cd, Cdd), row


def _rk4_from(
    poi: PoiEvaluator,
) -> Callable[[LTVInverse, Stage, FloatArray, float, float, int, int, FloatArray, int], int]:
    """step_from(inv, start, x, t, Ts, substeps, row, memo, j) of the inverses along `poi`."""

    @inline
    def step_from(
        inv: LTVInverse,
        start: Stage,
        x: FloatArray,
        t: float,
        Ts: float,
        substeps: int,
        row: int,
        memo: FloatArray,
        j: int,
    ) -> int:
        """Advance the state x in place from t to t + Ts by `substeps` classical RK4 steps,
        `start` the stage at t; the setpoint row reached is returned.

        Each distinct stage time is evaluated once (start, middle, end of a step; one step's
        end is the next one's start): 2 substeps evaluations, the start being the output's,
        or read from row j of `memo` (entries 1 + 2 i and 2 + 2 i: step i's middle and end),
        where they are kept once evaluated (j < 0: none). A step evaluates its two POIs
        (libm's sin and cos) one after the other, before the arithmetic of either: measured
        480 instead of 526 ns per sample of the paper loop at 4 substeps, the same numbers."""
        law = law_of(inv)
        h = Ts / substeps
        x0, x1 = x[0], x[1]
        for i in range(substeps):
            ti = t + i * h
            t_mid, t_next = ti + h / 2.0, ti + h
            kept_mid, at_mid = recalled(memo, j, 1 + 2 * i, t_mid)
            kept_next, at_next = recalled(memo, j, 2 + 2 * i, t_next)
            if not (kept_mid and kept_next):
                poi_mid, poi_next = poi(t_mid, inv.poi_params), poi(t_next, inv.poi_params)
                at_mid, row = signals_at(inv, t_mid, row, poi_mid)
                at_next, row = signals_at(inv, t_next, row, poi_next)
                remember(memo, j, 1 + 2 * i, t_mid, at_mid)
                remember(memo, j, 2 + 2 * i, t_next, at_next)
            middle, end = stage_of(law, at_mid), stage_of(law, at_next)
            at_middle = forcing_of(law, middle)
            a0, a1 = rates_at(law, start, forcing_of(law, start), x0, x1)
            b0, b1 = rates_at(law, middle, at_middle, x0 + h / 2.0 * a0, x1 + h / 2.0 * a1)
            c0, c1 = rates_at(law, middle, at_middle, x0 + h / 2.0 * b0, x1 + h / 2.0 * b1)
            d0, d1 = rates_at(law, end, forcing_of(law, end), x0 + h * c0, x1 + h * c1)
            x0 += h / 6.0 * (a0 + 2.0 * b0 + 2.0 * c0 + d0)
            x1 += h / 6.0 * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
            start = end
        x[0], x[1] = x0, x1
        return row

    return step_from
