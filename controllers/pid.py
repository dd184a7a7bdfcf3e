"""The feedback controller: PID with lead and second-order low-pass (docs/model.md sections 6.2, 8).

C(s) = (kp + ki/s + kd s/(1 + s/w_d)) w_lp^2/(s^2 + 2 zeta_lp w_lp s + w_lp^2). Loop shaping
sets it as the series K (1 + w_i/s) (1 + s/w_z)/(1 + s/w_p) times the low-pass, with w_z and w_p
a lead ratio below and above the crossover w_c, w_i a ratio below it, and K such that the loop
with the rigid body 1/(m s^2) has unit gain at w_c. Explicit gains may drop terms: ki = 0 (no
integrator), kd = 0 (no derivative, no w_d), no low-pass; the order of C(s) follows. Discretised
by Tustin at the sample time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]


class DiscreteStateSpace(NamedTuple):
    """x[k+1] = A x[k] + B e[k], u[k] = C x[k] + D e[k] (SISO, 2-D arrays)."""

    A: FloatArray
    B: FloatArray
    C: FloatArray
    D: FloatArray


@dataclass(frozen=True)
class PIDGains:
    """Parallel PID gains, derivative filter pole w_d [rad/s] and the low-pass [rad/s, -].

    A zero gain drops its term; kd != 0 needs derivative_pole (kd s alone is improper), which
    is unused when kd = 0; lowpass None means no low-pass.
    """

    kp: float = 0.0
    ki: float = 0.0
    kd: float = 0.0
    derivative_pole: float | None = None
    lowpass: float | None = None
    lowpass_damping: float = 0.7

    def __post_init__(self) -> None:
        if self.kd != 0.0 and self.derivative_pole is None:
            raise ValueError("derivative_pole must be given with kd: kd s alone is improper")
        for name in ("kp", "ki", "kd"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)!r}")
        for name in ("derivative_pole", "lowpass", "lowpass_damping"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")


def _series_pid(
    K: float, integrator: float, zero: float, pole: float, lowpass: float, damping: float
) -> PIDGains:
    """Parallel gains of K (1 + w_i/s)(1 + s/w_z)/(1 + s/w_p) (matching powers of s)."""
    kp = K * (1.0 + integrator / zero - integrator / pole)
    return PIDGains(kp, K * integrator, K / zero - kp / pole, pole, lowpass, damping)


def loop_shaped_pid(
    mass: float,
    crossover_hz: float = 100.0,
    lead_ratio: float = 3.0,
    integrator_ratio: float = 10.0,
    lowpass_ratio: float = 6.0,
    lowpass_damping: float = 0.7,
) -> PIDGains:
    """The PID of docs/model.md 6.2: lead zero w_c/ratio, pole w_c ratio, unit rigid loop gain."""
    positive = {
        "mass": mass,
        "crossover_hz": crossover_hz,
        "lead_ratio": lead_ratio,
        "integrator_ratio": integrator_ratio,
        "lowpass_ratio": lowpass_ratio,
    }
    for name, value in positive.items():
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    wc = 2.0 * math.pi * crossover_hz
    shape = (wc / integrator_ratio, wc / lead_ratio, wc * lead_ratio, wc * lowpass_ratio)
    unit = _series_pid(1.0, *shape, lowpass_damping)
    gain = mass * wc**2 / abs(complex(frequency_response(unit, [wc])[0]))
    return _series_pid(gain, *shape, lowpass_damping)


def _terms(gains: PIDGains) -> list[tuple[FloatArray, FloatArray]]:
    """The non-zero (num, den) terms of the parallel PID: kp, ki/s, kd w_d s/(s + w_d)."""
    terms = []
    if gains.kp != 0.0:
        terms.append((np.array([gains.kp]), np.array([1.0])))
    if gains.ki != 0.0:
        terms.append((np.array([gains.ki]), np.array([1.0, 0.0])))
    if gains.kd != 0.0:
        wd = float(gains.derivative_pole)  # type: ignore[arg-type]  # checked with kd
        terms.append((np.array([gains.kd * wd, 0.0]), np.array([1.0, wd])))
    return terms


def transfer_function(gains: PIDGains) -> tuple[FloatArray, FloatArray]:
    """(num, den) of C(s), highest power first, den monic, of the order its terms need."""
    num, den = np.array([0.0]), np.array([1.0])
    for term_num, term_den in _terms(gains):
        num = np.polyadd(np.polymul(num, term_den), np.polymul(term_num, den))
        den = np.polymul(den, term_den)
    num = np.trim_zeros(num, "f") if np.any(num) else np.array([0.0])
    if gains.lowpass is None:
        return num, den
    wl, z = gains.lowpass, gains.lowpass_damping
    return wl**2 * num, np.polymul(den, [1.0, 2.0 * z * wl, wl**2])


def frequency_response(gains: PIDGains, omega: ArrayLike) -> ComplexArray:
    """C(j omega) at angular frequencies omega [rad/s]."""
    num, den = transfer_function(gains)
    s = 1j * np.asarray(omega, dtype=float)
    return np.polyval(num, s) / np.polyval(den, s)


def companion_form(num: FloatArray, den: FloatArray) -> tuple[FloatArray, ...]:
    """The controllable companion realisation of num/den (a proper one, den of degree >= 1),
    as scipy.signal.tf2ss gives it, to the bit (tested): numerator columns within 1e-14 of
    zero after normalising dropped, then zero-padded. Here because importing scipy.signal
    costs ~1.2 s of every process that builds a PID."""
    den = np.trim_zeros(np.asarray(den, dtype=float), "f")
    num, den = np.atleast_1d(np.asarray(num, dtype=float)) / den[0], den / den[0]
    leading = int(np.argmax(np.abs(num) > 1e-14)) if np.any(np.abs(num) > 1e-14) else num.size - 1
    num = np.concatenate([np.zeros(den.size - num.size + leading), num[leading:]])
    n = den.size - 1
    A = np.vstack([-den[None, 1:], np.eye(n - 1, n)])
    return A, np.eye(n, 1), num[None, 1:] - num[0] * den[None, 1:], np.array([[num[0]]])


def bilinear(system: tuple[FloatArray, ...], dt: float) -> tuple[FloatArray, ...]:
    """Tustin's map of a continuous (A, B, C, D) at dt, as scipy.signal.cont2discrete(...,
    method="bilinear") computes it (the same solves, to the bit)."""
    A, B, C, D = system
    ima = np.eye(A.shape[0]) - 0.5 * dt * A
    Ad = scipy.linalg.solve(ima, np.eye(A.shape[0]) + 0.5 * dt * A)
    Bd = scipy.linalg.solve(ima, dt * B)
    Cd = scipy.linalg.solve(ima.transpose(), C.transpose()).transpose()
    return Ad, Bd, Cd, D + 0.5 * np.dot(C, Bd)


def _balanced_state_space(num: FloatArray, den: FloatArray) -> tuple[FloatArray, ...]:
    """A realisation of num/den with states scaled by powers of 2 to balance [[A, B], [C, 0]].

    The companion form spans 30 decades here; the balanced one keeps rounding small.
    """
    A, B, C, D = companion_form(num, den)
    n = A.shape[0]
    augmented = np.block([[A, B], [C, np.zeros((1, 1))]])
    _, (scale, _) = scipy.linalg.matrix_balance(augmented, permute=False, separate=True)
    state, signal = scale[:n], scale[n]
    return A * state / state[:, None], B * signal / state[:, None], C * state / signal, D


def tustin(gains: PIDGains, Ts: float, prewarp_hz: float | None = None) -> DiscreteStateSpace:
    """Tustin (bilinear) discretisation at Ts; with prewarp_hz, exact at that frequency.

    Prewarping maps s = (w0/tan(w0 Ts/2)) (z - 1)/(z + 1): the plain bilinear map of scipy at
    the equivalent sample time 2 tan(w0 Ts/2)/w0 (the discrete system still runs at Ts).
    """
    if not (math.isfinite(Ts) and Ts > 0.0):
        raise ValueError(f"sample time Ts must be finite and > 0, got {Ts!r}")
    dt = Ts
    if prewarp_hz is not None:
        w0 = 2.0 * math.pi * prewarp_hz
        if not 0.0 < w0 * Ts < math.pi:
            raise ValueError(f"prewarp frequency must lie in (0, Nyquist), got {prewarp_hz!r} Hz")
        dt = 2.0 * math.tan(w0 * Ts / 2.0) / w0
    num, den = transfer_function(gains)
    if len(den) == 1:  # a static gain (P): no state
        return DiscreteStateSpace(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), num[None])
    A, B, C, D = bilinear(_balanced_state_space(num, den), dt)
    return DiscreteStateSpace(*(np.atleast_2d(np.asarray(M, dtype=float)) for M in (A, B, C, D)))
