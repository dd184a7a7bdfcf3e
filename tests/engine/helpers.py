"""Small diagram builders shared by the engine tests."""

from __future__ import annotations

import numpy as np

from blocks import Diagram, Results, System


def p_loop(gain: float, name: str = "p_loop") -> Diagram:
    """err = r - y, u = gain err, plant 1/s (ZOH); err.u1 is left for the reference."""
    d = Diagram(name)
    d.add("err", "sum", signs="+-")
    d.add("ctrl", "gain", gain=gain)
    d.add("plant", "lti", num=[1.0], den=[1.0, 0.0])
    d.connect("plant.y", "err.u2")
    d.connect("err.y", "ctrl.u")
    d.connect("ctrl.y", "plant.u")
    return d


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
