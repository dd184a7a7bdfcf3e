"""The analytic modes against the mathematics of the guided-free beam (docs/model.md section 2)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad_vec
from scipy.optimize import brentq
from scipy.special import roots_legendre

from plants.modes import beam_modes, characteristic, modal_wavenumbers
from plants.parameters import BeamParameters

PARAMS = BeamParameters()
PUBLISHED_BETA_L = [2.3650, 5.4978, 8.6394, 11.7810, 14.9226]


def test_first_wavenumbers_match_published_values() -> None:
    """beta_i L as printed in the paper and docs/model.md section 2, to their four decimals."""
    beta_l = modal_wavenumbers(PARAMS, 5) * PARAMS.L
    np.testing.assert_allclose(beta_l, PUBLISHED_BETA_L, atol=5e-5)


def test_roots_solve_the_characteristic_equation() -> None:
    """tan(beta L) + tanh(beta L) vanishes at every root, to rounding (60 modes)."""
    x = modal_wavenumbers(PARAMS, 60) * PARAMS.L
    np.testing.assert_allclose(np.tan(x) + np.tanh(x), 0.0, atol=1e-12 * x.max())


def test_roots_agree_with_scipy_brentq_to_rounding() -> None:
    """Each of 500 roots within 1e-15 (relative) of scipy's brentq bracketing it at its tightest
    tolerance: an independent solver; the first root and the tail, where tanh is 1, alike."""
    x = modal_wavenumbers(PARAMS, 500) * PARAMS.L
    eps = np.finfo(float).eps
    reference = [
        brentq(characteristic, (i - 0.5) * np.pi, i * np.pi, xtol=1e-300, rtol=4 * eps)
        for i in range(1, 501)
    ]
    np.testing.assert_allclose(x, reference, rtol=1e-15, atol=0.0)
    assert modal_wavenumbers(PARAMS, 0).shape == (0,)


def test_roots_approach_the_asymptote_as_exp_minus_2x() -> None:
    """tan(x0 + d) = -tanh(x0 + d) with tan(x0) = -1 gives d ~ exp(-2 x0): checked for 60 modes."""
    i = np.arange(1, 61)
    x0 = (4 * i - 1) * np.pi / 4
    x = modal_wavenumbers(PARAMS, 60) * PARAMS.L
    np.testing.assert_allclose(x - x0, np.exp(-2 * x0), rtol=0.02, atol=1e-14 * x0.max())


def test_no_root_is_missed() -> None:
    """sin x cosh x + cos x sinh x changes sign exactly once per computed root below the last."""
    x = modal_wavenumbers(PARAMS, 60) * PARAMS.L
    grid = np.linspace(1e-3, x[-1] + np.pi / 4, 200_000)
    f = np.sin(grid) + np.cos(grid) * np.tanh(grid)
    assert np.count_nonzero(np.diff(np.sign(f))) == 60


def test_first_frequency_and_kelvin_voigt_damping() -> None:
    """omega_1 = beta_1^2 sqrt(EI/rhoA) ~ 7.2e3 rad/s (1.15 kHz), zeta_i = c_d omega_i/(2 EI)."""
    modes = beam_modes(PARAMS, 5)
    expected = (PUBLISHED_BETA_L[0] / PARAMS.L) ** 2 * np.sqrt(PARAMS.EI / PARAMS.rhoA)
    assert modes.omega[0] == pytest.approx(expected, rel=5e-5)
    assert modes.omega[0] == pytest.approx(7.2e3, rel=0.01)
    assert modes.omega[0] / (2 * np.pi) == pytest.approx(1.15e3, rel=0.01)
    assert modes.zeta[0] == pytest.approx(0.010, rel=0.01)
    np.testing.assert_allclose(modes.zeta, PARAMS.c_d * modes.omega / (2 * PARAMS.EI))


def test_damping_list_is_used_and_must_cover_every_mode() -> None:
    """A given list of ratios is taken per mode; a short list is an error naming the counts."""
    listed = PARAMS.with_(damping=(0.15, 0.1, 0.05))
    np.testing.assert_array_equal(beam_modes(listed, 2).zeta, [0.15, 0.1])
    with pytest.raises(ValueError, match="5 modes need 5 damping ratios, got 3"):
        beam_modes(listed, 5)


def test_shapes_are_mass_orthonormal_and_orthogonal_to_the_rigid_mode() -> None:
    """rhoA int phi_i phi_j dr = delta_ij for 20 modes plus the rigid mode 1/sqrt(m)."""
    modes = beam_modes(PARAMS, 20)

    def gram_integrand(r: float) -> np.ndarray:
        phi = np.append(modes.shape(r), 1.0 / np.sqrt(PARAMS.mass))
        return PARAMS.rhoA * np.outer(phi, phi)

    gram, error = quad_vec(gram_integrand, 0.0, PARAMS.L, epsabs=1e-12, epsrel=1e-12)
    assert error < 1e-9
    np.testing.assert_allclose(gram, np.eye(21), atol=1e-9)


def test_shapes_satisfy_the_boundary_conditions() -> None:
    """phi'(0) = 0 (guided), phi''(L) = phi'''(L) = 0 (free), relative to k beta^n (60 modes)."""
    modes = beam_modes(PARAMS, 60)
    for r, order in [(0.0, 1), (PARAMS.L, 2), (PARAMS.L, 3)]:
        scale = modes.k * modes.beta**order
        np.testing.assert_allclose(modes.shape_derivative(r, order) / scale, 0.0, atol=1e-12)


def test_shapes_solve_the_beam_equation() -> None:
    """phi'''' = beta^4 phi, so EI phi'''' = rhoA omega^2 phi, on the whole beam."""
    modes = beam_modes(PARAMS, 30)
    r = np.linspace(0.0, PARAMS.L, 101)
    np.testing.assert_allclose(
        modes.shape_derivative(r, 4),
        modes.beta[:, None] ** 4 * modes.shape(r),
        atol=1e-11 * (modes.k * modes.beta**4).max(),
    )


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_shape_derivatives_match_finite_differences(order: int) -> None:
    """d/dr of the (order-1)-th derivative by central differences equals the order-th one."""
    modes = beam_modes(PARAMS, 10)
    r, h = np.linspace(0.01, PARAMS.L - 0.01, 41), 1e-6
    lower = modes.shape_derivative(r + h, order - 1) - modes.shape_derivative(r - h, order - 1)
    scale = (modes.k * modes.beta**order)[:, None]
    np.testing.assert_allclose(
        lower / (2 * h) / scale, modes.shape_derivative(r, order) / scale, atol=1e-6
    )


def test_shapes_stay_finite_and_normalised_beyond_cosh_overflow() -> None:
    """At 300 modes (beta L ~ 940 > 710) shapes are finite, unit-mass and |phi(L)| -> 2/sqrt(m)."""
    modes = beam_modes(PARAMS, 300)
    nodes, weights = roots_legendre(1200)
    r = PARAMS.L * (nodes + 1) / 2
    phi = modes.shape(r)
    assert np.all(np.isfinite(phi))
    mass_norm = PARAMS.rhoA * (phi[-5:] ** 2 @ weights) * PARAMS.L / 2
    np.testing.assert_allclose(mass_norm, 1.0, rtol=1e-10)
    tip, root = modes.shape([PARAMS.L, 0.0])[-5:].T
    np.testing.assert_allclose(np.abs(tip), 2 / np.sqrt(PARAMS.mass), rtol=1e-12)
    np.testing.assert_allclose(np.abs(root), np.sqrt(2 / PARAMS.mass), rtol=1e-12)


def test_modal_compliance_and_its_derivatives() -> None:
    """c_i = phi_i(0) phi_i(r)/omega_i^2; its r-derivatives agree with finite differences."""
    modes = beam_modes(PARAMS, 8)
    r, h = np.linspace(0.01, PARAMS.L - 0.01, 25), 1e-6
    expected = modes.shape(0.0)[:, None] * modes.shape(r) / modes.omega[:, None] ** 2
    np.testing.assert_allclose(modes.compliance(r), expected, rtol=1e-14)
    for order, derivative in enumerate(modes.compliance_derivatives(r), start=1):
        fd = (modes.compliance(r + h, order - 1) - modes.compliance(r - h, order - 1)) / (2 * h)
        scale = np.abs(modes.compliance(0.0))[:, None] * modes.beta[:, None] ** order
        np.testing.assert_allclose(fd / scale, derivative / scale, atol=1e-6)


def test_positions_off_the_beam_are_rejected() -> None:
    """A position outside [0, L] (e.g. in mm by mistake) is an error, not an extrapolation."""
    with pytest.raises(ValueError, match="on the beam"):
        beam_modes(PARAMS, 3).shape([0.1, 100.0])
