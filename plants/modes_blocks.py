"""The modal beam plant as an engine block: rigid body plus n analytic modes, moving POI.

    y_rb'' = u / m,   eta_i'' + 2 zeta_i omega_i eta_i' + omega_i^2 eta_i = omega_i^2 u,
    y(t) = y_rb + sum_i c_i(r_p(t)) eta_i,   c_i(r) = phi_i(0) phi_i(r) / omega_i^2
(docs/model.md section 2), each 2x2 block discretised exactly (ZOH) at the block's sample time; the
output map is evaluated at the r_p input every sample.
"""

from __future__ import annotations

import numpy as np

from blocks import Param, kernel, register
from blocks.kernels import assign
from plants.beam_blocks import BeamBlock
from plants.beam_kernels import (
    ONE_EXPONENTIAL_LIMIT,
    bank_arrays,
    bank_update,
    columns_dot,
    modal_compliance_dot,
    on_beam,
    rows_dot,
)
from plants.modes import BeamModes
from plants.zoh import oscillator_zoh, rigid_zoh


def compliance_coefficients(modes: BeamModes) -> tuple[np.ndarray, np.ndarray, int]:
    """H_i, T_i of c_i(r) = H_i (e^{beta_i (r - L)} + e^{-beta_i (r + L)}) + T_i cos(beta_i r),
    the overflow-free mode shapes of plants.modes scaled by phi_i(0) / omega_i^2, with
    H_i e^{-beta_i L} instead of H_i for the modes of one exponential (the count returned
    last; see plants.beam_kernels.modal_compliance_dot)."""
    x = modes.beta * modes.params.L
    gain = modes.k * modes.shape(0.0) / modes.omega**2
    hyperbolic = gain / (1.0 + np.exp(-2.0 * x))
    one_exponential = int(np.count_nonzero(x <= ONE_EXPONENTIAL_LIMIT))
    hyperbolic[:one_exponential] *= np.exp(-x[:one_exponential])
    return hyperbolic, gain / np.cos(x), one_exponential


@register
class ModalBeam(BeamBlock):
    """Modal beam plant: rigid body + n_modes flexible modes, exact ZOH, y at the moving r_p.

    State [y_rb, y_rb', eta_1 .. eta_n, eta_1' .. eta_n'], zero at t = 0.
    """

    type_name = "modal_beam"
    # At most 1000: mode 1000 of the paper's beam is at 1e10 rad/s, and beyond it the exact ZOH
    # of the stiffest modes loses its precision in double arithmetic.
    n_modes = Param(
        5, "flexible modes kept", kind="integer", minimum=1, maximum=1000, structural=True
    )

    def n_states(self) -> int:
        return 2 + 2 * self.n_modes

    def bode_modes(self) -> int:
        return self.n_modes

    def modes(self) -> BeamModes:
        """The analytic modes this block keeps: those of its frozen-POI model."""
        return self.frozen_modes()

    def kernel_params(self, dt: float) -> dict[str, np.ndarray]:
        modes = self.modes()
        hyperbolic, trigonometric, one_exponential = compliance_coefficients(modes)
        return {
            **bank_arrays(
                *oscillator_zoh(modes.omega, modes.zeta, modes.omega**2, dt),
                *rigid_zoh(modes.params.mass, dt),
            ),
            "length": np.array([modes.params.L]),
            "beta": modes.beta,
            "hyperbolic": hyperbolic,
            "trigonometric": trigonometric,
            "one_exponential": np.array([one_exponential], dtype=np.int64),
            "sensor_rows": np.ascontiguousarray(modes.compliance(self.sensors).T),
            "display_columns": np.ascontiguousarray(modes.compliance(self.display_positions())),
        }

    @kernel
    def output(t, p, x, u, y):
        length = p.length[0]
        r = on_beam(u.r_p[0], length)
        flexible = modal_compliance_dot(
            r, length, p.beta, p.hyperbolic, p.trigonometric, p.one_exponential[0], x, 2
        )
        y.y[0] = x[0] + flexible
        assign(y.y_rb, x[0])  # the optional outputs (BeamBlock) by loops over their lengths
        rows_dot(p.sensor_rows, x, 2, x[0], y.y_sensors)
        columns_dot(p.display_columns, x, 2, 0.0, y.shape)

    update = staticmethod(bank_update)
