"""Parameters of the damped Euler-Bernoulli beam (paper Table I, docs/model.md section 1)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np


@dataclass(frozen=True)
class BeamParameters:
    """Beam geometry and material; defaults: the paper's Table I (I as printed, docs/model.md 7.4).

    Boundary conditions (fixed by the model, not parameters): actuator force u at the guided end
    r = 0 (y_r(0) = 0, EI y_rrr(0) = u), free far end r = L (y_rr = y_rrr = 0).
    """

    L: float = 0.6
    A: float = 1e-4
    rho: float = 7.75e3
    E: float = 2e10
    I: float = 1e-4 / 12
    c_d: float = 0.4625
    damping: str | tuple[float, ...] = field(default="kelvin_voigt")

    def __post_init__(self) -> None:
        for name in ("L", "A", "rho", "E", "I"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"beam parameter {name} must be finite and > 0, got {value!r}")
        if not (np.isfinite(self.c_d) and self.c_d >= 0):
            raise ValueError(f"beam parameter c_d must be finite and >= 0, got {self.c_d!r}")
        if isinstance(self.damping, str):
            if self.damping != "kelvin_voigt":
                raise ValueError(
                    f"beam damping must be 'kelvin_voigt' or a list of modal damping ratios, "
                    f"got {self.damping!r}"
                )
        else:
            ratios = tuple(float(z) for z in self.damping)
            if not ratios or not all(np.isfinite(z) and z >= 0 for z in ratios):
                raise ValueError(f"modal damping ratios must be finite and >= 0, got {ratios!r}")
            object.__setattr__(self, "damping", ratios)

    @property
    def EI(self) -> float:
        """Bending stiffness [N m^2]."""
        return self.E * self.I

    @property
    def rhoA(self) -> float:
        """Mass per unit length [kg/m]."""
        return self.rho * self.A

    @property
    def mass(self) -> float:
        """Total mass m = rho A L [kg]."""
        return self.rhoA * self.L

    def with_(self, **changes: object) -> BeamParameters:
        """A copy with some values changed."""
        return replace(self, **changes)


TABLE_I = BeamParameters()
"""The paper's beam (Table I): the default of every block that models it."""
