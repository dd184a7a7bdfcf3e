"""Feedforward laws against the plants they invert (docs/model.md sections 3-5, 6b, 7.3).

The sharp test of an inverse: the model it inverts, simulated independently by solve_ivp and
driven by the feedforward force, must reproduce y_d. The reference is the default scenario's
snap profile (docs/model.md section 8), built here by exact integration of its constant-snap phases.
"""

from __future__ import annotations

import math
import re
from functools import cache

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp
from scipy.linalg import expm
from scipy.optimize import brentq

from controllers.feasibility import (
    check_compliance_invertible,
    check_feasibility,
    nominal_compliance,
)
from controllers.feedforward import (
    acceleration_feedforward,
    compliance_coefficients,
    eval_compliance,
    snap_feedforward,
)
from controllers.ltv import COMPLIANCE_INVERSE, RESONANT, RESONANT_PRINTED_K1, LTVInverse
from controllers.poi import OMEGA, R0, compliance_in_time, poi_cosine, poi_cosine_array
from controllers.poi import poi_position as default_poi
from controllers.setpoint import phase_acceleration_in, phase_row, phase_state, phase_state_in
from plants.compliance import compliance_model
from plants.modes import beam_modes
from plants.parameters import BeamParameters

from .helpers import COSINE_LTV, make_ltv_inverse

ltv_derivative, ltv_output = COSINE_LTV.derivative, COSINE_LTV.output
ltv_feedforward_samples = COSINE_LTV.samples

PARAMS = BeamParameters()
MODEL = compliance_model(PARAMS)
M = PARAMS.mass
OMEGA_1 = float(beam_modes(PARAMS, 1).omega[0])
ZETA_S = 0.15
TS = 1e-4
PERIOD = 2.0 * math.pi / OMEGA
WINDOW = 0.06  # rest, the whole acceleration (0.01 to 0.05 s) and the start of the scan
FAR_R0 = 0.25  # a POI reaching r_p = 0.5 m, beyond the zero of C at about 0.32 m


def eq22(r: np.ndarray | float, derivative: int = 0) -> np.ndarray | float:
    """docs/model.md section 3 (eq. 22) for the default beam [m/N], or its r-derivative."""
    coefficients = 1e-6 * np.array([81 / 1250, 0.0, -9 / 10, 1.0, -10 / 24])
    return np.polynomial.Polynomial(coefficients).deriv(derivative)(r)


def scenario_table() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Phase table of docs/model.md 8: s = 1e5, t_s = t_j = 5 ms, t_a = 10 ms, t_v = 0.2 s."""
    ramp = [(5e-3, 1), (5e-3, 0), (5e-3, -1), (10e-3, 0), (5e-3, -1), (5e-3, 0), (5e-3, 1)]
    phases = [*ramp, (0.2, 0), *((dt, -sign) for dt, sign in ramp)]
    durations = np.array([dt for dt, _ in phases])
    snaps = np.append([1e5 * sign for _, sign in phases], 0.0)
    chain = np.diag(np.ones(4), 1)  # d/dt [p, v, a, j, s] at constant snap
    states = np.zeros((durations.size + 1, 4))
    for k, dt in enumerate(durations):
        states[k + 1] = (expm(chain * dt) @ np.append(states[k], snaps[k]))[:4]
    return 0.01 + np.concatenate([[0.0], np.cumsum(durations)]), states, snaps


TABLE = scenario_table()


@cache
def inverse(law: int) -> LTVInverse:
    """The default beam's LTV inverse of one law on the default scenario."""
    return make_ltv_inverse(law, PARAMS, TABLE, zeta_s=ZETA_S)


def reference(t: np.ndarray) -> np.ndarray:
    """[y_d, y_d', y_d'', y_d''', s_d] at the times t, shape (5, t.size)."""
    return np.array([phase_state(float(ti), *TABLE) for ti in t]).T


def test_scenario_table_is_the_default_move() -> None:
    """The fixture moves 0.03 m, scans at 0.125 m/s and ends at rest at 0.29 s."""
    times, states, _ = TABLE
    np.testing.assert_allclose(states[-1], [0.03, 0, 0, 0], atol=1e-12)
    assert states[7, 1] == pytest.approx(0.125, rel=1e-12)
    assert times[-1] == pytest.approx(0.29, rel=1e-12)


def test_phase_state_matches_the_setpoint_evaluator() -> None:
    """The njit evaluator agrees with controllers.setpoint.evaluate_phase on the same table."""
    from controllers.setpoint import evaluate_phase

    t = np.concatenate([np.linspace(-0.01, 0.35, 3601), TABLE[0]])
    np.testing.assert_allclose(reference(t), evaluate_phase(t, *TABLE), rtol=1e-13, atol=1e-13)


def test_phase_row_from_any_row_is_the_bisection() -> None:
    """phase_row finds the row bisection finds from any row it starts at (repeated start times
    too, and times off the table), and there phase_state_in and phase_acceleration_in give
    phase_state bit for bit: kernels may keep the row found last."""
    times = np.array([0.0, 1.0, 1.0, 2.0, 3.0, 3.0, 3.0, 4.0])
    for t in [-1.0, *np.linspace(-0.5, 4.5, 41), *times, 5.0]:
        clipped = min(max(t, times[0]), times[-1])
        row = np.searchsorted(times, clipped, side="right") - 1
        assert {phase_row(t, times, start) for start in range(-1, times.size + 2)} == {row}
    for t in np.concatenate([np.linspace(-0.01, 0.35, 721), TABLE[0]]):
        row = phase_row(t, TABLE[0], 0)
        assert phase_state_in(t, *TABLE, row) == phase_state(t, *TABLE)
        assert phase_acceleration_in(t, *TABLE, row) == phase_state(t, *TABLE)[2]


def test_poi_cosine_and_its_derivatives() -> None:
    """r_p = r0 (1 - cos w t); the derivatives match central differences of the position."""
    t, h = np.linspace(0.0, 0.34, 35), 1e-6
    r, rd, rdd = poi_cosine_array(t)
    np.testing.assert_allclose(r, R0 * (1.0 - np.cos(OMEGA * t)), rtol=1e-15, atol=1e-17)
    central = (default_poi(t + h) - default_poi(t - h)) / (2 * h)
    np.testing.assert_allclose(rd, central, atol=1e-8 * R0 * OMEGA)
    h = 1e-5
    second = (default_poi(t + h) - 2 * r + default_poi(t - h)) / h**2
    np.testing.assert_allclose(rdd, second, atol=1e-6 * R0 * OMEGA**2)
    out = np.empty(3)
    poi_cosine(t[7], R0, OMEGA, out)
    np.testing.assert_allclose(out, [r[7], rd[7], rdd[7]], rtol=1e-14)


def test_compliance_in_time_is_the_chain_rule() -> None:
    """C'(t) and C''(t) match central differences of C(r_p(t)) (eq. 22)."""
    t, h = np.linspace(0.003, 0.337, 40), 1e-6

    def C_t(s: np.ndarray) -> np.ndarray:
        """C(r_p(s)) from eq. 22."""
        return eq22(default_poi(s))

    C, Cd, Cdd = compliance_in_time(MODEL, *poi_cosine_array(t))
    np.testing.assert_allclose(C, C_t(t), rtol=1e-12)
    scale = np.abs(Cd).max()
    np.testing.assert_allclose(Cd, (C_t(t + h) - C_t(t - h)) / (2 * h), atol=1e-7 * scale)
    h = 1e-4
    second = (C_t(t + h) - 2 * C_t(t) + C_t(t - h)) / h**2
    np.testing.assert_allclose(Cdd, second, atol=1e-5 * np.abs(Cdd).max())


def test_eval_compliance_is_eq22_and_its_derivatives() -> None:
    """The kernel's Horner evaluation from the coefficient array reproduces eq. (22)."""
    coeffs = compliance_coefficients(MODEL)
    for r in np.linspace(0.0, PARAMS.L, 13):
        values = eval_compliance(coeffs, r)
        expected = [eq22(r, k) for k in range(3)]
        np.testing.assert_allclose(values, expected, rtol=1e-12, atol=1e-20)


def _power_series_quotient(num: list[float], den: list[float], order: int) -> np.ndarray:
    """Taylor coefficients of num(s)/den(s) at s = 0 by power-series long division."""
    q = np.zeros(order)
    for k in range(order):
        known = sum(den[j] * q[k - j] for j in range(1, min(k, len(den) - 1) + 1))
        q[k] = ((num[k] if k < len(num) else 0.0) - known) / den[0]
    return q


def test_snap_gains_are_the_taylor_coefficients_of_the_inverse() -> None:
    """1/(1/(m s^2) + C0) = m s^2/(1 + m C0 s^2) = m s^2 - m^2 C0 s^4 + O(s^6)."""
    mass, C0 = M, float(MODEL(0.1))
    series = _power_series_quotient([0.0, 0.0, mass], [1.0, 0.0, mass * C0], 6)
    acceleration_gain, snap_gain = series[2], series[4]
    assert series[[0, 1, 3, 5]].tolist() == [0.0, 0.0, 0.0, 0.0]
    assert acceleration_feedforward(mass, 1.0) == pytest.approx(acceleration_gain, rel=1e-15)
    assert snap_feedforward(mass, 1.0, 0.0, C0) == pytest.approx(acceleration_gain, rel=1e-15)
    assert snap_feedforward(mass, 0.0, 1.0, C0) == pytest.approx(snap_gain, rel=1e-14)


def _recovery_error(law: int, t_end: float) -> tuple[float, float]:
    """max |y - y_d| and max |flexible deflection| of the inverted model driven by u_ff.

    One solve_ivp carries the inverse's state and the plant it inverts: the rigid body
    m y_rb'' = u plus either C(t) u (compliance inverse) or C(t) q with
    q'' + 2 zeta_s w_s q' + w_s^2 q = w_s^2 u (resonant model), y = y_rb + flexible part.
    """
    inv = inverse(law)
    resonant = law != COMPLIANCE_INVERSE

    def rhs(t: float, x: np.ndarray) -> list[float]:
        u = ltv_output(inv, t, x[:2])
        derivative = [*ltv_derivative(inv, t, x[0], x[1]), x[3], u / M]
        if resonant:
            q_dd = OMEGA_1**2 * (u - x[4]) - 2.0 * ZETA_S * OMEGA_1 * x[5]
            derivative += [x[5], q_dd]
        return derivative

    x0 = np.zeros(6 if resonant else 4)
    sol = solve_ivp(
        rhs, (0.0, t_end), x0, method="DOP853", rtol=1e-10, atol=1e-14, dense_output=True
    )
    t = np.linspace(0.0, t_end, 3001)
    x = sol.sol(t)
    flexible = eq22(default_poi(t)) * x[4 if resonant else 0]
    return float(np.abs(x[2] + flexible - reference(t)[0]).max()), float(np.abs(flexible).max())


@pytest.mark.parametrize("law", [COMPLIANCE_INVERSE, RESONANT], ids=["compliance", "resonant"])
def test_inverse_recovers_the_reference(law: int) -> None:
    """The model the law inverts, driven by its u_ff, follows y_d to integration accuracy."""
    error, flexible = _recovery_error(law, WINDOW)
    assert flexible > 1e-7  # the flexible part is there to be inverted (about 0.15 um)
    assert error < 1e-6 * flexible


def test_printed_k1_does_not_recover_the_reference() -> None:
    """The paper's printed k1 (docs/model.md 7.3) is not the inverse: y misses y_d grossly."""
    error, flexible = _recovery_error(RESONANT_PRINTED_K1, 0.03)
    assert error > 0.1 * flexible


@cache
def exact_resonant_samples() -> tuple[np.ndarray, np.ndarray, float]:
    """Sample times t_k + Ts/2, u_ff there from solve_ivp at rtol 1e-12, and max |u - m a_d|."""
    inv = inverse(RESONANT)
    t = TS / 2 + np.arange(round(WINDOW / TS)) * TS
    sol = solve_ivp(
        lambda t, x: ltv_derivative(inv, t, x[0], x[1]),
        (0.0, t[-1]),
        [0.0, 0.0],
        method="DOP853",
        rtol=1e-12,
        atol=1e-16,
        t_eval=t,
    )
    exact = np.array([ltv_output(inv, tk, x.copy()) for tk, x in zip(t, sol.y.T, strict=True)])
    return t, exact, float(np.abs(exact - M * reference(t)[2]).max())


@pytest.mark.parametrize(("substeps", "low", "high"), [(4, 0.0, 1e-5), (1, 3e-4, 3e-3)])
def test_rk4_accuracy_relative_to_the_flexible_part(substeps: int, low: float, high: float) -> None:
    """Resonant law, Ts = 1e-4, samples at t_k + Ts/2: about 1e-3 at 1 substep, < 1e-5 at 4."""
    t, exact, flexible = exact_resonant_samples()
    u = ltv_feedforward_samples(inverse(RESONANT), t[0], TS, t.size, substeps)
    assert low <= np.abs(u - exact).max() / flexible < high


def test_default_resonant_design_is_feasible() -> None:
    """omega_s = omega_1, zeta_s = 0.15 on the default POI: C > 0 on [0, 0.2] m, D > 0."""
    times = np.linspace(0.0, 0.34, 3401)
    check_feasibility(MODEL, M, OMEGA_1, times)
    check_compliance_invertible(MODEL, times)


def _number(message: str, label: str) -> float:
    """The number after `label = ` in an error message."""
    match = re.search(re.escape(label) + r" = ([-+0-9.e]+)", message)
    assert match, f"{label!r} missing from {message!r}"
    return float(match.group(1))


def _time_at(r: float, r0: float) -> float:
    """First t > 0 with r0 (1 - cos(w t)) = r."""
    return math.acos(1.0 - r / r0) / OMEGA


def far_poi(t: np.ndarray) -> np.ndarray:
    """A POI sweeping to 0.5 m, where C < 0."""
    return default_poi(t, FAR_R0)


def test_infeasible_omega_s_names_time_position_and_bound() -> None:
    """Beyond 0.32 m D = 1 + w^2 m C vanishes for w >= 1/sqrt(-m C(0.5)) (below omega_1)."""
    bound = 1.0 / math.sqrt(-M * eq22(2 * FAR_R0))  # C decreases along the beam: min at 0.5 m
    assert bound < OMEGA_1
    r_bad = brentq(lambda r: 1.0 + OMEGA_1**2 * M * eq22(r), 0.32, 2 * FAR_R0, xtol=1e-15)
    times = np.linspace(0.0, PERIOD, 2001)
    with pytest.raises(ValueError, match="infeasible") as error:
        check_feasibility(MODEL, M, OMEGA_1, times, far_poi)
    message = str(error.value)
    assert _number(message, "from t") == pytest.approx(_time_at(r_bad, FAR_R0), rel=1e-5)
    assert _number(message, "r_p") == pytest.approx(r_bad, rel=1e-5)
    assert _number(message, "admissible omega_s") == pytest.approx(bound, rel=1e-5)
    check_feasibility(MODEL, M, 0.999 * bound, times, far_poi)


def test_feasibility_refines_between_samples() -> None:
    """The minimum of D between two samples is found: the samples alone would pass."""
    bound = 1.0 / math.sqrt(-M * eq22(2 * FAR_R0))
    times = np.array([0.0, 0.07, 0.09])  # r_p peaks at t = 0.08 s, between samples
    sampled_bound = 1.0 / math.sqrt(-M * eq22(far_poi(times)).min())
    omega_s = (bound + sampled_bound) / 2.0
    with pytest.raises(ValueError, match="infeasible") as error:
        check_feasibility(MODEL, M, omega_s, times, far_poi)
    assert _number(str(error.value), "admissible omega_s") == pytest.approx(bound, rel=1e-6)


def test_compliance_inverse_singularity_names_time_and_position() -> None:
    """Eq. 6 divides by C: the POI crossing C = 0 (about 0.32 m) is an error naming where."""
    r_zero = brentq(eq22, 0.3, 0.35, xtol=1e-15)
    with pytest.raises(ValueError, match="singular") as error:
        check_compliance_invertible(MODEL, np.linspace(0.0, PERIOD, 2001), far_poi)
    message = str(error.value)
    assert _number(message, "t") == pytest.approx(_time_at(r_zero, FAR_R0), rel=1e-5)
    assert _number(message, "r_p") == pytest.approx(r_zero, rel=1e-5)


def test_nominal_compliance_is_the_time_mean_over_a_period() -> None:
    """C0 = (1/T) integral of C(r_p(t)) over one period of the POI (quad of eq. 22)."""
    expected = quad(lambda t: eq22(default_poi(t)), 0.0, PERIOD, epsabs=1e-22)[0] / PERIOD
    C0 = nominal_compliance(MODEL, np.linspace(0.0, PERIOD, 2001))
    assert expected == pytest.approx(C0, rel=1e-10)


def test_unknown_law_is_rejected() -> None:
    """Only the three LTV laws exist."""
    with pytest.raises(ValueError, match="unknown"):
        make_ltv_inverse(7, PARAMS, TABLE)
