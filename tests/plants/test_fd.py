"""Finite-difference beam plant checked against the mathematics (docs/model.md sections 1-3, 9)."""

from __future__ import annotations

import warnings
from collections.abc import Callable

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from plants import fd
from plants.parameters import BeamParameters

from .helpers import fd_static_deflection

PARAMS = BeamParameters()
TS = 1e-4


def analytic_omega(params: BeamParameters, count: int) -> np.ndarray:
    """Flexible eigenfrequencies: tan(bL) + tanh(bL) = 0 has one root in each ((i -+ 1/2) pi)."""
    roots = [
        brentq(lambda x: np.tan(x) + np.tanh(x), (i - 0.5) * np.pi + 1e-9, (i + 0.5) * np.pi - 1e-9)
        for i in range(1, count + 1)
    ]
    return (np.array(roots) / params.L) ** 2 * np.sqrt(params.EI / params.rhoA)


def analytic_static(params: BeamParameters, r: np.ndarray) -> np.ndarray:
    """Static deflection per unit force minus the rigid motion: EI y'''' = -1/L, zero mean."""
    L = params.L
    shape = (-(r**4) / (24 * L) + r**3 / 6 - L * r**2 / 4) / params.EI
    mean = (-(L**3) / 120 + L**3 / 24 - L**3 / 12) / params.EI
    return shape - mean


def observed_orders(errors: np.ndarray) -> np.ndarray:
    """log2 of successive error ratios under grid halving."""
    errors = np.abs(np.asarray(errors))
    return np.log2(errors[:-1] / errors[1:])


def oscillator_rhs(omega: float, zeta: float, force: float) -> Callable[..., list[float]]:
    """Right side of eta'' + 2 zeta omega eta' + omega^2 eta = force, for solve_ivp."""
    return lambda _, x: [x[1], force - omega**2 * x[0] - 2 * zeta * omega * x[1]]


def quiet_stepper(
    params: BeamParameters, n_intervals: int, Ts: float, substeps: int
) -> fd.FDStepper:
    """A CN stepper built without the coarse-substeps warning (the tests choose h on purpose)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fd.fd_cn_stepper(params, n_intervals, Ts, substeps=substeps)


def test_analytic_roots_match_model_table() -> None:
    beta_L = np.sqrt(analytic_omega(PARAMS, 3) / np.sqrt(PARAMS.EI / PARAMS.rhoA)) * PARAMS.L
    np.testing.assert_allclose(beta_L, [2.3650, 5.4978, 8.6394], atol=1e-4)


def test_frequencies_converge_at_second_order() -> None:
    exact = analytic_omega(PARAMS, 3)
    errors = np.array([fd.fd_modes(PARAMS, n).omega[:3] / exact - 1 for n in (50, 100, 200)])
    assert abs(errors[1, 0]) < 2e-4
    np.testing.assert_allclose(observed_orders(errors), 2.0, atol=0.05)


def test_matrices_conserve_momentum_exactly() -> None:
    beam = fd.fd_beam_matrices(PARAMS, 40)
    rng = np.random.default_rng(1)
    for _ in range(5):
        y, v, u = rng.normal(size=beam.r.size), rng.normal(size=beam.r.size), rng.normal()
        forces = beam.b * u - beam.K @ y - beam.damping_matrix @ v
        scale = abs(u) + np.abs(beam.K) @ np.abs(y) + np.abs(beam.damping_matrix) @ np.abs(v)
        acceleration = forces / beam.mass
        assert abs(beam.mass @ acceleration - u) <= 1e-13 * scale.sum()
    assert beam.b.sum() == 1.0
    np.testing.assert_allclose(beam.total_mass, PARAMS.mass, rtol=1e-14)


def test_rigid_mode_is_the_null_space() -> None:
    beam = fd.fd_beam_matrices(PARAMS, 40)
    np.testing.assert_array_equal(beam.K, beam.K.T)
    np.testing.assert_allclose(
        beam.K @ np.ones(beam.r.size), 0.0, atol=1e-15 * np.abs(beam.K).max()
    )
    eigenvalues = np.linalg.eigvalsh(beam.K / np.abs(beam.K).max())
    assert abs(eigenvalues[0]) < 1e-12 < eigenvalues[1]


def test_modes_are_mass_normalised_and_flexible() -> None:
    beam, modes = fd.fd_beam_matrices(PARAMS, 60), fd.fd_modes(PARAMS, 60)
    phi = modes.shapes
    assert phi.shape == (61, 60)
    assert np.all(np.diff(modes.omega) > 0)
    np.testing.assert_allclose(phi.T @ (beam.mass[:, None] * phi), np.eye(60), atol=1e-12)
    np.testing.assert_allclose(phi.T @ beam.mass, 0.0, atol=1e-12)
    scale = modes.omega[-1] ** 2  # eigen-solver round-off is relative to the largest eigenvalue
    np.testing.assert_allclose(phi.T @ beam.K @ phi, np.diag(modes.omega**2), atol=1e-12 * scale)
    np.testing.assert_allclose(modes.input_gain, phi[0])
    modal_damping = phi.T @ beam.damping_matrix @ phi
    expected = np.diag(2 * modes.zeta * modes.omega)
    np.testing.assert_allclose(modal_damping, expected, atol=1e-12 * expected.max())
    np.testing.assert_allclose(modes.zeta, PARAMS.c_d * modes.omega / (2 * PARAMS.EI))


def test_modal_damping_ratio_list_repeats_its_last_value() -> None:
    omega = np.arange(1.0, 5.0)
    ratios = fd.modal_damping_ratios(PARAMS.with_(damping=(0.1, 0.2)), omega)
    np.testing.assert_array_equal(ratios, [0.1, 0.2, 0.2, 0.2])


def test_static_deflection_converges_at_second_order() -> None:
    r_fine = np.linspace(0, PARAMS.L, 7)
    polynomial = 1e-6 * (-(10 / 24) * r_fine**4 + r_fine**3 - 0.9 * r_fine**2 + 81 / 1250)
    np.testing.assert_allclose(analytic_static(PARAMS, r_fine), polynomial, rtol=1e-12, atol=1e-20)
    errors = []
    for n in (30, 60, 120):
        r, y = fd_static_deflection(PARAMS, n)
        errors.append(np.abs(y - analytic_static(PARAMS, r)).max())
    assert errors[-1] < 1e-4 * np.abs(polynomial).max()
    np.testing.assert_allclose(observed_orders(errors), 2.0, atol=0.05)


def test_static_deflection_is_the_full_modal_sum() -> None:
    _, y = fd_static_deflection(PARAMS, 40)
    modes = fd.fd_modes(PARAMS, 40)
    modal_sum = modes.shapes @ (modes.input_gain / modes.omega**2)
    np.testing.assert_allclose(y, modal_sum, atol=1e-9 * np.abs(y).max())


def test_hermite_reproduces_cubics_and_their_slopes() -> None:
    r = fd.fd_beam_matrices(PARAMS, 12).r
    coefficients = np.array([0.3, -1.2, 2.0, -0.7])
    values = np.polyval(coefficients, r)
    slope = np.polyder(coefficients)
    for r_p in np.concatenate((np.linspace(0, PARAMS.L, 37), r)):
        weights, derivative = fd.hermite_output_row(r, r_p)
        assert weights @ values == pytest.approx(np.polyval(coefficients, r_p), abs=1e-13)
        assert derivative @ values == pytest.approx(np.polyval(slope, r_p), abs=1e-12)


def test_hermite_weights_are_c1_across_nodes() -> None:
    r = fd.fd_beam_matrices(PARAMS, 10).r
    eps = 1e-10
    for node in r[1:-1]:
        left, right = fd.hermite_output_row(r, node - eps), fd.hermite_output_row(r, node + eps)
        np.testing.assert_allclose(left[0], right[0], atol=1e-8)
        np.testing.assert_allclose(left[1], right[1], atol=1e-6)
    with pytest.raises(ValueError, match="outside"):
        fd.hermite_output_row(r, PARAMS.L + 1e-6)


def test_modal_zoh_matches_ode_solution_over_one_sample() -> None:
    zoh = fd.fd_modal_zoh(PARAMS, 50, TS)
    modes, u = zoh.modes, 0.7
    x0 = np.array([2e-8, -3e-4])
    for i in (0, 1, 4):
        solution = solve_ivp(
            oscillator_rhs(modes.omega[i], modes.zeta[i], modes.input_gain[i] * u),
            (0.0, TS),
            x0,
            method="DOP853",
            rtol=1e-10,
            atol=1e-22,
        )
        np.testing.assert_allclose(zoh.Phi[i] @ x0 + zoh.Gamma[i] * u, solution.y[:, -1], rtol=1e-8)
    rigid = zoh.rigid_Phi @ np.array([1e-3, 0.1]) + zoh.rigid_Gamma * u
    expected = [1e-3 + 0.1 * TS + u * TS**2 / (2 * PARAMS.mass), 0.1 + u * TS / PARAMS.mass]
    np.testing.assert_allclose(rigid, expected, rtol=1e-14)


def test_stepper_frequency_error_matches_cn_theory() -> None:
    undamped = PARAMS.with_(c_d=0.0)
    modes = fd.fd_modes(undamped, 30)
    beam = fd.fd_beam_matrices(undamped, 30)
    shape, omega = modes.shapes[:, 0], modes.omega[0]
    for h in (TS, TS / 4):
        stepper = quiet_stepper(undamped, 30, h, 1)
        _, q, v = fd.fd_cn_step(stepper, np.zeros(2), shape, np.zeros_like(shape), 0.0)
        angle = np.arctan2(-(shape @ (beam.mass * v)) / omega, shape @ (beam.mass * q))
        measured = 1 - angle / (omega * h)  # round-off ~1e-11 from the FD mode's residual
        assert measured == pytest.approx(fd.cn_frequency_error(omega, h), abs=1e-9)
    assert fd.cn_frequency_error(7.2e3, TS) == pytest.approx(0.040, abs=1e-3)


def test_stepper_warns_naming_the_substeps_needed() -> None:
    with pytest.warns(UserWarning, match="use substeps >= 7"):
        fd.fd_cn_stepper(PARAMS, 20, TS, substeps=1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fd.fd_cn_stepper(PARAMS, 20, TS, substeps=7)
    with pytest.raises(ValueError, match="Kelvin-Voigt"):
        fd.fd_cn_stepper(PARAMS.with_(damping=(0.15,)), 20, TS)


def test_stepper_converges_to_exact_modal_zoh_at_second_order() -> None:
    n, forces = 20, (1.0, 0.5, -1.0, 0.0, 0.3)
    zoh = fd.fd_modal_zoh(PARAMS, n, TS)
    mass = fd.fd_beam_matrices(PARAMS, n).mass
    eta, rigid_exact = np.zeros((n, 2)), np.zeros(2)
    for u in forces:
        eta = np.einsum("nij,nj->ni", zoh.Phi, eta) + zoh.Gamma * u
        rigid_exact = zoh.rigid_Phi @ rigid_exact + zoh.rigid_Gamma * u
    q_exact = zoh.modes.shapes @ eta[:, 0]
    errors = []
    for substeps in (16, 32, 64):
        stepper = quiet_stepper(PARAMS, n, TS, substeps)
        rigid, q, v = np.zeros(2), np.zeros(n + 1), np.zeros(n + 1)
        for u in forces:
            rigid, q, v = fd.fd_cn_step(stepper, rigid, q, v, u)
        errors.append(np.sqrt(mass @ (q - q_exact) ** 2 / (mass @ q_exact**2)))
        assert abs(mass @ q) < 1e-12 * np.sqrt(mass @ q**2) * np.sqrt(mass.sum())
        np.testing.assert_allclose(rigid, rigid_exact, rtol=1e-13)
    assert errors[-1] < 1e-3
    np.testing.assert_allclose(observed_orders(errors), 2.0, atol=0.15)


def test_banded_matvec_matches_dense() -> None:
    beam = fd.fd_beam_matrices(PARAMS, 9)
    x = np.random.default_rng(2).normal(size=beam.r.size)
    np.testing.assert_allclose(fd.symmetric_banded_matvec(beam.K_banded, x), beam.K @ x, rtol=1e-13)


def test_rejects_too_coarse_grids() -> None:
    with pytest.raises(ValueError, match="n_intervals"):
        fd.fd_beam_matrices(PARAMS, 3)
