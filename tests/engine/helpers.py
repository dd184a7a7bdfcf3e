"""Small diagram builders shared by the engine tests."""

from __future__ import annotations

import numpy as np

from blocks import Diagram, Results, System


def build_both(diagram: Diagram, Ts: float, **kwargs: object) -> tuple[System, System]:
    """The diagram built compiled and in Python mode."""
    return diagram.build(Ts, **kwargs), diagram.build(Ts, mode="python", **kwargs)


def run(diagram: Diagram, Ts: float, samples: int, **kwargs: object) -> Results:
    """Build compiled and run `samples` samples."""
    return diagram.build(Ts, **kwargs).run(samples=samples, progress=False)


def assert_same_results(a: Results, b: Results) -> None:
    """Same signals, same values to the last bit."""
    assert list(a) == list(b)
    np.testing.assert_array_equal(a.t, b.t)
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
