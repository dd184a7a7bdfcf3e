"""Feedforward blocks: none, acceleration, snap with a constant compliance, and the bases that
every feedforward block shares (the LTV ones are in controllers.ltv_blocks).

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
from functools import cached_property
from typing import ClassVar

import numpy as np

from blocks import BuildError, Param, Wiring, kernel, register
from blocks.deprecation import moved_names
from controllers.drivers import Drivers, bind_drivers
from controllers.feedforward import (
    acceleration_feedforward,
    compliance_coefficients,
    snap_feedforward,
)
from controllers.poi import PoiEvaluator
from controllers.setpoint import phase_acceleration_in, phase_row, phase_state_in
from plants.beam_blocks import ElasticBeamParams, RigidBodyParams
from plants.compliance import StaticCompliance, compliance_model
from plants.parameters import BeamParameters


class RigidBodyModel(RigidBodyParams):
    """The rigid-body mass m = rho A L of the beam, or an explicit mass, for the laws."""

    mass = Param(doc="moving mass m [kg]; empty: rho A L", optional=True, positive=True)

    def model_mass(self) -> float:
        """The mass the feedforward laws use [kg]."""
        return float(self.rho * self.A * self.L) if self.mass is None else float(self.mass)


class BeamModel(RigidBodyModel, ElasticBeamParams):
    """Rigid-body mass plus the bending stiffness EI, for the compliance C(r) and the modes."""

    def beam(self) -> BeamParameters:
        """The beam as BeamParameters (its damping is the plant's business, not the model's)."""
        return BeamParameters(
            L=float(self.L), A=float(self.A), rho=float(self.rho), E=float(self.E), I=float(self.I)
        )


class Feedforward(RigidBodyModel):
    """Base of the feedforward blocks: ports, advance, the drivers bound at build."""

    inputs = {"ref": 5, "poi": 3}
    outputs = {"u": 1}
    feedthrough = {"u": ()}
    uses_poi: ClassVar[bool] = True
    advance = Param(
        doc="evaluate the reference at t_k + advance [s]; empty: half the block's sample time",
        optional=True,
        minimum=0.0,
    )
    _drivers: Drivers | None = None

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
        return dt / 2.0 if self.advance is None else float(self.advance)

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
            "row": np.zeros(1, dtype=np.int64),  # the setpoint row the kernels found last
        }


@register
class AccelerationFeedforward(Feedforward):
    """u = m a_d(t_k + advance): the rigid-body inverse (its poi input is not used)."""

    type_name = "ff_acceleration"
    uses_poi = False

    @kernel
    def output(t, p, x, u, y):
        at = t + p.advance[0]
        p.row[0] = row = phase_row(at, p.times, p.row[0])
        a = phase_acceleration_in(at, p.times, p.states, p.snaps, row)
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
        return self._compliance

    @cached_property
    def _compliance(self) -> StaticCompliance:
        """compliance(), found once per block (its values are fixed): a bind reads it thrice."""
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
    r_nominal = Param(
        doc="nominal POI position for C0 [m]; empty: C0 = time mean of C(r_p(t)) over the run "
        "(over one POI period when the run length is not given)",
        optional=True,
    )

    def check(self) -> None:
        super().check()
        if self.r_nominal is not None and not 0.0 <= float(self.r_nominal) <= float(self.L):
            raise BuildError(
                f"must lie on the beam [0, {float(self.L):g}] m, got {float(self.r_nominal)!r}",
                "r_nominal",
            )

    def nominal_compliance(self, drivers: Drivers, dt: float) -> float:
        """C0 [m/N]: at r_nominal, or the time mean over [0, span] along the POI."""
        model = self.compliance()
        if self.r_nominal is not None:
            return float(model(float(self.r_nominal)))
        return drivers.checks(model, drivers.span(), dt).compliance.mean

    def driven_kernel_params(self, dt: float, drivers: Drivers) -> dict[str, np.ndarray]:
        C0 = self.nominal_compliance(drivers, dt)
        return {**super().driven_kernel_params(dt, drivers), "C0": np.array([C0])}

    @kernel
    def output(t, p, x, u, y):
        at = t + p.advance[0]
        p.row[0] = row = phase_row(at, p.times, p.row[0])
        _, _, a, _, s = phase_state_in(at, p.times, p.states, p.snaps, row)
        y.u[0] = snap_feedforward(p.mass[0], a, s, p.C0[0])


__getattr__ = moved_names(__name__, {"SnapLTVFeedforward": "controllers.ltv_blocks"})
