"""The moving point of interest r_p(t) and the compliance seen there, C(t) = C(r_p(t)).

The paper's POI (eq. 23, docs/model.md section 3) is r_p(t) = r0 (1 - cos(w t)). The njit forms run
inside kernels (per RK4 stage); the NumPy forms, the same code, serve checks and tests. Kernels
that need the POI at times of their own take a PoiEvaluator: an njit function
poi(t, poi_params) -> (r_p, r_p', r_p''), with its parameters in a float array.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from blocks.loop_cache import kernel_helper
from plants.compliance import StaticCompliance

FloatArray = NDArray[np.float64]
PoiEvaluator = Callable[[float, FloatArray], tuple[float, float, float]]

R0 = 0.1
OMEGA = 12.5 * math.pi


@kernel_helper
def poi_cosine_values(t: float, r0: float, w: float) -> tuple[float, float, float]:
    """r_p, r_p' and r_p'' of r_p(t) = r0 (1 - cos(w t)), allocation-free for kernels."""
    c, s = np.cos(w * t), np.sin(w * t)
    return r0 * (1.0 - c), r0 * w * s, r0 * w * w * c


@numba.njit(cache=True, error_model="numpy", inline="always")
def poi_cosine_at(t: float, params: FloatArray) -> tuple[float, float, float]:
    """The cosine POI as a PoiEvaluator: params = [r0, w]."""
    return poi_cosine_values(t, params[0], params[1])


@numba.njit(cache=True, error_model="numpy")
def poi_cosine(t: float, r0: float, w: float, out: FloatArray) -> None:
    """Fill out[0:3] with [r_p, r_p', r_p''] of the cosine POI at time t."""
    out[0], out[1], out[2] = poi_cosine_values(t, r0, w)


def poi_cosine_array(
    t: ArrayLike, r0: float = R0, w: float = OMEGA
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """r_p, r_p', r_p'' of the cosine POI at the times t (NumPy, any shape)."""
    return poi_cosine_values.py_func(np.asarray(t, dtype=float), r0, w)


def poi_position(t: ArrayLike, r0: float = R0, w: float = OMEGA) -> FloatArray:
    """r_p(t) of the cosine POI, the trajectory the checks of controllers.feasibility sample."""
    return poi_cosine_array(t, r0, w)[0]


@kernel_helper
def chain_rule(C_r: float, C_rr: float, rd: float, rdd: float) -> tuple[float, float]:
    """Time derivatives C' = C_r r' and C'' = C_rr r'^2 + C_r r'' along r(t)."""
    return C_r * rd, C_rr * rd * rd + C_r * rdd


def compliance_in_time(
    model: StaticCompliance, r: ArrayLike, rd: ArrayLike, rdd: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """C(t), C'(t), C''(t) at POI samples (r, r', r'') by the chain rule."""
    C, C_r, C_rr = model.derivatives(r)
    rates = chain_rule.py_func(C_r, C_rr, np.asarray(rd, dtype=float), np.asarray(rdd, float))
    return C, *rates
