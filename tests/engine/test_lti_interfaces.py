"""The forms of the lti and state_space blocks: one form each (a D beside num/den is refused),
and discrete python-control or scipy.signal systems run as state_space at their sample time."""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.signal

from blocks import BuildError, Diagram, Results

TS = 1e-2
N = 50
CONTINUOUS = control.tf([2.0], [1.0, 3.0])  # 2/(s + 3)
SCIPY_CONTINUOUS = scipy.signal.StateSpace(-3.0, 2.0, 1.0, 0.0)  # the same


def zoh_step_response(dt: float, samples: int) -> np.ndarray:
    """Exact ZOH of 2/(s + 3) under a unit step at t = 0: (2/3)(1 - exp(-3 k dt))."""
    return 2 / 3 * (1 - np.exp(-3 * np.arange(samples) * dt))


def sampled_diagram() -> Diagram:
    """A unit step into 2/(s + 3) sampled by python-control, by scipy.signal, and at 2 TS."""
    d = Diagram("sampled")
    d.add("src", "step")
    d.add("control", "state_space", system=control.sample_system(CONTINUOUS, TS))
    d.add("scipy", "state_space", system=SCIPY_CONTINUOUS.to_discrete(TS))
    d.add("slow", "state_space", system=control.sample_system(CONTINUOUS, 2 * TS), rate=2)
    for name in ("control", "scipy", "slow"):
        d.connect("src.y", f"{name}.u")
    return d


@pytest.fixture(scope="module")
def sampled() -> Results:
    """The sampled diagram run N samples at TS."""
    return sampled_diagram().build(TS).run(samples=N, progress=False)


@pytest.mark.parametrize("name", ["control", "scipy"])
def test_discrete_system_runs_as_state_space(sampled: Results, name: str) -> None:
    """control.sample_system(sys, Ts) or scipy's to_discrete(Ts) in a state_space block run the
    exact ZOH recursion of the continuous system."""
    np.testing.assert_allclose(sampled[f"{name}.y"], zoh_step_response(TS, N), atol=1e-14)


def test_discrete_system_at_the_blocks_own_rate(sampled: Results) -> None:
    """rate 2: a system sampled at 2 Ts runs every other sample, held in between."""
    y = sampled["slow.y"]
    np.testing.assert_allclose(y[::2], zoh_step_response(2 * TS, N // 2), atol=1e-14)
    np.testing.assert_array_equal(y[1::2], y[::2])


def test_discrete_system_in_a_spec_is_its_matrices() -> None:
    """A spec holds no objects: the system's discrete matrices take its place."""
    block = sampled_diagram().to_spec(TS).data["blocks"]["control"]
    assert "system" not in block
    (A,), (B,), (C,), (D,) = (np.ravel(block[name]) for name in "ABCD")
    got = (A, B * C, D)  # the realisation's scaling of B and C is free, their product is not
    assert got == pytest.approx((np.exp(-3 * TS), 2 / 3 * (1 - np.exp(-3 * TS)), 0.0))


def test_sample_time_mismatch_is_refused_naming_both() -> None:
    """A system sampled at 10 ms in a block that runs at 1 ms would run 10x too fast."""
    d = Diagram()
    d.add("src", "step")
    d.add("c", "state_space", system=control.sample_system(CONTINUOUS, TS))
    d.connect("src.y", "c.u")
    with pytest.raises(BuildError, match=r"dt = 0\.01 s .* 0\.001 s") as error:
        d.build(TS / 10)
    assert error.value.key == "c.system"


@pytest.mark.parametrize(
    ("kind", "values", "key", "match"),
    [
        ("lti", {"num": [1.0], "den": [1.0, 1.0], "D": 1.0}, "D", "num, den"),
        ("lti", {"system": CONTINUOUS, "D": 1.0}, "D", "system"),
        ("lti", {"system": CONTINUOUS, "B": [[1.0]]}, "B", "system"),
        ("state_space", {"system": control.sample_system(CONTINUOUS, TS), "D": 1.0}, "D", "system"),
        ("state_space", {"system": CONTINUOUS}, "system", "lti block"),
        ("lti", {"system": control.sample_system(CONTINUOUS, TS)}, "system", "state_space"),
        ("lti", {"system": scipy.signal.dlti([1.0], [1.0, -0.5])}, "system", "state_space"),
    ],
)
def test_a_second_form_or_the_wrong_time_base_is_refused(
    kind: str, values: dict, key: str, match: str
) -> None:
    """num, den or a system define D too: a D (or matrix) beside them would be ignored."""
    with pytest.raises(BuildError, match=match) as error:
        Diagram().add("c", kind, **values)
    assert error.value.key == f"c.{key}"
