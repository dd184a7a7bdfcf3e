"""Discrete-time dynamics: delay z^-k, discrete integrator, discrete state space (A, B, C, D)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..block import Block, kernel
from ..errors import BuildError
from ..kernels import state_space_output, state_space_update
from ..params import Param
from ..registry import register
from ._base import Elementwise
from ._systems import check_one_form, matrices_for_spec, system_matrices


@register
class Delay(Elementwise):
    """y[k] = u[k - samples] (z^-samples), `initial` before the first input arrives.

    State: a ring buffer of `samples` rows of width, then the read position.
    """

    type_name = "delay"
    affine = True
    samples = Param(1, "delay in samples of the block", kind="integer", minimum=1, maximum=10**7)
    initial = Param(0.0, "output before the first delayed input (scalar or vector)", shape=None)
    feedthrough = {"y": ()}

    def check(self) -> None:
        self.per_channel("initial")

    def n_states(self) -> int:
        return self.samples * self.width + 1

    def initial_state(self) -> np.ndarray:
        ring = np.broadcast_to(self.per_channel("initial"), (self.samples, self.width))
        return np.concatenate([ring.ravel(), [0.0]])

    def counter_states(self) -> tuple[int, ...]:
        return (self.samples * self.width,)  # the read position

    def kernel_params(self, dt: float) -> dict[str, np.ndarray]:
        return {"shape": np.array([self.samples, self.width], dtype=np.int64)}

    @kernel
    def output(t, p, x, u, y):
        width = p.shape[1]
        head = int(x[x.shape[0] - 1]) * width
        for i in range(width):
            y.y[i] = x[head + i]

    @kernel
    def update(t, p, x, u):
        samples, width = p.shape[0], p.shape[1]
        position = int(x[x.shape[0] - 1])
        for i in range(width):
            x[position * width + i] = u.u[i]
        x[x.shape[0] - 1] = (position + 1) % samples


_INTEGRATORS = ("forward_euler", "backward_euler", "trapezoidal")


@register
class Integrator(Elementwise):
    """Discrete integrator of gain * u at the block's sample time dt.

    forward_euler: y[k] = x[k], no feedthrough (usable to break loops); backward_euler:
    y[k] = x[k] + K dt u[k]; trapezoidal: y[k] = x[k] + K dt/2 u[k]. In all, x[k+1] = y[k] +
    (forward: K dt u[k]; backward: 0; trapezoidal: K dt/2 u[k]), x[0] = initial.
    """

    affine = True

    type_name = "integrator"
    method = Param("forward_euler", "discretisation", kind="choice", choices=_INTEGRATORS)
    gain = Param(1.0, "integrator gain K")
    initial = Param(0.0, "initial value (scalar or vector)", shape=None)

    def check(self) -> None:
        self.per_channel("initial")

    def direct_feedthrough(self) -> dict[str, tuple[str, ...]]:
        return {"y": () if self.method == "forward_euler" else ("u",)}

    def n_states(self) -> int:
        return self.width

    def initial_state(self) -> np.ndarray:
        return self.per_channel("initial")

    def kernel_params(self, dt: float) -> dict[str, np.ndarray]:
        step = float(self.gain) * dt
        now = {"forward_euler": 0.0, "backward_euler": step, "trapezoidal": step / 2}[self.method]
        return {"now": np.array([now]), "later": np.array([step - now])}

    @kernel
    def output(t, p, x, u, y):
        for i in range(x.shape[0]):
            y.y[i] = x[i] + p.now[0] * u.u[i]

    @kernel
    def update(t, p, x, u):
        for i in range(x.shape[0]):
            x[i] += (p.now[0] + p.later[0]) * u.u[i]


def check_state_space(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray) -> None:
    """Raise a BuildError naming the matrix whose shape does not fit the others."""
    n = A.shape[0]
    if A.shape != (n, n):
        raise BuildError(f"must be square, got shape {A.shape}", "A")
    if B.shape[0] != n:
        raise BuildError(f"must have {n} rows (A is {n}x{n}), got shape {B.shape}", "B")
    if C.shape[1] != n:
        raise BuildError(f"must have {n} columns (A is {n}x{n}), got shape {C.shape}", "C")
    if D.shape != (C.shape[0], B.shape[1]):
        raise BuildError(
            f"must have shape {(C.shape[0], B.shape[1])} (rows of C x columns of B), got {D.shape}",
            "D",
        )


class StateSpaceKernels(Block):
    """Shared ports, feedthrough and kernels of x+ = A x + B u, y = C x + D u blocks.

    Subclasses provide `matrices(dt)` -> (A, B, C, D) of the discrete system at dt.
    """

    affine = True

    def matrices(self, dt: float) -> tuple[np.ndarray, ...]:
        raise NotImplementedError

    def _shapes(self) -> tuple[np.ndarray, ...]:
        return self.matrices(1.0)

    def input_widths(self) -> dict[str, int]:
        return {"u": self._shapes()[1].shape[1]}

    def output_widths(self) -> dict[str, int]:
        return {"y": self._shapes()[2].shape[0]}

    def n_states(self) -> int:
        return self._shapes()[0].shape[0]

    def direct_feedthrough(self) -> dict[str, tuple[str, ...]]:
        return {"y": ("u",) if np.any(self._shapes()[3] != 0) else ()}

    def initial_state(self) -> np.ndarray:
        x0 = self.parameters.get("x0", np.zeros(0))
        if x0.size == 0:
            return np.zeros(self.n_states())
        if x0.shape != (self.n_states(),):
            raise BuildError(f"must have {self.n_states()} entries, got shape {x0.shape}", "x0")
        return x0.astype(np.float64)

    def kernel_params(self, dt: float) -> dict[str, np.ndarray]:
        A, B, C, D = (np.ascontiguousarray(M, dtype=np.float64) for M in self.matrices(dt))
        return {"A": A, "B": B, "C": C, "D": D, "work": np.zeros(A.shape[0])}

    @kernel
    def output(t, p, x, u, y):
        state_space_output(p.C, p.D, x, u.u, y.y)

    @kernel
    def update(t, p, x, u):
        state_space_update(p.A, p.B, x, u.u, p.work)


def as_matrices(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray
) -> tuple[np.ndarray, ...]:
    """Parameters as 2-D matrices: scalars 1x1, a vector B a column, a vector C a row; D = 0
    (a scalar zero) stands for the zero matrix of the right shape."""
    A = np.atleast_2d(A).astype(np.float64)
    B = (B.reshape(-1, 1) if B.ndim == 1 else np.atleast_2d(B)).astype(np.float64)
    C = np.atleast_2d(C).astype(np.float64)
    D = np.atleast_2d(D).astype(np.float64)
    if D.shape == (1, 1) and D[0, 0] == 0:
        D = np.zeros((C.shape[0], B.shape[1]))
    return A, B, C, D


@register
class StateSpace(StateSpaceKernels):
    """Discrete state space at the block's sample time: x+ = A x + B u, y = C x + D u.

    A, B, C (D) or a discrete system object (control.sample_system(sys, Ts), scipy.signal.dlti)
    whose dt is the block's sample time (rate x Ts), or True (any).
    """

    type_name = "state_space"
    A = Param((), "state matrix (n x n)", shape=None)
    B = Param((), "input matrix (n x m)", shape=None)
    C = Param((), "output matrix (p x n)", shape=None)
    D = Param(0.0, "feedthrough (p x m); 0 means none", shape=None)
    system = Param(None, "a discrete scipy.signal or python-control system object", kind="object")
    x0 = Param((), "initial state (empty: zeros)", shape=(None,))

    def check(self) -> None:
        check_one_form(self, {"system": self.system is not None})
        check_state_space(*self._shapes())
        self.initial_state()

    def discrete(self) -> tuple[tuple[np.ndarray, ...], float | bool]:
        """(A, B, C, D) and the sample time they hold for (True: any)."""
        if self.system is None:
            return as_matrices(self.A, self.B, self.C, self.D), True
        matrices, timebase = system_matrices(self.system)
        if not timebase:
            raise BuildError(
                "must be a discrete-time system (dt set): a continuous one goes in an lti block",
                "system",
            )
        return as_matrices(*(np.asarray(M) for M in matrices)), timebase

    def _shapes(self) -> tuple[np.ndarray, ...]:
        return self.discrete()[0]

    def matrices(self, dt: float) -> tuple[np.ndarray, ...]:
        matrices, timebase = self.discrete()
        if timebase is not True and not math.isclose(timebase, dt, rel_tol=1e-9):
            raise BuildError(
                f"is sampled at dt = {timebase:g} s but the block runs at {dt:g} s "
                "(rate x Ts): sample it at the block's rate",
                "system",
            )
        return matrices

    def spec_values(self) -> dict[str, Any]:
        values = super().spec_values()
        if self.system is None:
            return values
        return matrices_for_spec(values, self._shapes())
