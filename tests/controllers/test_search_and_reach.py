"""The build-time searches against their independent references: the bounded minimiser against
scipy's minimize_scalar(method="bounded") to the bit, RK4's tabulated reach against the
bisection of |R| = 1 along each direction and against R itself, and the compiled steps at the
worst point against the arrays' definition to the bit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from controllers.search import bounded_minimum
from controllers.stiffness import (
    _bisected,
    _exact_steps,
    _exact_steps_at,
    _interpolated,
    _reach_table,
    inverse_eigenvalues,
    rk4_amplification,
    rk4_stability_radius,
    rk4_steps_needed,
)


def problems(seed: int) -> list[tuple[object, float, float, float]]:
    """Smooth, flat, multi-modal and nan-valued functions on random brackets, random tolerances."""
    rng = np.random.default_rng(seed)
    found = []
    for _ in range(200):
        a = rng.uniform(-5, 5)
        b = a + 10.0 ** rng.uniform(-8, 1)
        c, w, p = rng.uniform(a, b), rng.uniform(0.5, 50), rng.uniform(-3, 3)
        kind = rng.integers(4)
        if kind == 0:
            f = lambda x, c=c, p=p: (x - c) ** 2 + p  # noqa: E731
        elif kind == 1:
            f = lambda x, w=w: math.sin(w * x) + 0.1 * x  # noqa: E731
        elif kind == 2:
            f = lambda x, p=p: p  # noqa: E731
        else:
            f = lambda x, c=c: math.nan if x > c else -x  # noqa: E731
        found.append((f, a, b, 10.0 ** rng.uniform(-12, -4)))
    return found


@pytest.mark.parametrize("seed", range(3))
def test_the_bounded_minimum_is_scipys_to_the_bit(seed: int) -> None:
    for f, a, b, xatol in problems(seed):
        x, fx = bounded_minimum(f, a, b, xatol)
        theirs = minimize_scalar(f, bounds=(a, b), method="bounded", options={"xatol": xatol})
        assert x == float(theirs.x) or (math.isnan(x) and math.isnan(theirs.x))
        assert fx == float(theirs.fun) or (math.isnan(fx) and math.isnan(theirs.fun))


def test_the_compiled_table_lookup_is_numpys_to_the_bit() -> None:
    """The tabulated reach is looked up as np.interp and np.searchsorted do, inside the table
    and beyond it, at its angles and at nan."""
    angles, reach = _reach_table()
    inside = np.random.default_rng(0).uniform(np.pi / 2.0 - 0.1, np.pi + 0.1, 5000)
    points = [*inside, *angles[::7], np.pi, np.nextafter(np.pi, 0.0), np.pi / 2.0]
    mine = [_interpolated(x, angles, reach) for x in [*points, math.nan]]
    np.testing.assert_array_equal(mine, np.interp([*points, math.nan], angles, reach))
    for side in ("left", "right"):
        found = [_bisected(angles, x, side == "right") for x in points]
        np.testing.assert_array_equal(found, np.searchsorted(angles, points, side))


def test_the_reach_table_is_the_exact_radius_at_its_angles() -> None:
    """To the bisection's 6e-14 (the exact radius takes its direction normalised again)."""
    angles, reach = _reach_table()
    exact = rk4_stability_radius(np.exp(1j * angles))
    np.testing.assert_allclose(reach, exact, rtol=0.0, atol=1e-13)


def test_the_reach_is_where_rk4_stops_being_stable() -> None:
    """|R| <= 1 just inside the reach along each direction and > 1 just beyond it; 2 sqrt 2 on
    the imaginary axis (R(iy) has |R|^2 = 1 - y^6/72 + y^8/576)."""
    angles, reach = _reach_table()
    units = np.exp(1j * angles[1:])  # pi/2 itself touches |R| = 1 along a segment's end only
    inside = np.abs(rk4_amplification((reach[1:] * (1 - 1e-9)) * units))
    beyond = np.abs(rk4_amplification((reach[1:] * (1 + 1e-9)) * units))
    assert np.all(inside <= 1.0) and np.all(beyond > 1.0)
    assert reach[0] == pytest.approx(2.0 * math.sqrt(2.0), rel=1e-12)


def _exact_by_definition(k1: float, k2: float, Ts: float) -> tuple[complex, float]:
    """The eigenvalue that needs the most RK4 steps (the first of equals) and its steps, by
    the arrays' definition: inverse_eigenvalues, rk4_steps_needed with the exact radius."""
    with np.errstate(over="ignore", invalid="ignore"):  # the overflowing cases: inf and nan
        lam = inverse_eigenvalues(k1, k2)
        needed = rk4_steps_needed(lam, Ts)
    worst = int(np.argmax(needed))
    return complex(lam[worst]), float(needed[worst])


def test_the_compiled_exact_steps_are_the_definitions_to_the_bit() -> None:
    """The worst point's steps (stiffest_point's last step, compiled) on random gains over
    twelve decades, real and complex eigenvalues, either sign, zeros and overflow."""
    rng = np.random.default_rng(3)
    cases = [(0.0, 0.0), (-0.0, 0.0), (0.0, -1.0), (-1.0, 0.0), (1.0, 0.0), (2.0, -1.0)]
    cases += [(-2.0, -1.0), (5.0, 3.0), (-1e200, 1e200), (1e200, -1e300), (3e-300, -1e-310)]
    for scale in (1e-6, 1e-3, 1.0, 1e3, 1e6):
        k1 = rng.normal(size=400) * scale
        k2 = rng.normal(size=400) * scale**2 * 10.0 ** rng.uniform(-4, 4, size=400)
        cases += list(zip(k1.tolist(), k2.tolist(), strict=True))
    for Ts in (1e-4, 2.5e-5):
        for k1, k2 in cases:
            real, imag, steps = _exact_steps(k1, k2, Ts)
            assert (complex(real, imag), steps) == _exact_by_definition(k1, k2, Ts), (k1, k2)
    assert math.isnan(_exact_steps_at(math.nan, 1.0, 1e-4)[1])  # non-finite gains: by definition
