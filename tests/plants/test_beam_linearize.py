"""The modal beam linearized with its POI frozen: the exact ZOH of the analytic modal model of
docs/model.md sections 1-2, built here from benchmarks.independent_loop's scipy physics."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.independent_loop import Beam, compliance_polynomial, modal_constants, zoh
from blocks import Diagram, System
from blocks.linearize import LinearModel

TS = 1e-4  # the paper's sample time
POSITIONS = (0.1, 0.35)  # frozen POIs [m]: inside the paper's sweep, and beyond C's zero
OMEGA = np.geomspace(100.0, np.pi / TS, 20)  # up to Nyquist [rad/s]
# The model and the analytic response are both exact ZOHs: they differ by the rounding of the
# matrix exponentials, amplified near z = 1 by the rigid body's double pole (measured 3e-14).
RESPONSE_RTOL = 1e-12
# sum_i c_i(r) over the kept modes misses the tail of the modal series of C(r) (docs/model.md
# section 3): at the positions here 0.20% of C(0) with 3 modes, 0.056% with 5 (measured).
TRUNCATION = {3: 3e-3, 5: 1e-3}


@pytest.fixture(scope="module", params=[3, 5], ids=lambda n: f"{n}_modes")
def frozen_beam(request: pytest.FixtureRequest) -> tuple[int, System]:
    """The modal beam, its r_p from a constant, its force from a constant zero: no feedback."""
    d = Diagram(f"frozen_beam_{request.param}")
    d.add("poi", "constant", value=POSITIONS[0])
    d.add("push", "constant", value=0.0)
    d.add("plant", "modal_beam", n_modes=request.param)
    d.connect("poi.y", "plant.r_p")
    d.connect("push.y", "plant.force")
    return request.param, d.build(TS)


def frozen_model(system: System, r: float) -> LinearModel:
    """The force-to-y model with the POI at r."""
    return system.with_values({"poi.value": r}).linearize("plant.force", "plant.y")


def analytic_response(n_modes: int, r: float, omega: np.ndarray) -> np.ndarray:
    """G(z) at z = e^{j omega Ts} of the ZOH of 1/(m s^2) + sum_i c_i(r) omega_i^2 /
    (s^2 + 2 zeta_i omega_i s + omega_i^2), c_i(r) = phi_i(0) phi_i(r) / omega_i^2 (force at
    r = 0), each term discretised on its own."""
    beam = Beam()
    beta, omega_i, zeta, a, b = modal_constants(beam, n_modes)
    z = np.exp(1j * omega * TS)
    mass = beam.rhoA * beam.L
    response = TS**2 * (z + 1) / (2 * mass * (z - 1) ** 2)  # ZOH of 1/(m s^2)
    for i in range(n_modes):
        A = np.array([[0.0, 1.0], [-(omega_i[i] ** 2), -2.0 * zeta[i] * omega_i[i]]])
        Phi, Gamma = zoh(A, np.array([0.0, omega_i[i] ** 2]), TS)
        c = a[i] * np.cosh(beta[i] * r) + b[i] * np.cos(beta[i] * r)
        response = response + c * np.array(
            [np.linalg.solve(zk * np.eye(2) - Phi, Gamma)[0] for zk in z]
        )
    return response


@pytest.mark.parametrize("r", POSITIONS)
def test_frozen_beam_is_the_zoh_of_its_modes(frozen_beam: tuple[int, System], r: float) -> None:
    """The model's frequency response is the analytic one at every frequency to Nyquist."""
    n_modes, system = frozen_beam
    model = frozen_model(system, r)
    ours = model.frequency_response(OMEGA)[:, 0, 0]
    analytic = analytic_response(n_modes, r, OMEGA)
    np.testing.assert_allclose(ours, analytic, rtol=RESPONSE_RTOL, atol=0)
    assert model.exact
    assert model.states == tuple(f"plant[{i}]" for i in range(2 + 2 * n_modes))


@pytest.mark.parametrize("r", POSITIONS)
def test_force_acts_at_the_guided_end(frozen_beam: tuple[int, System], r: float) -> None:
    """The modes' static gain at r is the beam's static deflection under a unit force at r = 0
    less its mean, C(r) in closed form (docs/model.md section 3), to the series' truncation:
    state [y_rb, y_rb', eta, eta'], the modes after the rigid body."""
    n_modes, system = frozen_beam
    A, B, C, _ = frozen_model(system, r)
    modes = slice(2, None)
    static = C[:, modes] @ np.linalg.solve(np.eye(2 * n_modes) - A[modes, modes], B[modes])
    compliance = np.polyval(compliance_polynomial(Beam()), [r, 0.0])
    assert abs(static[0, 0] - compliance[0]) <= TRUNCATION[n_modes] * compliance[1]
