"""Allocation-free helpers for kernels (njit). Numba's slice assignment `y[:] = v` costs
~80 ns a call, a loop ~2 ns: kernels write through these instead."""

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


@numba.njit(inline="always")
def matvec_add(M: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
    """out += M v, without allocating."""
    for i in range(M.shape[0]):
        acc = 0.0
        for j in range(M.shape[1]):
            acc += M[i, j] * v[j]
        out[i] += acc


@numba.njit(inline="always")
def matvec(M: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
    """out = M v, without allocating."""
    assign(out, 0.0)
    matvec_add(M, v, out)


@numba.njit(inline="always")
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
