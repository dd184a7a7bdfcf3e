"""The LTI feedforward laws of docs/model.md section 4 and the compliance polynomial they read.

The per-sample parts are numba kernels on scalars: the static compliance from its coefficient
array, the rigid-body and snap laws. The LTV inverses are in controllers.ltv, their RK4 stability
in controllers.stiffness, the feasibility checks in controllers.feasibility.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from blocks.deprecation import moved_names
from plants.compliance import StaticCompliance

FloatArray = NDArray[np.float64]


def compliance_coefficients(model: StaticCompliance) -> FloatArray:
    """Coefficients of C(r) in ascending powers of r, for eval_compliance in kernels: a copy of
    the model's, converted once (kernel arrays belong to their run, which may set them)."""
    return np.array(model.power_coefficients, dtype=np.float64)


@numba.njit(cache=True, error_model="numpy", inline="always")
def eval_compliance(coeffs: FloatArray, r: float) -> tuple[float, float, float]:
    """C(r), C_r(r), C_rr(r) of the polynomial with ascending coefficients (Horner)."""
    c, c_r, c_rr = 0.0, 0.0, 0.0
    for k in range(coeffs.shape[0] - 1, -1, -1):
        c_rr = c_rr * r + 2.0 * c_r
        c_r = c_r * r + c
        c = c * r + coeffs[k]
    return c, c_r, c_rr


@numba.njit(cache=True, error_model="numpy", inline="always")
def acceleration_feedforward(m: float, a: float) -> float:
    """Rigid-body feedforward u = m a_d."""
    return m * a


@numba.njit(cache=True, error_model="numpy", inline="always")
def snap_feedforward(m: float, a: float, s: float, C: float) -> float:
    """Snap feedforward u = m a_d - m^2 C s_d: LTI with C = C0, LTV with C = C(t)."""
    return m * a - m * m * C * s


__getattr__ = moved_names(
    __name__,
    {
        **dict.fromkeys(
            (
                "COMPLIANCE_INVERSE",
                "RESONANT",
                "RESONANT_PRINTED_K1",
                "compliance_inverse_gains",
                "compliance_inverse_rhs",
                "resonant_gains",
                "resonant_rhs",
                "resonant_output",
                "inverse_gains",
                "LTVInverse",
                "LTVFunctions",
                "ltv_functions",
            ),
            "controllers.ltv",
        ),
        **dict.fromkeys(
            ("check_feasibility", "check_compliance_invertible", "nominal_compliance"),
            "controllers.feasibility",
        ),
        **dict.fromkeys(
            (
                "RK4_MARGIN",
                "rk4_amplification",
                "rk4_stability_radius",
                "tabulated_stability_radius",
                "inverse_eigenvalues",
                "rk4_steps_needed",
                "Stiffness",
                "stiffest_point",
            ),
            "controllers.stiffness",
        ),
        "Trajectory": "controllers.search",
    },
)
