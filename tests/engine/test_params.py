"""A number parameter's float, validated without the array checks (a sweep's every run),
gives what the array checks give: the same read-only value, or the same error."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from blocks import BuildError, Param
from blocks.params import _number, _number_array

PARAMS = [
    Param(1.0, "a scalar", name="scalar"),
    Param(1.0, "any shape", shape=None, name="any"),
    Param(1.0, "positive", positive=True, name="positive"),
    Param(0.5, "a fraction", minimum=0.0, maximum=1.0, name="fraction"),
    Param(0.5, "inside", above=-2.0, below=3, name="inside"),
    Param([1.0], "a vector", shape=(None,), name="vector"),
]


def _outcome(validate, param: Param, value: float) -> tuple[str, object]:
    try:
        array = validate(param, value)
    except BuildError as exc:
        return "error", str(exc)
    assert not array.flags.writeable
    return "value", (array.shape, array.dtype, array.tobytes())


@pytest.mark.parametrize("param", PARAMS, ids=[p.doc for p in PARAMS])
@given(value=st.floats(allow_nan=True, allow_infinity=True))
@example(value=0.0)
@example(value=-0.0)
@example(value=1.0)
@example(value=3.0)
@example(value=-2.0)
@example(value=math.nextafter(3.0, 0.0))
@example(value=math.nan)
@example(value=math.inf)
def test_a_float_is_validated_as_its_array_would_be(param: Param, value: float) -> None:
    assert _outcome(_number, param, value) == _outcome(_number_array, param, value)
    numpy_float = np.float64(value)  # a float too (a sweep's values may be NumPy's)
    assert _outcome(_number, param, numpy_float) == _outcome(_number_array, param, numpy_float)
