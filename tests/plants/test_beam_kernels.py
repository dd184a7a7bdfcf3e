"""The njit arithmetic of the beam blocks against the NumPy model it ports (plants.modes, .fd)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.linalg as sla

from plants import beam_kernels as bk
from plants import fd
from plants.beam_kernels import bank_arrays
from plants.fd_blocks import (
    as_windows,
    hermite_rows,
    slope_rows,
    substitution_coefficients,
    window_matmul,
)
from plants.modes import beam_modes
from plants.modes_blocks import compliance_coefficients
from plants.parameters import BeamParameters
from plants.zoh import oscillator_zoh, rigid_zoh

PARAMS = BeamParameters()
TS = 1e-4
RNG = np.random.default_rng(7)


@pytest.mark.parametrize("n_modes", [5, 300], ids=["5 modes", "300 modes (beta L > 710)"])
def test_modal_compliance_matches_plants_modes(n_modes: int) -> None:
    """sum_i c_i(r) e_i picks c_i(r) of plants.modes, also where cosh(beta L) overflows: one
    exponential per mode up to beta L = ONE_EXPONENTIAL_LIMIT, two beyond."""
    modes = beam_modes(PARAMS, n_modes)
    hyperbolic, trigonometric, one = compliance_coefficients(modes)
    assert one == min(n_modes, np.count_nonzero(modes.beta * PARAMS.L <= 300.0))
    r = np.linspace(0.0, PARAMS.L, 13)
    expected = modes.compliance(r)
    x = np.zeros(n_modes + 3)
    for i in sorted({0, 1, one - 1, one, n_modes - 1} - {n_modes}):
        x[:] = 0.0
        x[3 + i] = 1.0
        got = [
            bk.modal_compliance_dot(ri, PARAMS.L, modes.beta, hyperbolic, trigonometric, one, x, 3)
            for ri in r
        ]
        scale = np.abs(expected[i]).max()
        np.testing.assert_allclose(got, expected[i], rtol=0, atol=1e-13 * scale)


def test_on_beam_clips_rounding_and_rejects_the_rest() -> None:
    """Within 1e-12 L of the ends r is clipped; farther off (or NaN) it becomes NaN."""
    L = PARAMS.L
    assert bk.on_beam(-1e-14, L) == 0.0
    assert bk.on_beam(L + 1e-14, L) == L
    assert bk.on_beam(0.3, L) == 0.3
    for off in (-1e-6, L + 1e-6, np.nan):
        assert np.isnan(bk.on_beam(off, L))


def test_hermite_kernels_match_hermite_output_row() -> None:
    """Nodal and modal Hermite evaluation equal plants.fd.hermite_output_row at any r."""
    n = 12
    modes = fd.fd_modes(PARAMS, n)
    nodes, shapes = modes.r, modes.shapes
    starts, weights = as_windows(slope_rows(nodes))
    slopes = window_matmul(starts, weights, shapes)
    inv_h = 1.0 / (nodes[1] - nodes[0])
    eta = RNG.normal(size=n)
    q = np.concatenate([[9.0, 9.0], shapes @ eta])  # two leading entries: the state offset
    modal = np.concatenate([[9.0, 9.0], eta])
    for r in np.concatenate([np.linspace(0.0, PARAMS.L, 41), nodes]):
        expected = hermite_output_row(nodes, r) @ q[2:]
        nodal = bk.nodal_hermite(r, nodes, inv_h, starts, weights, q, 2)
        in_modes = bk.modal_hermite_dot(r, nodes, inv_h, shapes, slopes, modal, 2)
        assert nodal == pytest.approx(expected, abs=1e-13 * np.abs(q[2:]).max())
        assert in_modes == pytest.approx(expected, abs=1e-13 * np.abs(q[2:]).max())
    assert np.isnan(bk.nodal_hermite(np.nan, nodes, inv_h, starts, weights, q, 2))


def hermite_output_row(nodes: np.ndarray, r: float) -> np.ndarray:
    """The value weights of plants.fd.hermite_output_row."""
    return fd.hermite_output_row(nodes, r)[0]


def test_windows_hold_the_dense_rows() -> None:
    """as_windows keeps every non-zero weight; window_matmul equals the dense product."""
    nodes = fd.fd_beam_matrices(PARAMS, 9).r
    positions = np.array([0.0, 0.011, 0.3, PARAMS.L])
    for rows in (slope_rows(nodes), hermite_rows(nodes, positions)):
        starts, weights = as_windows(rows)
        dense = np.zeros_like(rows)
        for m, start in enumerate(starts):
            dense[m, start : start + weights.shape[1]] = weights[m]
        np.testing.assert_array_equal(dense, rows)
        matrix = RNG.normal(size=(nodes.size, 3))
        np.testing.assert_allclose(window_matmul(starts, weights, matrix), rows @ matrix)


def test_banded_kernels_match_scipy() -> None:
    """h (f u - K w) and the Cholesky substitution equal the dense forms and cho_solve_banded."""
    beam = fd.fd_beam_matrices(PARAMS, 10)
    S = beam.K_banded * 1e-9
    S[-1] += beam.mass
    factor = sla.cholesky_banded(S)
    b, f = RNG.normal(size=(2, beam.r.size))
    out = np.empty_like(b)
    bk.load_minus_stiffness(beam.K_banded, b, f, 0.3, 1e-5, out)
    expected = 1e-5 * (0.3 * f - beam.K @ b)
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-13 * np.abs(expected).max())
    solved = b.copy()
    bk.banded_cholesky_solve(substitution_coefficients(factor), solved)
    np.testing.assert_allclose(solved, sla.cho_solve_banded((factor, False), b), rtol=1e-12)


def test_cn_substeps_match_fd_cn_step() -> None:
    """The in-place CN kernel plus the rigid step reproduce plants.fd.fd_cn_step over samples."""
    n = 16
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        stepper = fd.fd_cn_stepper(PARAMS, n, TS, substeps=3)
    x = np.zeros(2 + 2 * (n + 1))
    rigid, q, v = np.zeros(2), np.zeros(n + 1), np.zeros(n + 1)
    lagged, dv = np.zeros(n + 1), np.zeros(n + 1)
    lag = stepper.damping_factor + stepper.h / 2
    for u in (1.0, 0.4, -0.8, 0.0, 0.0, 0.2):
        rigid, q, v = fd.fd_cn_step(stepper, rigid, q, v, u)
        bk.cn_substeps(
            x,
            stepper.K_banded,
            substitution_coefficients(stepper.S_factor),
            stepper.f,
            stepper.h,
            lag,
            stepper.substeps,
            u,
            stepper.mass,
            lagged,
            dv,
        )
        bk.rigid_step(x, stepper.rigid_Phi, stepper.rigid_Gamma, u)
    np.testing.assert_allclose(x[:2], rigid, rtol=1e-15)
    np.testing.assert_allclose(x[2 : 3 + n], q, rtol=0, atol=1e-11 * np.abs(q).max())
    np.testing.assert_allclose(x[3 + n :], v, rtol=0, atol=1e-11 * np.abs(v).max())


def test_bank_step_is_the_per_mode_zoh() -> None:
    """bank_step on bank_arrays advances [y_rb, y_rb', eta.., eta'..] by plants.fd's 2x2 blocks."""
    omega, zeta, gain = np.array([7e3, 4e4]), np.array([0.01, 0.3]), np.array([2.0, 1.5])
    phi, gamma = oscillator_zoh(omega, zeta, gain, TS)
    rigid_phi, rigid_gamma = rigid_zoh(PARAMS.mass, TS)
    arrays = bank_arrays(phi, gamma, rigid_phi, rigid_gamma)
    x = RNG.normal(size=6)
    modes = np.einsum("nij,nj->ni", phi, np.column_stack([x[2:4], x[4:]])) + gamma * 0.3
    rigid = rigid_phi @ x[:2] + rigid_gamma * 0.3
    bk.bank_step(x, arrays["rigid_phi"], arrays["rigid_gamma"], arrays["phi"], arrays["gamma"], 0.3)
    np.testing.assert_allclose(x[:2], rigid, rtol=1e-15)
    np.testing.assert_allclose(x[2:4], modes[:, 0], rtol=1e-14)
    np.testing.assert_allclose(x[4:], modes[:, 1], rtol=1e-14)
