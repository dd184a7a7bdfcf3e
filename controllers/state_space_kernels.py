"""Allocation-free kernel arithmetic of a discrete state space x+ = A x + B u, y = C x + D u, for
controller blocks whose ports carry their own names (the PID's e and u).

Each sum starts with the input term (D u, B u), then adds the state's; the engine's
`state_space` block (blocks.library.discrete) adds them the other way round, which differs in
the last bit.
"""

from __future__ import annotations

import numba
import numpy as np

from blocks.kernels import assign

inline = numba.njit(inline="always")


@inline
def state_space_output(
    C: np.ndarray, D: np.ndarray, x: np.ndarray, u: np.ndarray, y: np.ndarray
) -> None:
    """y = D u + C x, in place."""
    for i in range(C.shape[0]):
        acc = 0.0
        for j in range(D.shape[1]):
            acc += D[i, j] * u[j]
        for j in range(C.shape[1]):
            acc += C[i, j] * x[j]
        y[i] = acc


@inline
def state_space_update(
    A: np.ndarray, B: np.ndarray, x: np.ndarray, u: np.ndarray, work: np.ndarray
) -> None:
    """x = B u + A x, in place; `work` is scratch of the state's length."""
    for i in range(A.shape[0]):
        acc = 0.0
        for j in range(B.shape[1]):
            acc += B[i, j] * u[j]
        for j in range(A.shape[1]):
            acc += A[i, j] * x[j]
        work[i] = acc
    assign(x, work)
