"""Continuous LTI systems discretised at the block's sample time: exact ZOH or Tustin."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import BuildError
from ..params import Param
from ..registry import register
from ._systems import check_one_form, matrices_for_spec, system_matrices
from .discrete import StateSpaceKernels, as_matrices, check_state_space


@register
class LTI(StateSpaceKernels):
    """A continuous LTI system (A, B, C, D; or num/den; or a system object) run in discrete time.

    method `zoh` is exact for inputs held over each sample; `tustin` is the bilinear map.
    Exactly one form: num, den (or a system) define D too, so a D beside them is refused.
    A discrete system object goes to a state_space block.
    """

    type_name = "lti"
    A = Param((), "state matrix (n x n)", shape=None)
    B = Param((), "input matrix (n x m)", shape=None)
    C = Param((), "output matrix (p x n)", shape=None)
    D = Param(0.0, "feedthrough (p x m)", shape=None)
    num = Param((), "transfer function numerator, highest power first", shape=(None,))
    den = Param((), "transfer function denominator, highest power first", shape=(None,))
    system = Param(None, "a scipy.signal or python-control system object", kind="object")
    method = Param("zoh", "discretisation", kind="choice", choices=("zoh", "tustin"))
    x0 = Param((), "initial state (empty: zeros)", shape=(None,))

    def check(self) -> None:
        forms = {
            "num, den": self.num.size > 0 or self.den.size > 0,
            "system": self.system is not None,
        }
        check_one_form(self, forms)
        check_state_space(*self.continuous())
        self.initial_state()

    def continuous(self) -> tuple[np.ndarray, ...]:
        """The continuous-time (A, B, C, D)."""
        if self.system is not None:
            matrices, timebase = system_matrices(self.system)
            if timebase:
                raise BuildError(
                    f"must be a continuous-time system, got one sampled at dt = {timebase}: "
                    "a discrete system goes in a state_space block",
                    "system",
                )
            return as_matrices(*(np.asarray(M) for M in matrices))
        if self.num.size or self.den.size:
            if self.den.size == 0 or self.den[0] == 0:
                raise BuildError("must have a non-zero leading coefficient", "den")
            if self.num.size > self.den.size:
                raise BuildError("an improper transfer function cannot be realised", "num")
            from scipy.signal import tf2ss

            return as_matrices(*tf2ss(self.num, self.den))
        return as_matrices(self.A, self.B, self.C, self.D)

    def matrices(self, dt: float) -> tuple[np.ndarray, ...]:
        A, B, C, D = self.continuous()
        method = "bilinear" if self.method == "tustin" else "zoh"
        from scipy.signal import cont2discrete

        Ad, Bd, Cd, Dd, _ = cont2discrete((A, B, C, D), dt, method=method)
        return Ad, Bd, Cd, Dd

    def spec_values(self) -> dict[str, Any]:
        values = super().spec_values()
        if self.system is None:
            return values
        return matrices_for_spec(values, self.continuous())
