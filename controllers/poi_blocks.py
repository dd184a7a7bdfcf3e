"""POI blocks: the moving point of interest r_p(t), as ports and as a model of itself.

Outputs r_p (width 1, for the plant) and poi = [r_p, r_p', r_p''] (width 3, for feedforward).
A PoiSource also describes itself to the blocks it drives, which need the POI at times of their
own: `evaluator()` is the njit PoiEvaluator and its parameter array (feedforward kernels call it
at RK4 stage times), `trajectory(t)` gives r_p and `states(t)` [r_p, r_p', r_p''] at times t
(build-time checks) and `default_span()` the time span those checks cover when the run length
is not known.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import cache

import numba
import numpy as np
from numpy.typing import ArrayLike

from blocks import Block, BuildError, Param, register
from controllers.poi import (
    OMEGA,
    R0,
    FloatArray,
    PoiEvaluator,
    poi_cosine_array,
    poi_cosine_at,
    poi_position,
)


@cache
def _poi_kernel(evaluator: PoiEvaluator) -> Callable[..., None]:
    """The output kernel of a POI block with this evaluator (one per evaluator)."""

    @numba.njit(error_model="numpy")
    def output(t, p, x, u, y):
        y.poi[0], y.poi[1], y.poi[2] = evaluator(t, p.poi)
        y.r_p[0] = y.poi[0]

    return output


class PoiSource(Block):
    """Base of the POI blocks: ports, the kernel from `evaluator()`, the description methods."""

    outputs = {"r_p": 1, "poi": 3}
    feedthrough = {"r_p": (), "poi": ()}

    def evaluator(self) -> tuple[PoiEvaluator, FloatArray]:
        """The njit evaluator poi(t, params) -> (r_p, r_p', r_p'') and its params array."""
        raise NotImplementedError

    def trajectory(self, t: ArrayLike) -> FloatArray:
        """r_p at the times t (any shape) [m]."""
        raise NotImplementedError

    def states(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """r_p, r_p', r_p'' at the times t (any shape): the evaluator at each time."""
        evaluator, params = self.evaluator()
        times = np.asarray(t, dtype=float)
        values = [evaluator(float(ti), params) for ti in times.ravel()]
        rows = np.array(values, dtype=float).reshape(*times.shape, 3)
        return rows[..., 0], rows[..., 1], rows[..., 2]

    def default_span(self) -> float:
        """The span [0, T] build-time checks cover when the run length is not given [s]."""
        raise NotImplementedError

    def kernel_params(self, dt: float) -> dict[str, np.ndarray]:
        return {"poi": self.evaluator()[1]}

    def kernels(self) -> tuple[Callable[..., None], None]:
        return _poi_kernel(self.evaluator()[0]), None


@register
class PoiCosine(PoiSource):
    """r_p(t) = r0 (1 - cos(omega t)), the paper's POI (eq. 23, docs/model.md section 3)."""

    type_name = "poi_cosine"
    r0 = Param(R0, "amplitude: r_p sweeps [0, 2 r0] [m]", minimum=0.0)
    omega = Param(OMEGA, "angular frequency [rad/s]", positive=True)

    def evaluator(self) -> tuple[PoiEvaluator, FloatArray]:
        return poi_cosine_at, np.array([float(self.r0), float(self.omega)])

    def trajectory(self, t: ArrayLike) -> FloatArray:
        return poi_position(t, float(self.r0), float(self.omega))

    def states(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        return poi_cosine_array(t, float(self.r0), float(self.omega))

    def default_span(self) -> float:
        """One period 2 pi / omega."""
        return 2.0 * math.pi / float(self.omega)


@cache
def _function_evaluator(function: Callable[[float], object]) -> PoiEvaluator:
    """The user's njit function of time as a PoiEvaluator (parameters unused)."""

    @numba.njit(error_model="numpy")
    def evaluate(t, params):
        values = function(t)
        return values[0], values[1], values[2]

    return evaluate


@register
class PoiFunction(PoiSource):
    """[r_p, r_p', r_p''] = function(t), a user's njit function returning 3 values."""

    type_name = "poi_function"
    function = Param(
        doc="njit function of time returning [r_p, r_p', r_p''] (array or tuple), "
        "or 'module:function'",
        kind="function",
    )
    period = Param(
        1.0, "span [0, period] build-time checks cover without a run length [s]", positive=True
    )

    def check(self) -> None:
        values = np.asarray(self.function(0.0), dtype=float)
        if values.shape != (3,):
            raise BuildError(
                f"must return 3 values [r_p, r_p', r_p''], got shape {values.shape} at t = 0",
                "function",
            )

    def evaluator(self) -> tuple[PoiEvaluator, FloatArray]:
        return _function_evaluator(self.function), np.zeros(0)

    def trajectory(self, t: ArrayLike) -> FloatArray:
        times = np.asarray(t, dtype=float)
        values = [self.function(float(ti))[0] for ti in times.ravel()]
        return np.array(values, dtype=float).reshape(times.shape)

    def default_span(self) -> float:
        return float(self.period)
