"""Setpoint and POI blocks in a diagram against the planner and the POI formulas they wrap."""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest

from blocks import BuildError, Diagram, Results
from controllers.poi_blocks import PoiCosine, PoiFunction
from controllers.setpoint import plan_scan_sequence, plan_snap_profile
from controllers.setpoint_blocks import ScanSequenceSetpoint, Setpoint

TS = 1e-4
T_END = 0.65  # the scan sequence's second move ends at 0.62 s
BOUNDS = {"distance": 0.03, "v_max": 0.125, "a_max": 5.0, "j_max": 500.0, "s_max": 1e5}
RATE = 3  # the rounded setpoint runs at 3 Ts: its 5 ms phases become 17 samples (5.1 ms)
R0, W = 0.05, 30.0  # the function POI: r0 (1 - cos(w t))


@numba.njit
def wobble(t: float) -> np.ndarray:
    """[r_p, r_p', r_p''] of r0 (1 - cos(w t)), the POI of the poi_function block."""
    return np.array(
        [R0 * (1 - math.cos(W * t)), R0 * W * math.sin(W * t), R0 * W**2 * math.cos(W * t)]
    )


@pytest.fixture(scope="module")
def run() -> Results:
    """Every source block in one diagram, run over the whole scan sequence."""
    d = Diagram("sources")
    d.add("move", Setpoint())
    d.add("rounded", Setpoint(rate=RATE, round_to_samples=True))
    d.add("scan", ScanSequenceSetpoint(n_moves=2, dwell=0.05))
    d.add("cosine", PoiCosine())
    d.add("function", PoiFunction(function=wobble))
    return d.build(Ts=TS).run(t_end=T_END)


def test_setpoint_outputs_the_planned_profile(run: Results) -> None:
    """ref = [p, v, a, j, s] of plan_snap_profile at every sample."""
    profile = plan_snap_profile(**BOUNDS, t0=0.01)
    np.testing.assert_allclose(run["move.ref"], profile.evaluate(run.t).T, rtol=1e-14, atol=1e-16)
    assert Setpoint().scan_interval() == pytest.approx((0.05, 0.25), rel=1e-12)


def test_rounded_setpoint_plans_at_its_own_rate(run: Results) -> None:
    """round_to_samples rounds the phases to the block's sample time and holds in between."""
    dt = RATE * TS
    profile = plan_snap_profile(**BOUNDS, t0=0.01, Ts=dt)
    assert profile.t_s == pytest.approx(17 * dt, rel=1e-12)
    t = run.t[::RATE]
    np.testing.assert_allclose(run["rounded.ref"][::RATE], profile.evaluate(t).T, atol=1e-14)
    np.testing.assert_array_equal(run["rounded.ref"][1::RATE], run["rounded.ref"][::RATE])
    block = Setpoint(rate=RATE, round_to_samples=True)
    assert block.scan_interval(TS) == pytest.approx(profile.scan_interval, rel=1e-12)
    with pytest.raises(ValueError, match="sample time"):
        block.scan_interval()


def test_scan_sequence_outputs_the_planned_sequence(run: Results) -> None:
    """Forward, dwell, back: the block equals plan_scan_sequence, and so do its scan intervals."""
    sequence = plan_scan_sequence(**BOUNDS, n_moves=2, dwell=0.05, t0=0.01)
    np.testing.assert_allclose(run["scan.ref"], sequence.evaluate(run.t).T, rtol=1e-14, atol=1e-15)
    assert run["scan.ref"][-1, 0] == pytest.approx(0.0, abs=1e-15)  # back at the start
    block = ScanSequenceSetpoint(n_moves=2, dwell=0.05)
    assert block.scan_intervals() == sequence.scan_intervals


def test_poi_cosine_outputs_and_trajectory(run: Results) -> None:
    """r_p = r0 (1 - cos(w t)) and its derivatives, with the paper's r0 = 0.1 m, w = 12.5 pi."""
    w, t = 12.5 * math.pi, run.t
    expected = 0.1 * np.array([1 - np.cos(w * t), w * np.sin(w * t), w**2 * np.cos(w * t)]).T
    np.testing.assert_allclose(run["cosine.poi"], expected, rtol=1e-13, atol=1e-15)
    np.testing.assert_array_equal(run["cosine.r_p"], run["cosine.poi"][:, 0])
    np.testing.assert_allclose(PoiCosine().trajectory(t), expected[:, 0], rtol=1e-13, atol=1e-16)
    assert PoiCosine().default_span() == pytest.approx(0.16, rel=1e-12)


def test_poi_function_outputs_and_trajectory(run: Results) -> None:
    """The function's three values on poi, its first on r_p and trajectory()."""
    expected = np.array([wobble(t) for t in run.t])
    np.testing.assert_allclose(run["function.poi"], expected, rtol=1e-14, atol=1e-16)
    np.testing.assert_array_equal(run["function.r_p"], expected[:, 0])
    t = run.t[:100].reshape(10, 10)
    np.testing.assert_array_equal(
        PoiFunction(function=wobble).trajectory(t), expected[:100, 0].reshape(10, 10)
    )


@numba.njit
def two_values(t: float) -> tuple[float, float]:
    """Not a POI: two values."""
    return t, 1.0


@pytest.mark.parametrize(
    ("make", "key"),
    [
        (lambda: Setpoint(distance=-1.0), "distance"),
        (lambda: Setpoint(j_max=0.0), "j_max"),
        (lambda: ScanSequenceSetpoint(n_moves=0), "n_moves"),
        (lambda: ScanSequenceSetpoint(dwell=-0.1), "dwell"),
        (lambda: PoiCosine(omega=0.0), "omega"),
        (lambda: PoiFunction(function=two_values), "function"),
        (lambda: PoiFunction(function=math.cos), "function"),
    ],
)
def test_invalid_parameters_name_the_parameter(make: object, key: str) -> None:
    """A bad bound, count, frequency or POI function is a BuildError keyed by the parameter."""
    with pytest.raises(BuildError) as error:
        make()  # type: ignore[operator]
    assert error.value.key == key
