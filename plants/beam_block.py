"""What the modal and FD beam blocks share: Table I parameters, ports, feedthrough, checks.

Both plants take the actuator force and the POI position r_p as inputs and give the same
outputs, so either drops into the same diagram:

    y          y(r_p) = y_rb + deflection at r_p   (feeds through from r_p, not from force)
    y_sensors  y at the fixed positions `sensors`  (state only)
    y_rb       rigid-body position                 (state only)
    shape      deflection without the rigid motion at `display_points` points on [0, L]

An r_p farther than 1e-12 L off the beam makes y NaN, which stops the run naming the port.
"""

from __future__ import annotations

import numba
import numpy as np

from blocks import Block, BuildError, Param
from plants.beam_kernels import bank_step
from plants.parameters import BeamParameters

TABLE_I = BeamParameters()
DAMPING = ("kelvin_voigt", "ratios")


class BeamBlock(Block):
    """Base of the beam plants: beam parameters (defaults Table I), ports and output positions.

    damping: `kelvin_voigt` (zeta_i = c_d omega_i / (2 EI), the PDE's own) or `ratios`: mode i
    takes damping_ratios[i], the last entry repeating for the modes beyond the list.
    """

    L = Param(TABLE_I.L, "beam length [m]")
    A = Param(TABLE_I.A, "cross-section [m^2]")
    rho = Param(TABLE_I.rho, "density [kg/m^3]")
    E = Param(TABLE_I.E, "Young's modulus [Pa]")
    I = Param(TABLE_I.I, "second moment of area [m^4]: Table I's (docs/model.md section 7.4)")
    c_d = Param(TABLE_I.c_d, "Kelvin-Voigt damping c_d [N m^2 s]", minimum=0.0)
    damping = Param(DAMPING[0], "modal damping", kind="choice", choices=DAMPING)
    damping_ratios = Param(
        (0.15,), "damping = 'ratios': one per mode, the last repeats", shape=(None,), minimum=0.0
    )
    sensors = Param((0.0, TABLE_I.L), "fixed positions of y_sensors on [0, L] [m]", shape=(None,))
    display_points = Param(
        21, "equally spaced points of `shape`", kind="integer", minimum=2, maximum=10**5
    )
    inputs = {"force": 1, "r_p": 1}
    feedthrough = {"y": ("r_p",), "y_sensors": (), "y_rb": (), "shape": ()}

    def check(self) -> None:
        for name in ("L", "A", "rho", "E", "I"):
            if not float(self.parameters[name]) > 0.0:
                raise BuildError(f"must be > 0, got {float(self.parameters[name])!r}", name)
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


def bank_arrays(
    phi: np.ndarray, gamma: np.ndarray, rigid_phi: np.ndarray, rigid_gamma: np.ndarray
) -> dict[str, np.ndarray]:
    """Kernel arrays of the exact ZOH of the rigid body and of n oscillators (phi (n, 2, 2),
    gamma (n, 2), as plants.fd returns them), in the layout of beam_kernels.bank_step."""
    return {
        "rigid_phi": np.ascontiguousarray(rigid_phi),
        "rigid_gamma": np.ascontiguousarray(rigid_gamma),
        "phi": np.ascontiguousarray(phi.reshape(-1, 4).T),
        "gamma": np.ascontiguousarray(gamma.T),
    }


@numba.njit(error_model="numpy")
def bank_update(t, p, x, u):
    """Update kernel of the oscillator-bank plants (modal, FD exact): exact ZOH of every mode."""
    bank_step(x, p.rigid_phi, p.rigid_gamma, p.phi, p.gamma, u.force[0])
