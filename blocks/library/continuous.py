"""Continuous LTI systems discretised at the block's sample time: exact ZOH or Tustin."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import BuildError
from ..params import Param
from ..registry import register
from .discrete import StateSpaceKernels, as_matrices, check_state_space


def system_matrices(system: Any) -> tuple[np.ndarray, ...]:
    """(A, B, C, D) of a scipy.signal LTI system or a python-control StateSpace/TransferFunction."""
    import scipy.signal  # here, not at import: it costs ~0.8 s of every process's start

    if isinstance(system, scipy.signal.lti):
        if system.dt is not None:
            raise BuildError("must be a continuous-time system (dt is set)", "system")
        ss = system.to_ss()
        return ss.A, ss.B, ss.C, ss.D
    module = type(system).__module__ or ""
    if module.startswith("control"):
        import control  # optional; the object proves it is installed

        if not control.isctime(system):
            raise BuildError("must be a continuous-time system (dt is set)", "system")
        ss = control.ss(system)
        return np.asarray(ss.A), np.asarray(ss.B), np.asarray(ss.C), np.asarray(ss.D)
    raise BuildError(
        f"must be a scipy.signal or python-control system, got {type(system).__name__}", "system"
    )


@register
class LTI(StateSpaceKernels):
    """A continuous LTI system (A, B, C, D; or num/den; or a system object) run in discrete time.

    method `zoh` is exact for inputs held over each sample; `tustin` is the bilinear map.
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
        given = {
            "A, B, C, D": self.A.size > 0,
            "num, den": self.num.size > 0 or self.den.size > 0,
            "system": self.system is not None,
        }
        if sum(given.values()) != 1:
            raise BuildError(
                "give exactly one of: A, B, C, D; num, den; system "
                f"(given: {', '.join(k for k, v in given.items() if v) or 'none'})",
                "system",
            )
        check_state_space(*self.continuous())
        self.initial_state()

    def continuous(self) -> tuple[np.ndarray, ...]:
        """The continuous-time (A, B, C, D)."""
        if self.system is not None:
            return as_matrices(*(np.asarray(M) for M in system_matrices(self.system)))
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
        if self.system is not None:
            A, B, C, D = self.continuous()
            values.pop("system")
            values.update(A=A.tolist(), B=B.tolist(), C=C.tolist(), D=D.tolist())
        return values
