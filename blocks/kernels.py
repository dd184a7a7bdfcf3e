"""Allocation-free helpers for kernels (njit), and how the loop calls kernels (`inlined`).

Costs to avoid in kernels, measured here: numba's slice assignment `y[:] = v` (~80 ns a call;
a loop costs ~2 ns) and calls to other njit functions taking arrays, and an `if` around code
that uses arrays: on the error path of such a call and across such a branch numba keeps the
reference counts of the kernel's arrays, two atomic operations per array and call (~200 ns in
a kernel of 13 arrays). Write the loops in the kernel, use `assign`, which numba inlines, and
helpers that are blocks.loop_cache.kernel_helper (LLVM inlines them, compiled once) or
njit(inline="always") (numba inlines their IR, typed again at every call). Of libm (glibc), a
cos or sin right after an exp costs ~25 ns more than after another cos: evaluate them in
groups (plants.beam_kernels).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numba
import numpy as np
from numba.core.registry import CPUDispatcher
from numba.extending import overload

_INLINED: dict[Any, Any] = {}


_UNWRAPPED = {"no_cpython_wrapper": True, "no_cfunc_wrapper": True}


class LoopOnly(CPUDispatcher):
    """An njit function for compiled code (the loop, its kernels), compiled without the
    wrappers through which Python would call it: a Python wrapper unpacking p, u and y is a
    third of a small kernel's compile. Called from Python, it runs as Python (its py_func),
    as in a diagram's python mode. Its targetoptions are its body's: numba.jit(**them) compiles
    the same function with the wrappers."""

    def __init__(
        self, py_func: Callable[..., Any], locals: Any = None, targetoptions: Any = None
    ) -> None:
        options = dict(targetoptions or {})
        super().__init__(py_func, locals, {**options, **_UNWRAPPED})
        self.targetoptions = options

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self.py_func(*args, **kwargs)


def loop_only(py_func: Callable[..., Any], **options: Any) -> LoopOnly:
    """`py_func` as a LoopOnly dispatcher with numba's target `options`."""
    return LoopOnly(py_func, targetoptions=options)


def inlined(kernel: Any) -> Any:
    """The njit `kernel` as the loop calls it: LoopOnly, compiled with forceinline, so that LLVM
    inlines it into the loop. A call costs more than most kernels: every array of p, u, y and
    x goes as 7 to 9 words (measured on the paper loop: 600 instead of 330 ns per sample)."""
    if not isinstance(kernel, CPUDispatcher) or isinstance(kernel, LoopOnly):
        return kernel
    if kernel not in _INLINED:
        _INLINED[kernel] = loop_only(kernel.py_func, **kernel.targetoptions, forceinline=True)
    return _INLINED[kernel]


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


@numba.njit(forceinline=True, fastmath={"reassoc"})
def accumulate_nonfinite(seen: float, values: np.ndarray, start: int, stop: int) -> float:
    """seen + sum(values[start:stop]) * 0: 0 while every value seen is finite, NaN from the
    first NaN or Inf on (or from a sum that overflows, a false alarm), so one check at the end
    covers every sample."""
    total = 0.0
    for j in range(start, stop):
        total += values[j]
    return seen + total * 0.0


def _nonfinite(values: np.ndarray) -> bool:
    """Whether `values` holds a NaN or an Inf: four independent sums of v * 0 (0 or NaN), so
    the check costs about n/4 cycles instead of a serial chain of n additions."""
    n = values.shape[0]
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


nonfinite = loop_only(_nonfinite)  # the loop's checks: one compile for every slice it checks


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
