"""Parameters the controller blocks share: optional numbers, and the beam model's Table I values.

An optional number is the engine's idiom for "derive it unless given" (as `x0` of state_space):
an empty default, a scalar when set; `optional_value` reads it as a float or None.
"""

from __future__ import annotations

from blocks import Block, BuildError, Param
from plants.parameters import BeamParameters

TABLE_I = BeamParameters()


def optional_param(doc: str) -> Param:
    """A number parameter that is empty (derived) unless given: `doc` says what empty means."""
    return Param((), doc, shape=None)


def optional_value(block: Block, name: str) -> float | None:
    """The optional parameter's value, None when empty; BuildError unless empty or a scalar."""
    value = block.parameters[name]
    if value.size == 0:
        return None
    if value.ndim != 0:
        raise BuildError(f"must be a number or empty, got shape {value.shape}", name)
    return float(value)


def check_positive(block: Block, *names: str) -> None:
    """BuildError naming the first of the scalar parameters that is not > 0."""
    for name in names:
        value = float(block.parameters[name])
        if not value > 0.0:
            raise BuildError(f"must be > 0, got {value!r}", name)


class RigidBodyModel(Block):
    """Parameters of the rigid-body mass m = rho A L of the beam, or an explicit mass."""

    L = Param(TABLE_I.L, "beam length [m]")
    A = Param(TABLE_I.A, "cross-section [m^2]")
    rho = Param(TABLE_I.rho, "density [kg/m^3]")
    mass = optional_param("moving mass m [kg]; empty: rho A L")

    def check(self) -> None:
        check_positive(self, "L", "A", "rho")
        mass = optional_value(self, "mass")
        if mass is not None and not mass > 0.0:
            raise BuildError(f"must be > 0, got {mass!r}", "mass")

    def model_mass(self) -> float:
        """The mass the feedforward laws use [kg]."""
        mass = optional_value(self, "mass")
        return float(self.rho * self.A * self.L) if mass is None else mass


class BeamModel(RigidBodyModel):
    """Rigid-body mass plus the bending stiffness EI, for the compliance C(r) and the modes."""

    E = Param(TABLE_I.E, "Young's modulus [Pa]")
    I = Param(TABLE_I.I, "second moment of area [m^4]: Table I's (docs/model.md section 7.4)")

    def check(self) -> None:
        super().check()
        check_positive(self, "E", "I")

    def beam(self) -> BeamParameters:
        """The beam as BeamParameters (its damping is the plant's business, not the model's)."""
        return BeamParameters(
            L=float(self.L), A=float(self.A), rho=float(self.rho), E=float(self.E), I=float(self.I)
        )
