"""Allocation-free small matrix kernels shared by the library blocks (njit)."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit
def matvec(M: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
    """out = M v, without allocating."""
    out[:] = 0.0
    matvec_add(M, v, out)


@numba.njit
def matvec_add(M: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
    """out += M v, without allocating."""
    for i in range(M.shape[0]):
        acc = 0.0
        for j in range(M.shape[1]):
            acc += M[i, j] * v[j]
        out[i] += acc
