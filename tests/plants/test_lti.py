"""Frozen-POI LTI models against the closed-form transfer G(s, r) (docs/model.md section 2)."""

from __future__ import annotations

import sys

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
from scipy.signal import StateSpace

from plants.compliance import static_compliance
from plants.lti import frequency_response, modal_state_space, to_control
from plants.modes import beam_modes
from plants.parameters import BeamParameters

PARAMS = BeamParameters()
N_MODES = 6
FREQS_HZ = np.array([30.0, 700.0, 1146.7, 6196.0, 2e4])


def closed_form(params: BeamParameters, n_modes: int, r: float, s: complex) -> complex:
    """G(s, r) = 1/(m s^2) + sum_i c_i(r) w_i^2 / (s^2 + 2 z_i w_i s + w_i^2)."""
    modes = beam_modes(params, n_modes)
    w, z = modes.omega, modes.zeta
    c = modes.shape(0.0) * modes.shape(r) / w**2
    return 1 / (params.mass * s**2) + np.sum(c * w**2 / (s**2 + 2 * z * w * s + w**2))


def evaluate(ss: StateSpace, s: complex) -> np.ndarray:
    """C (sI - A)^-1 B + D of a state space at one complex s, one value per output."""
    a, b, c, d = ss.A, ss.B, ss.C, ss.D
    return (c @ np.linalg.solve(s * np.eye(a.shape[0]) - a, b) + d)[:, 0]


def test_states_follow_model_md() -> None:
    """A has the rigid double integrator and the modal poles -z w +- j w sqrt(1 - z^2)."""
    ss = modal_state_space(PARAMS, N_MODES, 0.1)
    modes = beam_modes(PARAMS, N_MODES)
    w, z = modes.omega, modes.zeta
    expected = np.concatenate([[0, 0], -z * w + 1j * w * np.sqrt(1 - z**2)])
    expected = np.concatenate([expected, np.conj(expected[2:])])
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(ss.A)), np.sort_complex(expected))
    assert ss.B[1, 0] == pytest.approx(1 / PARAMS.mass)
    np.testing.assert_allclose(ss.B[3::2, 0], w**2)
    assert ss.C[0, 0] == 1.0
    np.testing.assert_array_equal(ss.C[0, 1::2], 0.0)


@pytest.mark.parametrize("damping", ["kelvin_voigt", (0.15,) * N_MODES], ids=["kv", "0.15"])
def test_transfer_matches_closed_form_at_each_output(damping: str | tuple[float, ...]) -> None:
    """Every output (POI and sensors) of the state space equals G(s, r) at several frequencies."""
    params = PARAMS.with_(damping=damping)
    positions = [0.13, 0.0, 0.32, params.L]
    ss = modal_state_space(params, N_MODES, positions[0], sensors=positions[1:])
    for f in FREQS_HZ:
        s = 2j * np.pi * f
        expected = [closed_form(params, N_MODES, r, s) for r in positions]
        np.testing.assert_allclose(evaluate(ss, s), expected, rtol=1e-9)


def test_frequency_response_matches_the_state_space() -> None:
    """frequency_response(r, f) is the state space's C (sI - A)^-1 B, per r and frequency."""
    r_values = [0.0, 0.1, 0.2, PARAMS.L]
    response = frequency_response(PARAMS, N_MODES, r_values, FREQS_HZ)
    assert response.shape == (len(r_values), FREQS_HZ.size)
    ss = modal_state_space(PARAMS, N_MODES, r_values[0], sensors=r_values[1:])
    expected = np.array([evaluate(ss, 2j * np.pi * f) for f in FREQS_HZ]).T
    np.testing.assert_allclose(response, expected, rtol=1e-9)


def test_low_frequency_flexible_part_is_the_static_compliance() -> None:
    """G(j w, r) + 1/(m w^2) -> C(r) as w -> 0 (80 modes, 1 Hz << 1.15 kHz)."""
    r = np.linspace(0.0, PARAMS.L, 13)
    w = 2 * np.pi * 1.0
    flexible = frequency_response(PARAMS, 80, r, [1.0])[:, 0] + 1 / (PARAMS.mass * w**2)
    exact = static_compliance(PARAMS, r)
    np.testing.assert_allclose(flexible.real, exact, atol=1e-5 * np.abs(exact).max())
    np.testing.assert_allclose(flexible.imag, 0.0, atol=1e-4 * np.abs(exact).max())


def test_rigid_body_only_and_bad_frequencies() -> None:
    """With no flexible mode G = 1/(m s^2); 0 Hz (infinite rigid-body gain) is an error."""
    response = frequency_response(PARAMS, 0, [0.3], FREQS_HZ)[0]
    np.testing.assert_allclose(response, -1 / (PARAMS.mass * (2 * np.pi * FREQS_HZ) ** 2))
    with pytest.raises(ValueError, match="> 0 Hz"):
        frequency_response(PARAMS, 3, [0.3], [0.0, 10.0])


def test_to_control_without_python_control(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without python-control the error says how to install it."""
    monkeypatch.setitem(sys.modules, "control", None)
    with pytest.raises(ImportError, match=r"pip install ltvff\[control\]"):
        to_control(modal_state_space(PARAMS, 2, 0.1))


def test_to_control_keeps_the_matrices() -> None:
    """python-control's StateSpace holds the same A, B, C, D (skipped if it is not installed)."""
    pytest.importorskip("control")
    ss = modal_state_space(PARAMS, 2, 0.1, sensors=[0.5])
    converted = to_control(ss)
    for name in "ABCD":
        np.testing.assert_array_equal(getattr(converted, name), getattr(ss, name))
