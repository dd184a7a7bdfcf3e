"""Whether a feedforward law can follow a trajectory (docs/model.md section 5): the resonant
inverse's D(t) > 0 (eq. 16), the compliance inverse's C(t) != 0, and the LTI snap law's C0."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from controllers.poi import poi_position
from controllers.search import Trajectory, checked_times, first_nonpositive, refined_minimum
from plants.compliance import StaticCompliance


def _compliance_along(model: StaticCompliance, r_of_t: Trajectory) -> Trajectory:
    """t -> C(r_p(t))."""
    return lambda t: model(r_of_t(t))


def check_feasibility(
    model: StaticCompliance,
    m: float,
    omega_s: float,
    times: ArrayLike,
    r_of_t: Trajectory = poi_position,
) -> None:
    """ValueError unless D(t) = 1 + omega_s^2 m C(r_p(t)) > 0 over the trajectory (eq. 16)."""
    if not (np.isfinite(omega_s) and omega_s > 0.0 and np.isfinite(m) and m > 0.0):
        raise ValueError(f"omega_s and m must be finite and > 0, got {omega_s!r}, {m!r}")
    grid = checked_times(times)
    compliance = _compliance_along(model, r_of_t)
    t_min, C_min = refined_minimum(compliance, grid)
    if 1.0 + omega_s**2 * m * C_min > 0.0:
        return
    t_bad = first_nonpositive(lambda t: 1.0 + omega_s**2 * m * compliance(t), grid, t_min)
    raise ValueError(
        f"resonant feedforward infeasible: D(t) = 1 + omega_s^2 m C(t) <= 0 from t = "
        f"{t_bad:.6g} s (r_p = {float(r_of_t(np.asarray(t_bad))):.6g} m) with omega_s = "
        f"{omega_s:.6g} rad/s; largest admissible omega_s = {1.0 / np.sqrt(-m * C_min):.6g} "
        f"rad/s (set by C = {C_min:.6g} m/N at t = {t_min:.6g} s, "
        f"r_p = {float(r_of_t(np.asarray(t_min))):.6g} m)"
    )


def check_compliance_invertible(
    model: StaticCompliance, times: ArrayLike, r_of_t: Trajectory = poi_position
) -> None:
    """ValueError if C(r_p(t)) reaches zero over the trajectory: eq. 6 divides by C."""
    grid = checked_times(times)
    compliance = _compliance_along(model, r_of_t)
    sign = float(np.sign(compliance(grid[:1])[0]))

    def signed(t: np.ndarray) -> np.ndarray:
        """C(t) with the sign of C(t0): reaches zero where C does."""
        return sign * compliance(t)

    t_min, value = refined_minimum(signed, grid)
    if value > 0.0:
        return
    t_bad = first_nonpositive(signed, grid, t_min)
    raise ValueError(
        f"compliance inverse (eq. 6) singular: C(t) reaches zero at t = {t_bad:.6g} s "
        f"(r_p = {float(r_of_t(np.asarray(t_bad))):.6g} m), where 1/C is unbounded"
    )


def nominal_compliance(
    model: StaticCompliance, times: ArrayLike, r_of_t: Trajectory = poi_position
) -> float:
    """Default C0 of the LTI snap feedforward: the time mean of C(r_p(t)) over the times."""
    grid = checked_times(times)
    return float(np.trapezoid(model(r_of_t(grid)), grid) / (grid[-1] - grid[0]))
