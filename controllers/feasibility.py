"""Whether a feedforward law can follow a trajectory (docs/model.md section 5): the resonant
inverse's D(t) > 0 (eq. 16), the compliance inverse's C(t) != 0, and the LTI snap law's C0.

Each check reads C(t) = C(r_p(t)) along the trajectory through a ComplianceAlong, which finds
what the checks compare (the least C, refined; its time mean) once: none of it depends on m or
omega_s, so the runs of a sweep over them that share one (controllers.drivers) find it once.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike

from controllers.poi import FloatArray, poi_position
from controllers.search import Trajectory, checked_times, first_nonpositive, refined_minimum
from plants.compliance import StaticCompliance


@dataclass(frozen=True, eq=False)
class ComplianceAlong:
    """C(r_p(t)) of a model along a trajectory r_p = r_of_t(t) over a grid of times, with the
    values the checks read of it, each found when first asked."""

    model: StaticCompliance
    r_of_t: Trajectory
    times: ArrayLike

    def __call__(self, t: FloatArray) -> FloatArray:
        """C(r_p(t)) at the times t."""
        return self.model(self.r_of_t(t))

    @cached_property
    def grid(self) -> FloatArray:
        """The times, checked to be a strictly increasing grid (ValueError otherwise)."""
        return checked_times(self.times)

    @cached_property
    def least(self) -> tuple[float, float]:
        """(t, C) where C is least over the grid, refined between the grid's neighbours."""
        return refined_minimum(self, self.grid)

    @cached_property
    def sign(self) -> float:
        """The sign of C at the grid's first time."""
        return float(np.sign(self(self.grid[:1])[0]))

    def signed(self, t: FloatArray) -> FloatArray:
        """C(t) with the sign of C(t0): reaches zero where C does."""
        return self.sign * self(t)

    @cached_property
    def least_signed(self) -> tuple[float, float]:
        """(t, value) where the signed C is least over the grid, refined."""
        return refined_minimum(self.signed, self.grid)

    @cached_property
    def mean(self) -> float:
        """The time mean of C over the grid (trapezoidal rule)."""
        grid = self.grid
        return float(np.trapezoid(self(grid), grid) / (grid[-1] - grid[0]))


def check_feasibility(
    model: StaticCompliance,
    m: float,
    omega_s: float,
    times: ArrayLike,
    r_of_t: Trajectory = poi_position,
) -> None:
    """ValueError unless D(t) = 1 + omega_s^2 m C(r_p(t)) > 0 over the trajectory (eq. 16)."""
    check_feasibility_along(ComplianceAlong(model, r_of_t, times), m, omega_s)


def check_feasibility_along(compliance: ComplianceAlong, m: float, omega_s: float) -> None:
    """check_feasibility of the compliance along a trajectory."""
    if not (np.isfinite(omega_s) and omega_s > 0.0 and np.isfinite(m) and m > 0.0):
        raise ValueError(f"omega_s and m must be finite and > 0, got {omega_s!r}, {m!r}")
    t_min, C_min = compliance.least
    if 1.0 + omega_s**2 * m * C_min > 0.0:
        return
    t_bad = first_nonpositive(
        lambda t: 1.0 + omega_s**2 * m * compliance(t), compliance.grid, t_min
    )
    r_of_t = compliance.r_of_t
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
    check_invertible_along(ComplianceAlong(model, r_of_t, times))


def check_invertible_along(compliance: ComplianceAlong) -> None:
    """check_compliance_invertible of the compliance along a trajectory."""
    t_min, value = compliance.least_signed
    if value > 0.0:
        return
    t_bad = first_nonpositive(compliance.signed, compliance.grid, t_min)
    raise ValueError(
        f"compliance inverse (eq. 6) singular: C(t) reaches zero at t = {t_bad:.6g} s "
        f"(r_p = {float(compliance.r_of_t(np.asarray(t_bad))):.6g} m), where 1/C is unbounded"
    )


def nominal_compliance(
    model: StaticCompliance, times: ArrayLike, r_of_t: Trajectory = poi_position
) -> float:
    """Default C0 of the LTI snap feedforward: the time mean of C(r_p(t)) over the times."""
    return ComplianceAlong(model, r_of_t, times).mean
