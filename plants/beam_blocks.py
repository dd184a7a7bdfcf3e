"""What the modal and FD beam blocks share: Table I parameters, ports, feedthrough, checks, and
the frozen-POI model (FrozenBeamPlant) the Bode plot and the loop check read.

Both plants take the actuator force and the POI position r_p as inputs and give the same
outputs, so either drops into the same diagram:

    y          y(r_p) = y_rb + deflection at r_p   (feeds through from r_p, not from force)
    y_sensors  y at the fixed positions `sensors`  (state only)
    y_rb       rigid-body position                 (state only)
    shape      deflection without the rigid motion at `display_points` points on [0, L]

An r_p farther than 1e-12 L off the beam makes y NaN, which stops the run naming the port.
The outputs besides y are computed only when a block reads them or the run logs them
(optional_outputs).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from blocks import Block, BuildError, Param
from plants.lti import ComplexArray, modal_response
from plants.modes import BeamModes, beam_modes
from plants.parameters import TABLE_I, BeamParameters

DAMPING = ("kelvin_voigt", "ratios")
FROZEN_MODES = 5  # flexible modes of the frozen-POI model of a plant that keeps no modes (FD)


class RigidBodyParams(Block):
    """The beam's length, cross-section and density (its mass rho A L); defaults Table I."""

    L = Param(TABLE_I.L, "beam length [m]", positive=True)
    A = Param(TABLE_I.A, "cross-section [m^2]", positive=True)
    rho = Param(TABLE_I.rho, "density [kg/m^3]", positive=True)


class ElasticBeamParams(RigidBodyParams):
    """The rigid body's parameters and the bending stiffness EI; defaults Table I."""

    E = Param(TABLE_I.E, "Young's modulus [Pa]", positive=True)
    I = Param(
        TABLE_I.I,
        "second moment of area [m^4]: Table I's (docs/model.md section 7.4)",
        positive=True,
    )


class DampedBeamParams(ElasticBeamParams):
    """The beam's parameters with its damping: `kelvin_voigt` (zeta_i = c_d omega_i / (2 EI),
    the PDE's own) or `ratios`: mode i takes damping_ratios[i], the last entry repeating for
    the modes beyond the list."""

    c_d = Param(TABLE_I.c_d, "Kelvin-Voigt damping c_d [N m^2 s]", minimum=0.0)
    damping = Param(DAMPING[0], "modal damping", kind="choice", choices=DAMPING)
    damping_ratios = Param(
        (0.15,), "damping = 'ratios': one per mode, the last repeats", shape=(None,), minimum=0.0
    )

    def beam_parameters(self, n_modes: int) -> BeamParameters:
        """The beam as BeamParameters, damping ratios (if any) given for n_modes modes."""
        damping: str | tuple[float, ...] = "kelvin_voigt"
        if self.damping == "ratios":
            ratios = self.damping_ratios
            damping = tuple(ratios[np.minimum(np.arange(n_modes), ratios.size - 1)])
        return BeamParameters(
            L=float(self.L),
            A=float(self.A),
            rho=float(self.rho),
            E=float(self.E),
            I=float(self.I),
            c_d=float(self.c_d),
            damping=damping,
        )


class BeamBlock(DampedBeamParams):
    """Base of the beam plants: beam parameters (defaults Table I), ports and output positions."""

    affine = ("force",)  # linear in the state and the force; r_p moves the output map
    sensors = Param(
        (0.0, TABLE_I.L),
        "fixed positions of y_sensors on [0, L] [m]",
        shape=(None,),
        structural=True,
    )
    display_points = Param(
        21,
        "equally spaced points of `shape`",
        kind="integer",
        minimum=2,
        maximum=10**5,
        structural=True,
    )
    inputs = {"force": 1, "r_p": 1}
    feedthrough = {"y": ("r_p",), "y_sensors": (), "y_rb": (), "shape": ()}
    optional_outputs = ("y_sensors", "y_rb", "shape")  # each computed only when read

    def check(self) -> None:
        sensors = self.sensors  # not empty: the parameter refuses an empty list
        if np.any((sensors < 0.0) | (sensors > float(self.L))):
            raise BuildError(
                f"must be one or more positions on the beam [0, {float(self.L):g}] m, "
                f"got {sensors.tolist()}",
                "sensors",
            )

    def output_widths(self) -> dict[str, int]:
        return {
            "y": 1,
            "y_sensors": int(self.sensors.size),
            "y_rb": 1,
            "shape": self.display_points,
        }

    def display_positions(self) -> np.ndarray:
        """Positions [m] of the `shape` output: display_points equally spaced on [0, L]."""
        return np.linspace(0.0, float(self.L), self.display_points)

    def bode_modes(self) -> int:
        """Flexible modes of the frozen-POI model (frozen_model, frequency_response)."""
        return FROZEN_MODES

    def frozen_model(self) -> tuple[BeamParameters, int]:
        """The beam and the number of analytic modes of its LTI model with the POI frozen."""
        n_modes = self.bode_modes()
        return self.beam_parameters(n_modes), n_modes

    def frozen_modes(self) -> BeamModes:
        """The analytic modes of the frozen-POI model (their omega [rad/s] bound a Bode grid)."""
        return beam_modes(*self.frozen_model())

    def frequency_response(self, positions: ArrayLike, omega: ArrayLike) -> ComplexArray:
        """G(j omega, r_p) [m/N] from the force u to y(r_p), the POI frozen at each position [m],
        at angular frequencies omega > 0 [rad/s]: shape (len(positions), len(omega))."""
        omega = np.atleast_1d(np.asarray(omega, dtype=float))
        if np.any(omega <= 0.0):
            raise ValueError("omega must be > 0 rad/s: the rigid body makes G infinite at 0")
        return modal_response(self.frozen_modes(), positions, 1j * omega)
