"""The PID's realisation and Tustin map, written with numpy and scipy.linalg so that building a
PID does not import scipy.signal (~1.2 s), give what scipy.signal gives, to the bit."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from controllers.pid import PIDGains, bilinear, companion_form, loop_shaped_pid, transfer_function

GAINS = [
    loop_shaped_pid(0.4656),
    loop_shaped_pid(2.0, crossover_hz=40.0, lead_ratio=2.0, integrator_ratio=5.0),
    PIDGains(kp=3.0, ki=10.0),
    PIDGains(kp=1.0, kd=0.01, derivative_pole=500.0),
    PIDGains(kp=2.0, ki=1.0, kd=0.1, derivative_pole=1e3, lowpass=3e3, lowpass_damping=0.5),
]


@pytest.mark.parametrize("gains", GAINS)
@pytest.mark.parametrize("dt", [1e-4, 3.7e-3])
def test_the_pid_realisation_is_scipy_signals_to_the_bit(gains: PIDGains, dt: float) -> None:
    num, den = transfer_function(gains)
    ours = companion_form(num, den)
    theirs = scipy.signal.tf2ss(num, den)
    for a, b in zip(ours, theirs, strict=True):
        np.testing.assert_array_equal(a, b)
    discrete = scipy.signal.cont2discrete(theirs, dt, method="bilinear")[:4]
    for a, b in zip(bilinear(ours, dt), discrete, strict=True):
        np.testing.assert_array_equal(a, b)


def test_a_numerator_with_negligible_leading_terms_is_trimmed_as_scipy_does() -> None:
    num, den = np.array([1e-16, 2.0, 3.0]), np.array([2.0, 3.0, 5.0])
    with pytest.warns(scipy.signal.BadCoefficients):
        theirs = scipy.signal.tf2ss(num, den)
    for a, b in zip(companion_form(num, den), theirs, strict=True):
        np.testing.assert_array_equal(a, b)
