"""Allocation-free helpers for kernels (njit).

Two costs to avoid in kernels, measured here: numba's slice assignment `y[:] = v` (~80 ns a
call; a loop costs ~2 ns) and calls to other njit functions taking arrays (reference counts
on every array, ~10 ns a call): write the loops in the kernel, or use `assign`, which numba
inlines.
"""

from __future__ import annotations

import numba
import numpy as np
from numba.extending import overload


def assign(dst: np.ndarray, value: float | np.ndarray) -> None:
    """dst[:] = value for a scalar or an array of dst's length, without numba's slice path."""
    dst[:] = value


@overload(assign, inline="always")
def _assign(dst, value):
    if isinstance(value, numba.types.Number):

        def fill(dst, value):
            for i in range(dst.shape[0]):
                dst[i] = value

        return fill

    def copy(dst, value):
        for i in range(dst.shape[0]):
            dst[i] = value[i]

    return copy


def accumulate_nonfinite(guard: np.ndarray, values: np.ndarray, n: int) -> None:
    """guard[:n] += values[:n] * 0: guard stays 0 while every value it has seen is finite and
    turns NaN at the first NaN or Inf, so one check at the end covers every sample."""
    with np.errstate(invalid="ignore"):  # Inf * 0 is the NaN wanted, not a warning
        guard[:n] += values[:n] * 0.0


@overload(accumulate_nonfinite, inline="always")
def _accumulate_nonfinite(guard, values, n):
    def accumulate(guard, values, n):  # independent elements: LLVM vectorizes the loop
        for j in range(n):
            guard[j] += values[j] * 0.0

    return accumulate


@numba.njit
def nonfinite(values: np.ndarray, n: int) -> bool:
    """Whether values[:n] holds a NaN or an Inf: four independent sums of v * 0 (0 or NaN),
    so the check costs about n/4 cycles instead of a serial chain of n additions."""
    s0 = s1 = s2 = s3 = 0.0
    j = 0
    while j + 4 <= n:
        s0 += values[j] * 0.0
        s1 += values[j + 1] * 0.0
        s2 += values[j + 2] * 0.0
        s3 += values[j + 3] * 0.0
        j += 4
    while j < n:
        s0 += values[j] * 0.0
        j += 1
    total = (s0 + s1) + (s2 + s3)
    return total != total


@numba.njit(inline="always")
def state_space_output(
    C: np.ndarray, D: np.ndarray, x: np.ndarray, u: np.ndarray, y: np.ndarray
) -> None:
    """y = D u + C x, in place: the output of a discrete state space (input term first)."""
    for i in range(C.shape[0]):
        acc = 0.0
        for j in range(D.shape[1]):
            acc += D[i, j] * u[j]
        for j in range(C.shape[1]):
            acc += C[i, j] * x[j]
        y[i] = acc


@numba.njit(inline="always")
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
