"""The beam blocks' frozen-POI model: frequency_response against docs/model.md's G(p, r) (eq.
19-20, computed here from the printed mode shapes), and the FrozenBeamPlant protocol."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq

from plants.fd_blocks import FiniteDifferenceBeam
from plants.lti import FrozenBeamPlant
from plants.modes_blocks import ModalBeam
from plants.parameters import TABLE_I, BeamParameters

OMEGA = 2 * np.pi * np.array([30.0, 700.0, 1146.7, 6196.0, 2e4, 1e5])  # [rad/s]
POSITIONS = [0.0, 0.13, 0.3232, TABLE_I.L]
MODEL_MD_OMEGA = [7205.0, 38936.0, 96147.0, 178786.0, 286852.0]  # section 2, first five modes


def model_md_transfer(
    beam: BeamParameters, zeta: list[float] | None, n_modes: int, r: float, p: complex
) -> complex:
    """G(p, r) = 1/(m p^2) + sum_i c_i(r) w_i^2 / (p^2 + 2 z_i w_i p + w_i^2), with
    phi_i = k_i (cosh(b r)/cosh(b L) + cos(b r)/cos(b L)), rhoA int phi_i^2 = 1, b_i the roots
    of tan(b L) + tanh(b L) = 0, w_i = b_i^2 sqrt(EI/rhoA), c_i(r) = phi_i(0) phi_i(r) / w_i^2;
    zeta Kelvin-Voigt c_d w_i / (2 EI) unless given."""
    L = beam.L
    total = 1 / (beam.mass * p**2)
    for i in range(1, n_modes + 1):
        x = brentq(lambda x: np.tan(x) + np.tanh(x), (i - 0.5) * np.pi + 1e-9, i * np.pi)
        b = x / L
        w = b**2 * np.sqrt(beam.EI / beam.rhoA)
        z = beam.c_d * w / (2 * beam.EI) if zeta is None else zeta[i - 1]

        def shape(s: float, b: float = b) -> float:
            return np.cosh(b * s) / np.cosh(b * L) + np.cos(b * s) / np.cos(b * L)

        k2 = 1 / (beam.rhoA * quad(lambda s: shape(s) ** 2, 0.0, L, limit=200)[0])
        total += k2 * shape(0.0) * shape(r) / w**2 * w**2 / (p**2 + 2 * z * w * p + w**2)
    return total


def expected(beam: BeamParameters, zeta: list[float] | None, n_modes: int) -> np.ndarray:
    return np.array(
        [[model_md_transfer(beam, zeta, n_modes, r, 1j * w) for w in OMEGA] for r in POSITIONS]
    )


def test_model_md_transfer_has_the_printed_frequencies() -> None:
    """The reference above reproduces section 2's omega_1..5 (so it is docs/model.md's model)."""
    for i, printed in enumerate(MODEL_MD_OMEGA, start=1):
        x = brentq(lambda x: np.tan(x) + np.tanh(x), (i - 0.5) * np.pi + 1e-9, i * np.pi)
        assert (x / TABLE_I.L) ** 2 * np.sqrt(TABLE_I.EI / TABLE_I.rhoA) == pytest.approx(
            printed, rel=1e-4
        )


@pytest.mark.parametrize("n_modes", [1, 3, 6])
def test_modal_beam_response_is_model_md_transfer(n_modes: int) -> None:
    """modal_beam's frequency_response is G(j omega, r_p) of its own n_modes modes."""
    response = ModalBeam(n_modes=n_modes).frequency_response(POSITIONS, OMEGA)
    assert response.shape == (len(POSITIONS), OMEGA.size)
    assert response.dtype == np.complex128
    np.testing.assert_allclose(response, expected(TABLE_I, None, n_modes), rtol=1e-8)


def test_fd_beam_response_is_five_analytic_modes_with_its_damping() -> None:
    """fd_beam's frozen model is the analytic beam with five modes, its own parameters and
    damping ratios (the last ratio repeating)."""
    plant = FiniteDifferenceBeam(
        L=0.5, E=3e10, sensors=[0.0], damping="ratios", damping_ratios=[0.2, 0.05]
    )
    assert plant.bode_modes() == 5
    beam = BeamParameters(L=0.5, E=3e10)
    response = plant.frequency_response([0.0, 0.25, 0.5], OMEGA)
    want = [
        [model_md_transfer(beam, [0.2] + [0.05] * 4, 5, r, 1j * w) for w in OMEGA]
        for r in (0.0, 0.25, 0.5)
    ]
    np.testing.assert_allclose(response, want, rtol=1e-8)


def test_frequency_response_needs_positive_frequencies_on_the_beam() -> None:
    """omega = 0 (infinite rigid-body gain) and a position off the beam are refused."""
    plant = ModalBeam()
    with pytest.raises(ValueError, match="> 0 rad/s"):
        plant.frequency_response([0.1], [0.0, 10.0])
    with pytest.raises(ValueError, match="on the beam"):
        plant.frequency_response([0.7], OMEGA)


def test_beam_blocks_are_frozen_beam_plants() -> None:
    """Both beam blocks implement FrozenBeamPlant: (their beam, the modes of the frozen model)."""
    modal, fd = ModalBeam(n_modes=7, c_d=0.3), FiniteDifferenceBeam(n_intervals=40)
    assert isinstance(modal, FrozenBeamPlant)
    assert isinstance(fd, FrozenBeamPlant)
    assert modal.frozen_model() == (TABLE_I.with_(c_d=0.3), 7)
    assert fd.frozen_model() == (TABLE_I, 5)
    assert not isinstance(object(), FrozenBeamPlant)


@pytest.mark.parametrize(
    ("block", "structural", "plain"),
    [
        (ModalBeam, ("n_modes", "sensors", "display_points"), ("L", "c_d", "damping_ratios")),
        (FiniteDifferenceBeam, ("n_intervals", "sensors"), ("substeps", "max_frequency_error")),
    ],
)
def test_parameters_that_size_the_plant_are_structural(
    block: type, structural: tuple[str, ...], plain: tuple[str, ...]
) -> None:
    """The numbers that set a port width, the state size or a kernel array's shape say so."""
    declared = block.declared_params()
    assert all(declared[name].structural for name in structural)
    assert not any(declared[name].structural for name in plain)
    wider = block(sensors=[0.0, 0.1, 0.2], display_points=5)
    assert wider.output_widths()["y_sensors"] == 3
    assert wider.output_widths()["shape"] == 5
