"""Constructions the controller tests share that the library itself does not need."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from numpy.typing import ArrayLike

from controllers.feedforward import compliance_coefficients
from controllers.ltv import (
    COMPLIANCE_INVERSE,
    RESONANT,
    RESONANT_PRINTED_K1,
    LTVInverse,
    ltv_functions,
)
from controllers.margins import LoopMargins, discrete_plants, frequency_grid, margins_at
from controllers.pid import DiscreteStateSpace
from controllers.poi import OMEGA, R0, poi_cosine_at
from controllers.setpoint import PhaseTable
from plants.compliance import compliance_model
from plants.modes import beam_modes
from plants.parameters import BeamParameters

# The LTV inverse's functions for the paper's cosine POI (poi_params = [r0, w]).
COSINE_LTV = ltv_functions(poi_cosine_at)


def make_ltv_inverse(
    law: int,
    params: BeamParameters,
    phase_table: PhaseTable,
    omega_s: float | None = None,
    zeta_s: float = 0.15,
    poi_params: ArrayLike = (R0, OMEGA),
) -> LTVInverse:
    """The LTVInverse of one law for a beam, a setpoint phase table and POI parameters.

    Defaults: omega_s the beam's first mode, poi_params [r0, w] of the paper's cosine POI.
    """
    if law not in (COMPLIANCE_INVERSE, RESONANT, RESONANT_PRINTED_K1):
        raise ValueError(f"unknown LTV feedforward law {law!r}")
    if omega_s is None:
        omega_s = float(beam_modes(params, 1).omega[0])
    times, states, snaps = (np.array(a, dtype=np.float64, order="C") for a in phase_table)
    return LTVInverse(
        int(law),
        params.mass,
        float(omega_s),
        float(zeta_s),
        compliance_coefficients(compliance_model(params)),
        np.array(poi_params, dtype=np.float64).ravel(),
        times,
        states,
        snaps,
    )


def loop_margins(
    params: BeamParameters,
    controller: DiscreteStateSpace,
    Ts: float,
    positions: Iterable[float],
    n_modes: int = 5,
    f_min_hz: float = 0.1,
    n_points: int = 6000,
) -> list[LoopMargins]:
    """LoopMargins of the sampled loop with the plant frozen at each r_p in positions."""
    omega = frequency_grid(Ts, f_min_hz, n_points)
    r = [float(value) for value in positions]
    plants = discrete_plants(params, n_modes, r, Ts)
    return [
        margins_at(plant, controller, Ts, r_p, omega) for r_p, plant in zip(r, plants, strict=True)
    ]
