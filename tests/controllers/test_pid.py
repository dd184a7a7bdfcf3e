"""The loop-shaped PID against the loop-shaping formulas and scipy's bilinear map.

The formulas: docs/model.md sections 6.2 and 8.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal
from scipy.optimize import brentq

from controllers.pid import (
    DiscreteStateSpace,
    PIDGains,
    frequency_response,
    loop_shaped_pid,
    transfer_function,
    tustin,
)
from plants.parameters import BeamParameters

M = BeamParameters().mass
TS = 1e-4
WC = 2.0 * math.pi * 100.0
GAINS = loop_shaped_pid(M)


def rigid_loop(omega: np.ndarray | float) -> np.ndarray:
    """C(j w) P_rb(j w) with the rigid body P_rb = 1/(m s^2)."""
    omega = np.atleast_1d(np.asarray(omega, dtype=float))
    return frequency_response(GAINS, omega) / (M * (1j * omega) ** 2)


def discrete_response(system: DiscreteStateSpace, z: np.ndarray) -> np.ndarray:
    """C (zI - A)^-1 B + D of a SISO discrete state space at the points z."""
    A, B, C, D = system
    return np.array([(C @ np.linalg.solve(zk * np.eye(A.shape[0]) - A, B) + D)[0, 0] for zk in z])


def test_unit_rigid_body_loop_gain_at_crossover() -> None:
    """|C(j w_c) P_rb(j w_c)| = 1 at 100 Hz, and it is the only unit-gain crossing."""
    assert abs(rigid_loop(WC)[0]) == pytest.approx(1.0, rel=1e-13)
    gain = np.abs(rigid_loop(2 * math.pi * np.logspace(0, 3.7, 2000)))
    assert np.count_nonzero(np.diff(np.sign(gain - 1.0))) == 1


def test_zeros_and_poles_are_where_the_design_puts_them() -> None:
    """Zeros at w_c/10 (integrator) and w_c/3 (lead); poles at 0, 3 w_c and the low-pass pair."""
    num, den = transfer_function(GAINS)
    np.testing.assert_allclose(np.sort(-np.roots(num)), [WC / 10, WC / 3], rtol=1e-12)
    poles = np.roots(den)
    real = np.sort(-poles[np.abs(poles.imag) < 1e-9 * WC].real)
    np.testing.assert_allclose(real, [0.0, 3 * WC], atol=1e-9 * WC, rtol=1e-12)
    pair = poles[poles.imag > 1e-9 * WC][0]
    assert abs(pair) == pytest.approx(6 * WC, rel=1e-12)
    assert -pair.real / abs(pair) == pytest.approx(0.7, rel=1e-12)


def test_phase_margin_is_the_lead_less_integrator_and_lowpass_losses() -> None:
    """PM = asin((9 - 1)/(9 + 1)) (lead ratio 3 each side) - atan(1/10) - low-pass phase at w_c."""
    lead = math.asin(8 / 10)  # the textbook maximum of a lead with pole/zero ratio 9
    assert math.degrees(lead) == pytest.approx(53.13, abs=5e-3)
    integrator = math.atan(1 / 10)
    lowpass = math.atan2(2 * 0.7 / 6, 1 - 1 / 36)
    expected = math.degrees(lead - integrator - lowpass)
    crossover = brentq(lambda w: abs(rigid_loop(w)[0]) - 1.0, WC / 10, WC * 10, xtol=1e-12)
    assert crossover == pytest.approx(WC, rel=1e-10)
    phase_margin = 180.0 + math.degrees(np.angle(rigid_loop(crossover)[0]))
    assert phase_margin == pytest.approx(expected, abs=1e-8)
    assert phase_margin == pytest.approx(33.92, abs=5e-3)


def test_explicit_gains_are_the_parallel_form() -> None:
    """C(s) = (kp + ki/s + kd s/(1 + s/w_d)) w_lp^2/(s^2 + 2 zeta w_lp s + w_lp^2)."""
    gains = PIDGains(kp=2e4, ki=3e5, kd=40.0, derivative_pole=2e3, lowpass=5e3, lowpass_damping=0.5)
    omega = np.logspace(0, 4.5, 50)
    s = 1j * omega
    pid = gains.kp + gains.ki / s + gains.kd * s / (1 + s / gains.derivative_pole)
    lowpass = gains.lowpass**2 / (s**2 + 2 * 0.5 * gains.lowpass * s + gains.lowpass**2)
    np.testing.assert_allclose(frequency_response(gains, omega), pid * lowpass, rtol=1e-12)


def _bilinear_response(fs: float, omega: np.ndarray) -> np.ndarray:
    """C(z) from scipy.signal.bilinear (s = 2 fs (z - 1)/(z + 1)) at z = exp(j omega Ts)."""
    numd, dend = scipy.signal.bilinear(*transfer_function(GAINS), fs=fs)
    return scipy.signal.freqz(numd, dend, worN=omega * TS)[1]


def test_tustin_matches_scipy_bilinear() -> None:
    """The discrete state space has the frequency response of scipy's bilinear transform."""
    omega = np.logspace(0, math.log10(0.99 * math.pi / TS), 200)
    z = np.exp(1j * omega * TS)
    np.testing.assert_allclose(
        discrete_response(tustin(GAINS, TS), z), _bilinear_response(1 / TS, omega), rtol=1e-7
    )


def test_prewarped_tustin_is_exact_at_crossover() -> None:
    """Prewarped at 100 Hz: C(e^{j w_c Ts}) = C(j w_c); s = (w_c/tan(w_c Ts/2)) (z - 1)/(z + 1)."""
    prewarped = tustin(GAINS, TS, prewarp_hz=100.0)
    at_crossover = discrete_response(prewarped, np.exp([1j * WC * TS]))[0]
    assert at_crossover == pytest.approx(frequency_response(GAINS, [WC])[0], rel=1e-11)
    plain = discrete_response(tustin(GAINS, TS), np.exp([1j * WC * TS]))[0]
    assert abs(plain / at_crossover - 1.0) > 1e-5  # the plain map is off there
    omega = np.logspace(0, math.log10(0.99 * math.pi / TS), 50)
    fs = WC / (2 * math.tan(WC * TS / 2))
    np.testing.assert_allclose(
        discrete_response(prewarped, np.exp(1j * omega * TS)),
        _bilinear_response(fs, omega),
        rtol=1e-7,
    )


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: loop_shaped_pid(-1.0), "mass"),
        (lambda: tustin(GAINS, 0.0), "Ts"),
        (lambda: tustin(GAINS, TS, prewarp_hz=6e3), "Nyquist"),
        (lambda: PIDGains(1.0, 1.0, 1.0, derivative_pole=-5.0, lowpass=1e3), "derivative_pole"),
    ],
)
def test_invalid_arguments_are_rejected(call: object, match: str) -> None:
    """Non-physical masses, sample times, prewarp frequencies and corner frequencies."""
    with pytest.raises(ValueError, match=match):
        call()  # type: ignore[operator]
