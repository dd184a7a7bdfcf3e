"""Margins of the sampled default loop against independent computations (docs/model.md 6.2, 6b, 8).

Independent references: python-control on the same loop (skipped when absent), and scipy alone:
each mode ZOH-discretised as its own second-order transfer function and summed, the controller
from scipy.signal.bilinear, margins read off a very dense grid by interpolation.
"""

from __future__ import annotations

import math
import warnings
from functools import cache

import numpy as np
import pytest
import scipy.signal

from controllers.margins import LoopMargins, unstable_positions
from controllers.pid import DiscreteStateSpace, loop_shaped_pid, transfer_function, tustin
from plants.lti import modal_state_space
from plants.modes import beam_modes
from plants.parameters import BeamParameters

from .helpers import loop_margins

PARAMS = BeamParameters()
TS = 1e-4
N_MODES = 5
GAINS = loop_shaped_pid(PARAMS.mass)
CONTROLLER = tustin(GAINS, TS)
POSITIONS = (0.0, 0.1, 0.2)


@cache
def margins() -> tuple[LoopMargins, ...]:
    """The default loop's margins at the three positions, computed once."""
    return tuple(loop_margins(PARAMS, CONTROLLER, TS, POSITIONS, N_MODES))


def _zoh_response(num: np.ndarray, den: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Response at e^{j omega Ts} of the ZOH discretisation of the continuous num/den."""
    numd, dend, _ = scipy.signal.cont2discrete((num, den), TS, method="zoh")
    return scipy.signal.freqz(numd.ravel(), dend, worN=omega * TS)[1]


def scipy_loop(r_p: float, omega: np.ndarray) -> np.ndarray:
    """L = C(z) P(z): P summed over the rigid body and each mode's own ZOH, C by bilinear."""
    modes = beam_modes(PARAMS, N_MODES)
    plant = _zoh_response(np.array([1.0 / PARAMS.mass]), np.array([1.0, 0.0, 0.0]), omega)
    for w, z, c in zip(modes.omega, modes.zeta, modes.compliance(r_p), strict=True):
        plant += _zoh_response(np.array([c * w**2]), np.array([1.0, 2 * z * w, w**2]), omega)
    numd, dend = scipy.signal.bilinear(*transfer_function(GAINS), fs=1 / TS)
    return scipy.signal.freqz(numd, dend, worN=omega * TS)[1] * plant


def _crossing(omega: np.ndarray, f: np.ndarray, i: int) -> tuple[float, float]:
    """Linear interpolation (fraction, omega) of the zero of f between grid points i, i + 1."""
    fraction = f[i] / (f[i] - f[i + 1])
    return fraction, omega[i] + fraction * (omega[i + 1] - omega[i])


def grid_margins(r_p: float) -> tuple[float, float, float]:
    """(gain margin, phase margin deg, modulus margin) of scipy_loop on a dense grid."""
    omega = np.logspace(math.log10(2 * math.pi), math.log10(math.pi / TS), 200_001)
    loop = scipy_loop(r_p, omega)
    log_gain = np.log(np.abs(loop))
    phase_margins = []
    for i in np.flatnonzero(np.diff(np.sign(log_gain))):
        fraction, _ = _crossing(omega, log_gain, i)
        angle = np.angle(loop[i]) + fraction * np.angle(loop[i + 1] / loop[i])
        phase_margins.append(np.remainder(math.degrees(angle), 360.0) - 180.0)
    gain_margins = []
    for i in np.flatnonzero(np.diff(np.sign(loop.imag))):
        fraction, _ = _crossing(omega, loop.imag, i)
        value = loop[i].real + fraction * (loop[i + 1].real - loop[i].real)
        if value < 0.0:
            gain_margins.append(-1.0 / value)
    gm = min(gain_margins, key=lambda g: abs(math.log(g)))
    pm = min(phase_margins, key=abs)
    return gm, pm, float(np.abs(1.0 + loop).min())


@pytest.mark.parametrize("index", range(len(POSITIONS)))
def test_margins_match_a_dense_scipy_grid(index: int) -> None:
    """Gain, phase and modulus margins agree with interpolation on 200k scipy points."""
    result = margins()[index]
    gm, pm, mm = grid_margins(POSITIONS[index])
    assert result.gain_margin == pytest.approx(gm, rel=1e-6)
    assert result.phase_margin_deg == pytest.approx(pm, abs=1e-5)
    assert result.modulus_margin == pytest.approx(mm, rel=1e-8)


@pytest.mark.parametrize("index", range(len(POSITIONS)))
def test_margins_match_python_control(index: int) -> None:
    """The same loop through python-control: margins, crossover frequencies, closed-loop poles."""
    control = pytest.importorskip("control")
    plant = modal_state_space(PARAMS, N_MODES, POSITIONS[index])
    plant_d = control.sample_system(control.ss(plant.A, plant.B, plant.C, plant.D), TS, "zoh")
    controller = control.sample_system(control.tf(*transfer_function(GAINS)), TS, "tustin")
    loop = control.series(controller, plant_d)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # its fallback from the polynomial method is announced
        gm, pm, mm, w_gm, w_pm, w_mm = control.stability_margins(loop)
    radius = max(abs(control.feedback(loop, 1).poles()))
    result = margins()[index]
    assert result.gain_margin == pytest.approx(gm, rel=1e-6)
    assert result.phase_margin_deg == pytest.approx(pm, abs=1e-5)
    assert result.modulus_margin == pytest.approx(mm, rel=1e-6)
    hz = np.array([w_gm, w_pm, w_mm]) / (2 * math.pi)
    found = [result.gain_margin_hz, result.crossover_hz, result.modulus_margin_hz]
    np.testing.assert_allclose(found, hz, rtol=1e-4)
    assert result.spectral_radius == pytest.approx(radius, rel=1e-9)
    assert result.stable


def test_phase_margin_is_the_rigid_one_less_the_zoh_delay() -> None:
    """Sampling costs the 33.92 deg rigid-body margin about w_c Ts/2 (1.8 deg) at 100 Hz."""
    delay = math.degrees(2 * math.pi * 100.0 * TS / 2)
    for result in margins():
        assert result.phase_margin_deg == pytest.approx(33.92 - delay, abs=0.3)
        assert result.crossover_hz == pytest.approx(100.0, abs=1.5)


def _scaled(controller: DiscreteStateSpace, factor: float) -> DiscreteStateSpace:
    """The controller with its gain multiplied by factor."""
    A, B, C, D = controller
    return DiscreteStateSpace(A, B, factor * C, factor * D)


def test_gain_margin_is_where_the_loop_goes_unstable() -> None:
    """Eigenvalues and frequency response agree: raising the gain past the margin destabilises."""
    for r_p, result in zip(POSITIONS, margins(), strict=True):
        assert result.gain_margin > 1.0
        below = _scaled(CONTROLLER, 0.99 * result.gain_margin)
        above = _scaled(CONTROLLER, 1.01 * result.gain_margin)
        assert unstable_positions(PARAMS, below, TS, [r_p], N_MODES) == []
        assert unstable_positions(PARAMS, above, TS, [r_p], N_MODES) == [r_p]


def test_default_loop_is_stable_along_the_beam() -> None:
    """No frozen r_p on the beam destabilises the default loop (5 modes, Kelvin-Voigt)."""
    assert unstable_positions(PARAMS, CONTROLLER, TS, np.linspace(0.0, PARAMS.L, 13)) == []
