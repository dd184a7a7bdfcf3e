"""Feedforward blocks: acceleration, snap with constant and with time-varying compliance.

Every feedforward block has inputs ref (the setpoint's [p, v, a, j, s]) and poi ([r_p, r_p', r_p''])
and output u, the force. It evaluates the reference at t_k + advance (default half its sample time:
a force held over a sample acts half a sample late, docs/model.md section 6b), which the ports
cannot give; so at build it binds the blocks driving them (controllers.drivers) and its kernels
evaluate the setpoint's phase table and the POI's njit evaluator themselves. u is then a function of
time alone: it has no direct feedthrough. Block.bind returns a copy that holds the checked drivers
(Simulator.set_param binds the changed block again, so it is checked too); kernel_params and kernels
of that copy read them.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from functools import cache
from typing import ClassVar

import numba
import numpy as np

from blocks import BuildError, Wiring, kernel, register
from controllers.block_params import BeamModel, RigidBodyModel, optional_param, optional_value
from controllers.drivers import Drivers, bind_drivers
from controllers.feedforward import (
    acceleration_feedforward,
    compliance_coefficients,
    eval_compliance,
    nominal_compliance,
    snap_feedforward,
)
from controllers.poi import PoiEvaluator
from controllers.setpoint import phase_state
from plants.compliance import StaticCompliance, compliance_model


class Feedforward(RigidBodyModel):
    """Base of the feedforward blocks: ports, advance, the drivers bound at build."""

    inputs = {"ref": 5, "poi": 3}
    outputs = {"u": 1}
    feedthrough = {"u": ()}
    uses_poi: ClassVar[bool] = True
    advance = optional_param(
        "evaluate the reference at t_k + advance [s]; empty: half the block's sample time"
    )
    _drivers: Drivers | None = None

    def check(self) -> None:
        super().check()
        advance = optional_value(self, "advance")
        if advance is not None and advance < 0.0:
            raise BuildError(f"must be >= 0, got {advance!r}", "advance")

    def bind(self, wiring: Wiring) -> Feedforward:
        """A copy that knows its checked drivers in `wiring`, for kernel_params and kernels."""
        drivers = bind_drivers(wiring, self.uses_poi)
        self.check_drivers(drivers)
        bound = copy.copy(self)
        bound._drivers = drivers
        return bound

    def check_drivers(self, drivers: Drivers) -> None:
        """Build-time checks over the reference and POI; raise BuildError. Default: none."""

    def drivers(self) -> Drivers:
        """The drivers this block was bound to when its diagram was built."""
        if self._drivers is None:
            raise BuildError(
                "a feedforward block gets its reference and POI from the blocks driving ref and "
                "poi when its diagram is built; build the diagram",
                "ref",
            )
        return self._drivers

    def advance_time(self, dt: float) -> float:
        """The advance [s]: as given, or dt / 2."""
        advance = optional_value(self, "advance")
        return dt / 2.0 if advance is None else advance

    def kernel_params(self, dt: float) -> dict[str, np.ndarray]:
        return self.driven_kernel_params(dt, self.drivers())

    def driven_kernel_params(self, dt: float, drivers: Drivers) -> dict[str, np.ndarray]:
        """The kernel arrays at sample time dt for these drivers."""
        times, states, snaps = (np.array(a, dtype=np.float64) for a in drivers.phase_table)
        return {
            "advance": np.array([self.advance_time(dt)]),
            "mass": np.array([self.model_mass()]),
            "times": times,
            "states": states,
            "snaps": snaps,
        }


@register
class AccelerationFeedforward(Feedforward):
    """u = m a_d(t_k + advance): the rigid-body inverse (its poi input is not used)."""

    type_name = "ff_acceleration"
    uses_poi = False

    @kernel
    def output(t, p, x, u, y):
        a = phase_state(t + p.advance[0], p.times, p.states, p.snaps)[2]
        y.u[0] = acceleration_feedforward(p.mass[0], a)


@register
class NoFeedforward(Feedforward):
    """u = 0: feedback alone, the baseline of a comparison (same ports as every feedforward)."""

    type_name = "ff_none"
    uses_poi = False

    @kernel
    def output(t, p, x, u, y):
        y.u[0] = 0.0


class CompliantFeedforward(Feedforward, BeamModel):
    """A feedforward block that models the beam's static compliance C(r) along the POI."""

    def compliance(self) -> StaticCompliance:
        """C(r) of the modelled beam."""
        return compliance_model(self.beam())


class TimeVaryingFeedforward(CompliantFeedforward):
    """A feedforward block whose kernels evaluate C(r_p(t)) themselves, at times of their own."""

    def poi_evaluator(self) -> PoiEvaluator:
        """The driving POI block's njit evaluator, which the kernels are built around."""
        return self.drivers().require_poi().evaluator()[0]

    def driven_kernel_params(self, dt: float, drivers: Drivers) -> dict[str, np.ndarray]:
        return {
            **super().driven_kernel_params(dt, drivers),
            "compliance": compliance_coefficients(self.compliance()),
            "poi": drivers.require_poi().evaluator()[1],
        }


@register
class SnapLTIFeedforward(CompliantFeedforward):
    """u = m a_d - m^2 C0 s_d with a constant C0 (eq. 4): C(r_nominal), or C's time mean."""

    type_name = "ff_snap_lti"
    r_nominal = optional_param(
        "nominal POI position for C0 [m]; empty: C0 = time mean of C(r_p(t)) over the run "
        "(over one POI period when the run length is not given)"
    )

    def check(self) -> None:
        super().check()
        r = optional_value(self, "r_nominal")
        if r is not None and not 0.0 <= r <= float(self.L):
            raise BuildError(
                f"must lie on the beam [0, {float(self.L):g}] m, got {r!r}", "r_nominal"
            )

    def nominal_compliance(self, drivers: Drivers, dt: float) -> float:
        """C0 [m/N]: at r_nominal, or the time mean over [0, span] along the POI."""
        model = self.compliance()
        r = optional_value(self, "r_nominal")
        if r is not None:
            return float(model(r))
        times = drivers.times(drivers.span(), dt)
        return nominal_compliance(model, times, drivers.require_poi().trajectory)

    def driven_kernel_params(self, dt: float, drivers: Drivers) -> dict[str, np.ndarray]:
        C0 = self.nominal_compliance(drivers, dt)
        return {**super().driven_kernel_params(dt, drivers), "C0": np.array([C0])}

    @kernel
    def output(t, p, x, u, y):
        _, _, a, _, s = phase_state(t + p.advance[0], p.times, p.states, p.snaps)
        y.u[0] = snap_feedforward(p.mass[0], a, s, p.C0[0])


@cache
def _snap_ltv_kernel(poi: PoiEvaluator) -> Callable[..., None]:
    """The output kernel of ff_snap_ltv for one POI evaluator."""

    @numba.njit(error_model="numpy")
    def output(t, p, x, u, y):
        at = t + p.advance[0]
        _, _, a, _, s = phase_state(at, p.times, p.states, p.snaps)
        C = eval_compliance(p.compliance, poi(at, p.poi)[0])[0]
        y.u[0] = snap_feedforward(p.mass[0], a, s, C)

    return output


@register
class SnapLTVFeedforward(TimeVaryingFeedforward):
    """u = m a_d - m^2 C(r_p(t)) s_d, all at t_k + advance (eq. 5)."""

    type_name = "ff_snap_ltv"

    def kernels(self) -> tuple[Callable[..., None], None]:
        return _snap_ltv_kernel(self.poi_evaluator()), None
