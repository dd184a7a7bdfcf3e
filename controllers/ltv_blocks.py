"""The LTV feedforward blocks: snap with C(r_p(t)) (eq. 5), the compliance inverse (eq. 6), the
resonant inverse (eq. 10-15).

The snap law evaluates C(r_p(t)) at t_k + advance. The inverses integrate their 2-state ODE
online: the state at sample k is the inverse's state at t_k + advance, and the update advances it
by one sample with `substeps` RK4 steps, the reference and POI evaluated analytically at every
stage (controllers.ltv.ltv_functions). The inverse starts at rest at t = advance, exact when the
reference is still at rest then (checked). Building checks the law over every time the kernels
evaluate (D > 0, or C != 0), then the RK4 stability of its ODE there
(controllers.stiffness.stiffest_point): substeps "auto" takes the fewest >= 4 that are stable
(said in a warning when more than 4), a given count that is too few is refused, and so is a
design that would need more than 10^4; what depends only on the drivers and the beam (C along
the POI over the checked times, its least value) is found once for the runs of a sweep
(controllers.drivers.CheckGrid). At run time a force beyond divergence_ratio times the
rigid-body peak m max|a_d| is written as NaN, which stops the run naming this block's u.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from functools import cache
from typing import ClassVar, cast

import numba
import numpy as np

from blocks import BuildError, Param, Wiring, register
from controllers.drivers import CheckGrid, Drivers
from controllers.feasibility import check_feasibility_along, check_invertible_along
from controllers.feedforward import compliance_coefficients, eval_compliance, snap_feedforward
from controllers.feedforward_blocks import TimeVaryingFeedforward
from controllers.ltv import (
    COMPLIANCE_INVERSE,
    RESONANT,
    RESONANT_PRINTED_K1,
    InverseLaw,
    LTVInverse,
    gains_at_state,
    inline,
    inverse_gains,
    ltv_functions,
    memo_row,
    output_at,
    recalled,
    remember,
    stage_of,
)
from controllers.poi import FloatArray, PoiEvaluator
from controllers.setpoint import phase_row, phase_state_in
from controllers.stiffness import RK4_MARGIN, Stiffness, stiffest_point
from plants.modes import beam_modes

AUTO = "auto"  # substeps: chosen at build from the stiffness along the trajectory
AUTO_LEAST = 4  # fewest substeps auto chooses: RK4 accurate to ~1e-5 of the flexible part
MAX_SUBSTEPS = 10**4  # most substeps per sample: bounds the cost of a run


@cache
def _snap_ltv_kernel(poi: PoiEvaluator) -> Callable[..., None]:
    """The output kernel of ff_snap_ltv for one POI evaluator."""

    @numba.njit(error_model="numpy")
    def output(t, p, x, u, y):
        at = t + p.advance[0]
        row = phase_row(at, p.times, p.row[0])
        p.row[0] = row
        _, _, a, _, s = phase_state_in(at, p.times, p.states, p.snaps, row)
        C = eval_compliance(p.compliance, poi(at, p.poi)[0])[0]
        y.u[0] = snap_feedforward(p.mass[0], a, s, C)

    return output


@register
class SnapLTVFeedforward(TimeVaryingFeedforward):
    """u = m a_d - m^2 C(r_p(t)) s_d, all at t_k + advance (eq. 5)."""

    type_name = "ff_snap_ltv"

    def kernels(self) -> tuple[Callable[..., None], None]:
        return _snap_ltv_kernel(self.poi_evaluator()), None


@cache
def _ltv_kernels(poi: PoiEvaluator) -> tuple[Callable[..., None], Callable[..., None]]:
    """Output and update kernels of the LTV inverses for one POI evaluator.

    The output evaluates the inverse at t + advance and keeps that stage in p.stage, where
    the update (run after it at the same sample) starts its RK4 step; both keep the setpoint
    row they reached in p.row."""
    functions = ltv_functions(poi)
    signals_from, step_from = functions.signals_from, functions.step_from

    @inline
    def inverse(p):
        return LTVInverse(
            p.law[0],
            p.mass[0],
            p.omega_s[0],
            p.zeta_s[0],
            p.compliance,
            p.poi,
            p.times,
            p.states,
            p.snaps,
        )

    @numba.njit(error_model="numpy")
    def output(t, p, x, u, y):
        ta, j = t + p.advance[0], memo_row(p.memo, t, p.dt[0])
        kept, signal = recalled(p.memo, j, 0, ta)
        if not kept:
            signal, row = signals_from(inverse(p), ta, p.row[0])
            p.row[0] = row
            remember(p.memo, j, 0, ta, signal)
        law = InverseLaw(p.law[0], p.mass[0], p.omega_s[0], p.zeta_s[0])
        stage = stage_of(law, signal)
        p.stage[0], p.stage[1], p.stage[2], p.stage[3] = stage
        force = output_at(law, stage, x[0], x[1])
        y.u[0] = force if abs(force) <= p.u_max[0] else np.nan  # divergence guard

    @numba.njit(error_model="numpy")
    def update(t, p, x, u):
        start = (p.stage[0], p.stage[1], p.stage[2], p.stage[3])
        ta, j = t + p.advance[0], memo_row(p.memo, t, p.dt[0])
        row = step_from(inverse(p), start, x, ta, p.dt[0], p.substeps[0], p.row[0], p.memo, j)
        p.row[0] = row

    return output, update


class LTVInverseFeedforward(TimeVaryingFeedforward):
    """Base of the LTV inverses: RK4 substeps, the divergence guard, the kernels, the start."""

    substeps = Param(
        AUTO,
        f"RK4 steps per sample; auto: the fewest >= {AUTO_LEAST} keeping RK4 stable along the "
        "run (chosen at build, warned when more); a count too few for that is refused",
        kind="integer",
        minimum=1,
        maximum=MAX_SUBSTEPS,
    )
    divergence_ratio = Param(
        100.0,
        "stop the run when |u| exceeds this multiple of the rigid-body peak m max|a_d|",
        positive=True,
    )
    state_size = 2
    # What makes the inverse stiff (the key of a too-stiff error) and what would ease it.
    stiff_key: ClassVar[str] = "poi"
    stiff_remedy: ClassVar[str] = "keep the POI farther from the zero of C(r)"
    memo_params: ClassVar[frozenset[str]] = frozenset({"memo"})
    chosen_substeps: int | None = None  # the RK4 steps per sample it runs: set by bind

    def law(self) -> int:
        """The controllers.ltv law code."""
        raise NotImplementedError

    def resonance(self) -> tuple[float, float]:
        """(omega_s, zeta_s) of the model; eq. 6 has none (zeros, unused)."""
        return 0.0, 0.0

    def check_drivers(self, drivers: Drivers) -> None:
        """The inverse starts at rest at t = advance: the reference must not have started."""
        start = float(drivers.phase_table[0][0])
        advance = self.advance_time(self.rate * drivers.Ts)
        if start < advance:
            raise BuildError(
                f"the reference starts at t = {start:.6g} s, before the inverse's first sample "
                f"at t = advance = {advance:.6g} s, where it starts at rest: start the setpoint "
                "at t0 >= advance (or set advance = 0)",
                "ref",
            )

    def check_grid(self, drivers: Drivers) -> CheckGrid:
        """A grid over every time the kernels evaluate (the run, plus the advance and a step)
        with the modelled compliance along the POI over it."""
        dt = self.rate * drivers.Ts
        return drivers.checks(self.compliance(), drivers.span() + self.advance_time(dt) + dt, dt)

    def bind(self, wiring: Wiring) -> LTVInverseFeedforward:
        """Bound as every feedforward block, with the RK4 substeps it runs chosen for its run
        (a warning says how many when auto takes more than the least)."""
        bound = cast(LTVInverseFeedforward, super().bind(wiring))
        stiffness = bound.stiffness(bound.drivers())
        bound.chosen_substeps = bound.choose_substeps(stiffness, self.rate * wiring.Ts)
        if self.substeps == AUTO and bound.chosen_substeps > AUTO_LEAST:
            warnings.warn(
                f"{wiring.path}: {bound.chosen_substeps} RK4 substeps per sample (the inverse "
                f"is stiff near t = {stiffness.time:.4g} s: |lambda| = "
                f"{abs(stiffness.eigenvalue):.4g} rad/s)",
                stacklevel=2,
            )
        return bound

    def stiffness(self, drivers: Drivers) -> Stiffness:
        """Where along the run the inverse's ODE needs the most RK4 steps per sample, how many."""
        grid, mass = self.check_grid(drivers), self.model_mass()
        law, (omega_s, zeta_s) = self.law(), self.resonance()
        evaluator, poi_params = grid.poi.evaluator()
        coefficients = compliance_coefficients(grid.model)  # as the kernels get them

        def gains_at(t: float | FloatArray) -> tuple[float, float] | tuple[FloatArray, FloatArray]:
            """k1, k2 of the ODE's A(t) from C(r_p(t)) and its derivatives: at one time as the
            kernels evaluate them, else from the grid's model and POI arrays."""
            if np.ndim(t) == 0:
                state = evaluator(float(t), poi_params)
                return gains_at_state(law, state, coefficients, (mass, omega_s, zeta_s))
            return inverse_gains(law, *grid.rates_at(t), mass, omega_s, zeta_s)

        return stiffest_point(
            gains_at,
            self.rate * drivers.Ts,
            grid.times,
            inverse_gains(law, *grid.rates, mass, omega_s, zeta_s),
        )

    def choose_substeps(self, stiffness: Stiffness, dt: float) -> int:
        """The RK4 steps per sample (of dt) to run: as given, or auto; BuildError when the given
        count is too few to be stable, or when stability would need more than MAX_SUBSTEPS."""
        needed = stiffness.substeps()
        if needed > MAX_SUBSTEPS:
            raise BuildError(
                f"admissible, but too stiff for RK4 at this sample time: "
                f"{_unstable_below(stiffness, dt)}, more than the {MAX_SUBSTEPS} allowed; "
                f"{self.stiff_remedy}",
                self.stiff_key,
            )
        if self.substeps == AUTO:
            return max(AUTO_LEAST, needed)
        if self.substeps < needed:
            raise BuildError(
                f"{self.substeps} RK4 steps per sample are unstable: "
                f"{_unstable_below(stiffness, dt)}; give substeps >= {needed}, or {AUTO!r}",
                "substeps",
            )
        return int(self.substeps)

    def driven_kernel_params(self, dt: float, drivers: Drivers) -> dict[str, np.ndarray]:
        arrays = super().driven_kernel_params(dt, drivers)
        omega_s, zeta_s = self.resonance()
        stages = 1 + 2 * int(self.chosen_substeps)  # the output's, each step's middle and end
        peak_force = float(arrays["mass"][0] * np.abs(arrays["states"][:, 2]).max())
        return {
            **arrays,
            "law": np.array([self.law()], dtype=np.int64),
            "omega_s": np.array([omega_s]),
            "zeta_s": np.array([zeta_s]),
            "u_max": np.array([float(self.divergence_ratio) * peak_force]),
            "substeps": np.array([self.chosen_substeps], dtype=np.int64),
            "dt": np.array([dt]),
            "stage": np.zeros(4),  # the output's stage, where the update starts (_ltv_kernels)
            "memo": drivers.memo(self.compliance(), self.advance_time(dt), dt, stages),
        }

    def kernels(self) -> tuple[Callable[..., None], Callable[..., None]]:
        return _ltv_kernels(self.poi_evaluator())


def _unstable_below(stiffness: Stiffness, dt: float) -> str:
    """Where the inverse is stiffest and from how many RK4 substeps per sample of dt it is
    stable there, for the errors of choose_substeps."""
    return (
        f"near t = {stiffness.time:.6g} s its ODE has the eigenvalue lambda = "
        f"{stiffness.eigenvalue:.6g} rad/s, and RK4 with h = {dt:g} s / substeps is stable "
        f"(|R({RK4_MARGIN:g} h lambda)| <= 1, R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24) from "
        f"{stiffness.substeps()} substeps"
    )


@register
class ComplianceInverseFeedforward(LTVInverseFeedforward):
    """Exact inverse of 1/(m p^2) + C(t) (eq. 6, docs/model.md section 4.4): undamped, it rings.

    At 1/sqrt(m C): near C = 0 without bound. Substeps auto keep RK4 stable there, not accurate
    (a step near RK4's stability edge damps that ringing).
    """

    type_name = "ff_compliance_ltv"

    def law(self) -> int:
        return COMPLIANCE_INVERSE

    def check_drivers(self, drivers: Drivers) -> None:
        """Eq. 6 divides by C: C(r_p(t)) must not reach zero over the run."""
        super().check_drivers(drivers)
        try:
            check_invertible_along(self.check_grid(drivers).compliance)
        except ValueError as exc:
            raise BuildError(str(exc), "poi") from None


@register
class ResonantFeedforward(LTVInverseFeedforward):
    """Inverse of 1/(m p^2) + C(t) w^2/(p^2 + 2 zeta w p + w^2): eq. 10-15, corrected k1
    (docs/model.md sections 4.5, 7.3)."""

    type_name = "ff_resonant_ltv"
    stiff_key = "omega_s"
    stiff_remedy = "a lower omega_s keeps D = 1 + omega_s^2 m C(t) farther from 0"
    omega_s = Param(
        doc="model resonance [rad/s]; empty: the beam's first mode omega_1",
        optional=True,
        positive=True,
    )
    zeta_s = Param(0.15, "model damping", minimum=0.0)
    k1_form = Param(
        "corrected",
        "k1 of eq. 11: corrected (zeta_s), or as printed (1; for comparison only)",
        kind="choice",
        choices=("corrected", "printed"),
    )

    def law(self) -> int:
        return RESONANT if self.k1_form == "corrected" else RESONANT_PRINTED_K1

    def resonance(self) -> tuple[float, float]:
        if self.omega_s is None:
            return float(beam_modes(self.beam(), 1).omega[0]), float(self.zeta_s)
        return float(self.omega_s), float(self.zeta_s)

    def check_drivers(self, drivers: Drivers) -> None:
        """Feasibility (eq. 16): D = 1 + omega_s^2 m C(r_p(t)) > 0 over the run."""
        super().check_drivers(drivers)
        try:
            check_feasibility_along(
                self.check_grid(drivers).compliance, self.model_mass(), self.resonance()[0]
            )
        except ValueError as exc:
            raise BuildError(str(exc), "omega_s") from None
