"""The static compliance against eq. (22), its own ODE and the modal sum (docs/model.md 3)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.polynomial import Polynomial
from scipy.integrate import quad
from scipy.optimize import brentq

from plants.compliance import compliance_model, static_compliance
from plants.modes import beam_modes
from plants.parameters import BeamParameters

PARAMS = BeamParameters()
OTHER = BeamParameters(L=0.9, A=2e-4, rho=2.7e3, E=7e10, I=3e-9)
R = np.linspace(0.0, PARAMS.L, 601)


def eq22(r: np.ndarray) -> np.ndarray:
    """docs/model.md section 3 (eq. 22) for the default beam [m/N]."""
    return 1e-6 * (-(10 / 24) * r**4 + r**3 - (9 / 10) * r**2 + 81 / 1250)


def test_matches_eq22_for_the_default_beam() -> None:
    """The compliance derived from the parameters reproduces the printed quartic."""
    np.testing.assert_allclose(static_compliance(PARAMS, R), eq22(R), rtol=1e-12, atol=1e-21)


@pytest.mark.parametrize("params", [PARAMS, OTHER], ids=["default", "other"])
def test_solves_the_quasi_static_problem(params: BeamParameters) -> None:
    """EI C'''' = -rhoA/m, C'(0) = 0, EI C'''(0) = 1, C''(L) = C'''(L) = 0, zero mean."""
    r = np.linspace(0.0, params.L, 11)
    C = compliance_model(params)
    np.testing.assert_allclose(params.EI * C(r, 4), -params.rhoA / params.mass, rtol=1e-12)
    assert C(0.0, 1) == pytest.approx(0.0, abs=1e-20)
    assert params.EI * C(0.0, 3) == pytest.approx(1.0, rel=1e-12)
    assert C(params.L, 2) == pytest.approx(0.0, abs=1e-12 * abs(C(0.0, 2)))
    assert C(params.L, 3) == pytest.approx(0.0, abs=1e-12 * abs(C(0.0, 3)))
    mean = quad(C, 0.0, params.L)[0] / params.L
    assert mean == pytest.approx(0.0, abs=1e-12 * abs(C(0.0)))


@pytest.mark.parametrize("derivative", [1, 2, 3, 4])
def test_derivatives_match_finite_differences(derivative: int) -> None:
    """Each derivative is the central difference of the one below it; beyond the 4th, zero."""
    r, h = np.linspace(0.01, PARAMS.L - 0.01, 31), 1e-5
    lower = static_compliance(PARAMS, r + h, derivative - 1)
    lower -= static_compliance(PARAMS, r - h, derivative - 1)
    scale = np.abs(static_compliance(PARAMS, R, derivative)).max()
    np.testing.assert_allclose(
        lower / (2 * h), static_compliance(PARAMS, r, derivative), atol=1e-8 * scale
    )
    np.testing.assert_array_equal(static_compliance(PARAMS, r, 5), 0.0)


def test_derivatives_triple_and_bad_order() -> None:
    """derivatives(r) is (C, C', C''); a negative order is an error."""
    C = compliance_model(PARAMS)
    for k, value in enumerate(C.derivatives(R)):
        np.testing.assert_array_equal(value, C(R, k))
    with pytest.raises(ValueError, match="derivative"):
        C(R, -1)


@pytest.mark.parametrize(
    ("derivative", "bound_at_80"), [(0, 1e-6), (1, 1e-4), (2, 1e-2)], ids=["C", "dC", "d2C"]
)
def test_modal_sum_converges_to_the_static_compliance(derivative: int, bound_at_80: float) -> None:
    """max |sum_i c_i^(k) - C^(k)| / max |C^(k)| falls with 5, 20, 80 modes and is small at 80."""
    exact = static_compliance(PARAMS, R, derivative)
    errors = [
        np.abs(beam_modes(PARAMS, n).compliance(R, derivative).sum(axis=0) - exact).max()
        / np.abs(exact).max()
        for n in (5, 20, 80)
    ]
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < bound_at_80


def test_sign_changes_once_near_0_32() -> None:
    """C > 0 on [0, r0) and C < 0 on (r0, L] with r0 about 0.32 m."""
    C = compliance_model(PARAMS)
    r0 = brentq(C, 0.0, PARAMS.L)
    assert r0 == pytest.approx(0.32, abs=0.01)
    assert np.all(np.sign(C(R)) == np.where(np.less(R, r0), 1.0, -1.0))
    real_roots = [z.real for z in C.polynomial.roots() if abs(z.imag) < 1e-12]
    assert sum(0.0 <= z <= PARAMS.L for z in real_roots) == 1


def test_the_compliance_and_its_derivatives_are_numpys_polynomial_to_the_bit() -> None:
    """Derived once and evaluated by Horner's scheme, as numpy.polynomial evaluates it."""
    model = compliance_model(BeamParameters(E=2.14e10))
    r = np.random.default_rng(5).uniform(-0.1, 0.7, 257)
    reference = Polynomial(model.polynomial.coef)
    for m in range(7):
        np.testing.assert_array_equal(model(r, m), reference.deriv(m)(r))
        assert model(0.3, m).shape == ()
