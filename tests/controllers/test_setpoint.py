"""The snap-limited setpoint (docs/model.md sections 6.1 and 8): bounds, exactness, optimality."""

from __future__ import annotations

import itertools
import math
from functools import reduce
from typing import NamedTuple

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.integrate import quad
from scipy.optimize import brentq

from controllers.setpoint import (
    ScanSequence,
    SnapProfile,
    plan_scan_sequence,
    plan_snap_profile,
)

DEFAULT = {"distance": 0.03, "v_max": 0.125, "a_max": 5.0, "j_max": 500.0, "s_max": 1e5}
TS = 1e-4
BOUND_RTOL = 1e-9
EXAMPLES = settings(max_examples=200, deadline=None)
# Fewer for the tests that call evaluate() once per quadrature node (tens of microseconds each).
QUADRATURE_EXAMPLES = settings(max_examples=100, deadline=None)


class Bounds(NamedTuple):
    """A move's distance and its velocity, acceleration, jerk and snap bounds."""

    distance: float
    v_max: float
    a_max: float
    j_max: float
    s_max: float


def _log_uniform(low: float, high: float) -> st.SearchStrategy[float]:
    """10**x for x uniform in [low, high]: spans many regimes (short moves and long ones)."""
    return st.floats(low, high).map(lambda x: 10.0**x)


BOUNDS = st.builds(
    Bounds,
    _log_uniform(-6.0, 0.0),
    _log_uniform(-3.0, 1.0),
    _log_uniform(-1.0, 2.0),
    _log_uniform(0.0, 4.0),
    _log_uniform(2.0, 6.0),
)
T0 = st.floats(-1.0, 1.0)


def _limits(bounds: Bounds) -> np.ndarray:
    """The bounds on |p - h/2| (h/2), |v|, |a|, |j| and |snap|, the rows of evaluate()."""
    return np.array([bounds.distance / 2, bounds.v_max, bounds.a_max, bounds.j_max, bounds.s_max])


def _peaks(profile: SnapProfile) -> np.ndarray:
    """The profile's own scale of each row of evaluate(), for tolerances."""
    return np.array([profile.distance, profile.v, profile.a, profile.j, profile.s])


def _boundaries(plan: SnapProfile | ScanSequence) -> np.ndarray:
    """The distinct phase boundaries (absolute times)."""
    return np.unique(plan.phase_table[0])


def _dense_times(profile: SnapProfile, n: int = 4001) -> np.ndarray:
    """A dense grid over the move and a margin either side, plus the phase boundaries."""
    margin = 0.05 * profile.duration
    grid = np.linspace(profile.t0 - margin, profile.end_time + margin, n)
    return np.concatenate([grid, _boundaries(profile)])


def _assert_within_bounds(profile: SnapProfile, bounds: Bounds) -> None:
    """Peaks and densely sampled |p - h/2|, |v|, |a|, |j|, |snap| within the bounds."""
    limits = _limits(bounds) * (1.0 + BOUND_RTOL)
    assert np.all(_peaks(profile)[1:] <= limits[1:])
    rows = profile.evaluate(_dense_times(profile))
    rows[0] -= bounds.distance / 2
    assert np.all(np.abs(rows).max(axis=1) <= limits)


def _assert_ends_at_distance(profile: SnapProfile) -> None:
    """At rest at 0 before t0 and at h from the end on; the last phase ends at h to 1e-13."""
    end = profile.end_time
    t = np.array([profile.t0 - 1.0, np.nextafter(end, -np.inf), end, end + 1.0])
    rows = profile.evaluate(t)
    h = profile.distance
    np.testing.assert_allclose(rows[0], [0.0, h, h, h], rtol=1e-13, atol=0.0)
    np.testing.assert_array_equal(rows[1:, [0, 2, 3]], 0.0)


def _integral(plan: SnapProfile, row: int, start: float, stop: float, scale: float) -> float:
    """Integral of one row of evaluate() by adaptive quadrature, split at the phase boundaries.

    scale is that of the result: asking for relative accuracy near zero only wastes time.
    """
    edges = _boundaries(plan)
    inside = edges[(edges > start) & (edges < stop)]
    value, _ = quad(
        lambda x: plan.evaluate(x)[row],
        start,
        stop,
        points=inside,
        limit=4 * (inside.size + 1),
        epsabs=1e-12 * scale,
        epsrel=1e-12,
    )
    return value


def _assert_continuous(plan: SnapProfile | ScanSequence, peaks: np.ndarray) -> None:
    """p, v, a and j agree at b - 1e-12, b and b + 1e-12 for every phase boundary b."""
    step = 1e-12
    edges = _boundaries(plan)
    rows = [plan.evaluate(edges + offset)[:4] for offset in (-step, 0.0, step)]
    # An exact jump is zero; the state changes by at most 2 step times the next derivative.
    tolerance = BOUND_RTOL * peaks[:4, None] + 2.5 * step * peaks[1:, None]
    for left, right in itertools.pairwise(rows):
        assert np.all(np.abs(left - right) <= tolerance)


@pytest.mark.parametrize("Ts", [None, TS])
def test_default_scenario_segment_times(Ts: float | None) -> None:
    """docs/model.md section 8: snap 5 ms, jerk 5 ms, acceleration 10 ms, scan 0.2 s, end 0.29 s."""
    profile = plan_snap_profile(**DEFAULT, t0=0.01, Ts=Ts)
    durations = (profile.t_s, profile.t_j, profile.t_a, profile.t_v)
    np.testing.assert_allclose(durations, (5e-3, 5e-3, 10e-3, 0.2), rtol=1e-12)
    assert profile.end_time == pytest.approx(0.29, rel=1e-12)
    np.testing.assert_allclose(profile.scan_interval, (0.05, 0.25), rtol=1e-12)
    np.testing.assert_allclose(_peaks(profile)[1:], [0.125, 5.0, 500.0, 1e5], rtol=1e-12)
    _assert_ends_at_distance(profile)


@EXAMPLES
@given(BOUNDS, T0)
def test_bounds_respected(bounds: Bounds, t0: float) -> None:
    """Every row of evaluate() stays within its bound, sampled densely and at the boundaries."""
    _assert_within_bounds(plan_snap_profile(*bounds, t0=t0), bounds)


@QUADRATURE_EXAMPLES
@given(BOUNDS, T0)
def test_distance_exact(bounds: Bounds, t0: float) -> None:
    """The move covers exactly h: position at the end and the integral of velocity."""
    profile = plan_snap_profile(*bounds, t0=t0)
    _assert_ends_at_distance(profile)
    integral = _integral(profile, 1, t0, profile.end_time, profile.distance)
    assert integral == pytest.approx(profile.distance, rel=1e-12)


@QUADRATURE_EXAMPLES
@given(BOUNDS, T0, st.floats(0.0, 1.0), st.integers(0, 3))
def test_each_row_integrates_the_next(bounds: Bounds, t0: float, fraction: float, row: int) -> None:
    """From rest at t0, p, v, a or j at t0 + tau is the integral of the next row up to tau."""
    profile = plan_snap_profile(*bounds, t0=t0)
    tau = t0 + fraction * profile.duration
    value = profile.evaluate(tau)[row]
    scale = _peaks(profile)[row]
    assert abs(_integral(profile, row + 1, t0, tau, scale) - value) <= 1e-9 * scale


@EXAMPLES
@given(BOUNDS, T0)
def test_continuity_at_phase_boundaries(bounds: Bounds, t0: float) -> None:
    """Position, velocity, acceleration and jerk are continuous at every phase boundary."""
    profile = plan_snap_profile(*bounds, t0=t0)
    _assert_continuous(profile, _peaks(profile))


@EXAMPLES
@given(BOUNDS, T0)
def test_snap_takes_only_three_values(bounds: Bounds, t0: float) -> None:
    """Snap is -s, 0 or +s, and s is the snap bound (always reached by the continuous plan)."""
    profile = plan_snap_profile(*bounds, t0=t0)
    snap = profile.evaluate(_dense_times(profile))[4]
    assert np.all(np.isin(snap, [-profile.s, 0.0, profile.s]))
    assert profile.s == pytest.approx(bounds.s_max, rel=1e-12)


@EXAMPLES
@given(BOUNDS, T0, st.floats(0.0, 0.5))
def test_symmetric(bounds: Bounds, t0: float, fraction: float) -> None:
    """v(mid + tau) = v(mid - tau) and p(mid + tau) + p(mid - tau) = h about the midpoint."""
    profile = plan_snap_profile(*bounds, t0=t0)
    mid = t0 + profile.duration / 2
    tau = fraction * profile.duration
    after, before = profile.evaluate(np.array([mid + tau, mid - tau])).T
    assert after[1] == pytest.approx(before[1], abs=1e-9 * profile.v)
    assert after[0] + before[0] == pytest.approx(profile.distance, rel=1e-9)


@EXAMPLES
@given(BOUNDS)
def test_every_phase_that_lasts_saturates_its_bound(bounds: Bounds) -> None:
    """Time-optimality: constant jerk only at j_max, acceleration at a_max, velocity at v_max."""
    profile = plan_snap_profile(*bounds)
    for duration, peak, bound in (
        (profile.t_j, profile.j, bounds.j_max),
        (profile.t_a, profile.a, bounds.a_max),
        (profile.t_v, profile.v, bounds.v_max),
    ):
        assert duration == 0.0 or peak == pytest.approx(bound, rel=1e-12)


def _grid_fastest(bounds: Bounds, horizon: float, n: int = 40) -> float:
    """Brute force: the fastest profile over a grid of (t_s, t_j, t_a), each with its snap s'.

    A profile that beats `horizon` has 8 t_s + 4 t_j + 2 t_a < horizon. For given durations
    every peak is proportional to the snap, so s' <= s_max is the largest within all bounds,
    and t_v completes the distance at the peak velocity V: T = 4 t_s + 2 t_j + t_a + h / V.
    """
    h, v, a, j, s = bounds
    t_s = np.linspace(0.0, horizon / 8, n + 1)[1:, None, None]
    t_j = np.linspace(0.0, horizon / 4, n + 1)[None, :, None]
    t_a = np.linspace(0.0, horizon / 2, n + 1)[None, None, :]
    unit_a = t_s * (t_s + t_j)
    unit_v = unit_a * (2 * t_s + t_j + t_a)
    accelerating = 4 * t_s + 2 * t_j + t_a
    limited = (j / t_s, a / unit_a, v / unit_v, h / (unit_v * accelerating))
    snap = reduce(np.minimum, limited, s)
    return float((accelerating + h / (snap * unit_v)).min())


@EXAMPLES
@given(BOUNDS)
def test_no_faster_profile_on_a_grid(bounds: Bounds) -> None:
    """No gridded profile (snap <= s_max) beats the plan; the grid gets within 5% of it."""
    duration = plan_snap_profile(*bounds).duration
    fastest = _grid_fastest(bounds, duration)
    assert duration <= fastest * (1.0 + 1e-12)
    assert fastest <= 1.05 * duration


def _cubic_jerk_time(t_s: float, c: float) -> float:
    """The t_j with (t_s + t_j)(2 t_s + t_j)^2 = c, by bracketing."""
    return brentq(lambda x: (t_s + x) * (2 * t_s + x) ** 2 - c, 0.0, c ** (1 / 3), xtol=1e-16)


def _quadratic_time(p: float, q: float, r: float) -> float:
    """The positive x with (x + p)(x + q) = r, textbook form."""
    return -(p + q) / 2 + math.sqrt(((p - q) / 2) ** 2 + r)


def _shrunk(**changes: float) -> Bounds:
    """The default scenario with some bounds or the distance changed."""
    return Bounds(**{**DEFAULT, **changes})


# Default bounds: t_s = j/s = 5 ms reaches j_max, t_j = a/j - t_s = 5 ms reaches a_max.
_S, _J, _A, _T_S, _T_J = 1e5, 500.0, 5.0, 5e-3, 5e-3
# Each way a move stops below some bounds: (bounds, expected (t_s, t_j, t_a), whether it
# cruises at v_max, then t_v = h / v_max - (4 t_s + 2 t_j + t_a), or has t_v = 0).
SHORT_MOVES = {
    "distance at snap level": (
        _shrunk(distance=1e-9),
        ((1e-9 / (8 * _S)) ** 0.25, 0.0, 0.0),
        False,
    ),
    "distance at jerk level": (
        _shrunk(distance=1e-3),
        (_T_S, _cubic_jerk_time(_T_S, 1e-3 / (2 * _J)), 0.0),
        False,
    ),
    "distance at acceleration level": (
        _shrunk(distance=4e-3),
        (_T_S, _T_J, _quadratic_time(2 * _T_S + _T_J, 2 * (2 * _T_S + _T_J), 4e-3 / _A)),
        False,
    ),
    "velocity at snap level": (
        _shrunk(v_max=1e-4),
        ((1e-4 / (2 * _S)) ** (1 / 3), 0.0, 0.0),
        True,
    ),
    "velocity at jerk level": (
        _shrunk(v_max=0.05),
        (_T_S, _quadratic_time(_T_S, 2 * _T_S, 0.05 / _J), 0.0),
        True,
    ),
    "acceleration at snap level": (
        _shrunk(a_max=1.0),
        (math.sqrt(1.0 / _S), 0.0, 0.125 / 1.0 - 2 * math.sqrt(1.0 / _S)),
        True,
    ),
}


@pytest.mark.parametrize("name", SHORT_MOVES)
def test_short_move_cases(name: str) -> None:
    """Each case of the paper's sequence of checks against its closed form, and the grid."""
    bounds, (t_s, t_j, t_a), cruising = SHORT_MOVES[name]
    profile = plan_snap_profile(*bounds)
    t_v = bounds.distance / bounds.v_max - (4 * t_s + 2 * t_j + t_a) if cruising else 0.0
    planned = (profile.t_s, profile.t_j, profile.t_a, profile.t_v)
    np.testing.assert_allclose(planned, (t_s, t_j, t_a, t_v), rtol=1e-12, atol=1e-15)
    _assert_within_bounds(profile, bounds)
    assert profile.duration <= _grid_fastest(bounds, profile.duration) * (1.0 + 1e-12)


def _sample_time(bounds: Bounds, exponent: float) -> float:
    """A sample time of 10**exponent times the continuous move's duration."""
    return plan_snap_profile(*bounds).duration * 10.0**exponent


@EXAMPLES
@given(BOUNDS, T0, st.floats(-4.0, 0.5))
@example(Bounds(1.0, 0.001, 1.0, 1.0, 1e6), 0.0, 0.0)  # t_s 1e-9 samples: rounded to none once
def test_rounded_to_samples(bounds: Bounds, t0: float, exponent: float) -> None:
    """Whole samples per phase, exact distance, bounds kept, and at most 15 samples slower."""
    Ts = _sample_time(bounds, exponent)
    profile = plan_snap_profile(*bounds, t0=t0, Ts=Ts)
    samples = profile.phase_durations / Ts
    np.testing.assert_allclose(samples, np.round(samples), rtol=0.0, atol=1e-9)
    _assert_ends_at_distance(profile)
    _assert_within_bounds(profile, bounds)
    _assert_continuous(profile, _peaks(profile))
    fastest = plan_snap_profile(*bounds).duration
    assert fastest * (1.0 - 1e-12) <= profile.duration <= fastest + 15 * Ts


def test_evaluate_shapes_and_read_only_table() -> None:
    """evaluate() keeps the shape of t behind the 5 rows; the cached phase table is frozen."""
    profile = plan_snap_profile(**DEFAULT)
    assert profile.evaluate(0.1).shape == (5,)
    assert profile.evaluate(np.zeros((2, 3))).shape == (5, 2, 3)
    with pytest.raises(ValueError, match="read-only"):
        profile.phase_table[1][0, 0] = 1.0


ARGUMENTS = ["distance", "v_max", "a_max", "j_max", "s_max", "Ts"]


@pytest.mark.parametrize("name", ARGUMENTS)
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf])
def test_bad_inputs_name_the_argument(name: str, value: float) -> None:
    """Non-positive or non-finite distance, bounds or Ts raise ValueError naming the argument."""
    with pytest.raises(ValueError, match=name):
        plan_snap_profile(**{**DEFAULT, "Ts": TS, name: value})


@pytest.mark.parametrize(
    ("changes", "name"),
    [
        ({"t0": math.nan}, "t0"),
        ({"n_moves": 0}, "n_moves"),
        ({"n_moves": 1.5}, "n_moves"),
        ({"n_moves": True}, "n_moves"),
        ({"dwell": -1e-3}, "dwell"),
        ({"dwell": math.inf}, "dwell"),
        ({"v_max": -1.0}, "v_max"),
    ],
)
def test_bad_sequence_inputs_name_the_argument(changes: dict[str, float], name: str) -> None:
    """plan_scan_sequence checks its own arguments and passes the profile's on."""
    with pytest.raises(ValueError, match=name):
        plan_scan_sequence(**{**DEFAULT, "n_moves": 3, "dwell": 0.02, **changes})


@pytest.mark.parametrize(("dwell", "Ts"), [(0.02, None), (0.0, None), (0.02, TS)])
def test_scan_sequence_alternates(dwell: float, Ts: float | None) -> None:
    """Moves of +h, -h, +h: each the single profile (mirrored), at rest in the dwells."""
    sequence = plan_scan_sequence(**DEFAULT, n_moves=3, dwell=dwell, t0=0.01, Ts=Ts)
    move = plan_snap_profile(**DEFAULT, t0=0.01, Ts=Ts)
    h = move.distance
    for k, (profile, sign) in enumerate(zip(sequence.profiles, (1, -1, 1), strict=True)):
        assert profile.t0 == pytest.approx(0.01 + k * (move.duration + dwell), rel=1e-12)
        t = np.linspace(profile.t0, profile.end_time + dwell, 2001, endpoint=False)
        expected = sign * profile.evaluate(t)
        expected[0] += 0.0 if sign > 0 else h
        np.testing.assert_allclose(sequence.evaluate(t), expected, rtol=0, atol=1e-12)
        assert sequence.scan_intervals[k] == profile.scan_interval
    ends = sequence.evaluate(np.array([p.end_time for p in sequence.profiles]))
    np.testing.assert_allclose(ends[0], [h, 0.0, h], rtol=0, atol=1e-15)
    assert sequence.end_time == sequence.profiles[-1].end_time
    _assert_continuous(sequence, _peaks(move))
