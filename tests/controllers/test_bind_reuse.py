"""Binding a feedforward block again (a sweep's System.with_values) reuses what depends only on
the blocks driving it and on its beam: the setpoint's phase table, the check grid with
C(r_p(t)) along the POI and the least C found on it. Keyed wrongly, that reuse would give a
changed POI, beam or setpoint what the old one had: each test changes one after sweep values
and compares with a build of the changed spec from empty caches. The scan of the stiffness
that looks up the radius only where it may matter is held to the scan of every sample."""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pytest

import controllers.drivers as drivers
from blocks import BuildError, System
from controllers.feedforward import compliance_coefficients
from controllers.feedforward_blocks import SnapLTIFeedforward
from controllers.ltv_blocks import ResonantFeedforward
from controllers.stiffness import (
    _reach_table,
    _worst_sample,
    inverse_eigenvalues,
    rk4_steps_needed,
    tabulated_stability_radius,
)
from ltvff.scenario import load_scenario

SHORT = ["blocks.setpoint.distance=0.01", "sim.t_end=0.15"]
SWEEP = ({"ff.omega_s": 1500.0, "ff.zeta_s": 0.1}, {"ff.omega_s": 2500.0, "ff.zeta_s": 0.3})
MASS_SWEEP = ({"ff.mass": 0.4}, {"ff.mass": 0.5})  # of the laws without omega_s
TS = 1e-4


@pytest.fixture
def empty_caches(monkeypatch: pytest.MonkeyPatch) -> Callable[[], None]:
    """Empties the kept phase tables and check grids (for the rest of the test) when called."""

    def empty() -> None:
        monkeypatch.setattr(drivers, "_CHECK_GRIDS", drivers._Recent())
        monkeypatch.setattr(drivers, "_PHASE_TABLES", drivers._Recent())

    return empty


def ff_arrays(system: System) -> dict[str, np.ndarray]:
    """The kernel arrays of the feedforward block, by name."""
    layout = next(b for b in system.layout.block_layouts if b.path == "ff")
    return {
        name: system.layout.kernel_arrays[slot]
        for name, slot in zip(layout.param_names, layout.param_slots, strict=True)
    }


def bound_ff(make: Callable[[], System]) -> tuple[Any, ...]:
    """What binding the feedforward gave: its substeps, stiffness and kernel arrays, or the
    BuildError that refused it (the block's key and the message)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the stiff cases warn of their substeps
            system = make()
    except BuildError as error:  # keyed by the block (with_values) or its spec table
        return str(error.key).removeprefix("blocks."), error.message
    ff = system.blocks["ff"]
    stiffness = ff.stiffness(ff.drivers()) if hasattr(ff, "stiffness") else None
    return getattr(ff, "chosen_substeps", None), stiffness, ff_arrays(system)


def assert_same_binding(reused: tuple[Any, ...], fresh: tuple[Any, ...]) -> None:
    assert reused[:2] == fresh[:2]
    if isinstance(fresh[-1], dict):
        assert reused[-1].keys() == fresh[-1].keys()
        for name, array in fresh[-1].items():
            np.testing.assert_array_equal(reused[-1][name], array, err_msg=name)


def after_a_sweep(base: Sequence[str], change: dict[str, Any]) -> tuple[Any, ...]:
    """The binding `change` gets from System.with_values after a sweep's values."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        system = load_scenario(None, [*SHORT, *base]).build()
        resonant = isinstance(system.blocks["ff"], ResonantFeedforward)
        for values in SWEEP if resonant else MASS_SWEEP:
            system.with_values(values)
    return bound_ff(lambda: system.with_values(change))


# the stiff design of tests/controllers/test_ltv_stiffness.py
STIFF = ["blocks.poi.r0=0.2", "blocks.ff.omega_s=9100.0"]


def stiff_from(t: float) -> Callable[[tuple[Any, ...]], bool]:
    """Whether a binding is the stiff one: 30 substeps, D nearest 0 from t on."""
    return lambda bound: bound[0] == 30 and bound[1].time > t


@pytest.mark.parametrize(
    ("base", "change", "is_the_case"),
    [
        ([], {"poi.r0": 0.12}, None),  # the POI: another check grid
        ([], {"poi.r0": 0.2, "ff.omega_s": 9100.0}, stiff_from(0.07)),  # not 4 substeps
        ([], {"poi.r0": 0.25}, lambda bound: "infeasible" in bound[1]),  # the old C would pass
        ([], {"ff.E": 2.14e10}, None),  # the beam: another model along the same POI
        ([], {"setpoint.t0": 0.02, "ff.omega_s": 3000.0}, None),  # another phase table
        # the grid: longer by the advance, it reaches the POI's peak at t = 0.08 s
        (["sim.t_end=0.078", *STIFF], {"ff.advance": 0.004}, stiff_from(0.0785)),
        (["blocks.ff.type=ff_compliance_ltv"], {"poi.r0": 0.2}, lambda b: "singular" in b[1]),
        (["blocks.ff.type=ff_compliance_ltv"], {"ff.E": 3e10}, None),
        (["blocks.ff.type=ff_snap_lti"], {"poi.r0": 0.2}, None),  # C0, the mean along the POI
    ],
)
def test_a_changed_driver_or_beam_binds_as_a_fresh_build(
    empty_caches: Callable[[], None],
    base: list[str],
    change: dict[str, Any],
    is_the_case: Callable[[tuple[Any, ...]], bool] | None,
) -> None:
    empty_caches()
    overrides = [*SHORT, *base, *(f"blocks.{name}={value!r}" for name, value in change.items())]
    fresh = bound_ff(lambda: load_scenario(None, overrides).build())
    assert is_the_case is None or is_the_case(fresh)
    empty_caches()
    assert_same_binding(after_a_sweep(base, change), fresh)


def test_what_is_kept_is_read_only_and_kernel_arrays_are_the_runs_own() -> None:
    system = load_scenario(None, SHORT).build()
    derived = system.with_values(SWEEP[0])
    ff = derived.blocks["ff"]
    grid = ff.check_grid(ff.drivers())
    assert grid is system.blocks["ff"].check_grid(system.blocks["ff"].drivers())
    for array in (grid.times, *grid.rates, *ff.drivers().phase_table):
        assert not array.flags.writeable
    for name in ("compliance", "times", "states", "snaps"):
        mine, theirs = ff_arrays(derived)[name], ff_arrays(system)[name]
        assert mine.flags.writeable and not np.shares_memory(mine, theirs)
    model = ff.compliance()
    assert not np.shares_memory(compliance_coefficients(model), model.power_coefficients)


def full_scan(k1: np.ndarray, k2: np.ndarray) -> tuple[int, float]:
    """(i, -steps) of the worst sample by the definition: every sample's steps with the
    tabulated radius, the first of equals (np.argmin; a nan first)."""
    minus_steps = -rk4_steps_needed(
        inverse_eigenvalues(k1, k2), TS, tabulated_stability_radius
    ).max(axis=0)
    i = int(np.argmin(minus_steps))
    return i, float(minus_steps[i])


def gains_of(eigenvalues: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """k1, k2 of A = [[0, 1], [k2, k1]] whose eigenvalues are each lambda and its conjugate (a
    real lambda twice): trace k1 = 2 Re lambda, determinant -k2 = |lambda|^2."""
    lam = np.asarray(eigenvalues, dtype=complex)
    return 2.0 * lam.real, -(np.abs(lam) ** 2)


def near_ties(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Samples in the direction of the largest reach, and of the least, the imaginary axis and
    the negative real axis with sizes that need up to 3e-7 more steps, amid samples that need
    fewer: the largest |lambda| is not the worst; the radius tells them apart."""
    angles, reach = _reach_table()
    chosen = [int(np.argmax(reach)), int(np.argmin(reach)), 0, angles.size - 1]
    sizes = 1e4 * reach[chosen] * (1.0 + np.array([0, *rng.permutation(3) + 1]) * 1e-7)
    lam = sizes * np.exp(1j * angles[chosen])
    lam[-1] = -sizes[-1]  # a real eigenvalue
    filler = 0.9e4 * np.exp(1j * rng.uniform(np.pi / 2, np.pi, 200))
    return gains_of(np.concatenate([filler[:100], rng.permutation(lam), filler[100:]]))


def the_axes(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Directions near the imaginary axis, and one real eigenvalue that needs 1e-7 more steps
    than the largest of them with a smaller size (the reach is least on the real axis)."""
    angles, reach = _reach_table()
    near = rng.integers(0, 20, 300)
    lam = 1e4 * reach[near] * (1.0 - rng.uniform(0, 1e-3, 300)) * np.exp(1j * angles[near])
    k1, k2 = gains_of(lam)
    real, half = rng.integers(300), -1e4 * reach[-1] * (1.0 + 1e-7)
    k1[real], k2[real] = 2.0 * half, -(half * half)  # lambda = half twice, exactly
    return k1, k2


def random_gains(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Real and complex eigenvalues, growing ones among them, over decades of size."""
    scale = 10.0 ** rng.uniform(0, 5, 3000)
    return rng.uniform(-2, 2, 3000) * scale, rng.uniform(-1, 1, 3000) * scale**2


def exact_ties(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The worst sample's gains twice more: the scan takes the first of equals."""
    k1, k2 = random_gains(rng)
    worst = full_scan(k1, k2)[0]
    return np.insert(k1, [10, 2000], k1[worst]), np.insert(k2, [10, 2000], k2[worst])


def not_finite(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """An infinite and a nan gain: the scan's worst is the first nan it meets."""
    k1, k2 = random_gains(rng)
    k1[1700], k2[2200] = np.inf, np.nan
    return k1, k2


def at_rest(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """No eigenvalue at all: no sample needs a step."""
    return np.zeros(50), np.zeros(50)


def growing(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Positive real parts only: the steps come from the imaginary parts alone."""
    k1, k2 = random_gains(rng)
    return np.abs(k1), -np.abs(k2)


@pytest.mark.parametrize(
    "make", [near_ties, the_axes, random_gains, exact_ties, not_finite, at_rest, growing]
)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_scan_finds_the_worst_sample_of_a_scan_of_every_sample(
    make: Callable[[np.random.Generator], tuple[np.ndarray, np.ndarray]], seed: int
) -> None:
    with np.errstate(all="ignore"):
        k1, k2 = make(np.random.default_rng(seed))
        i, value = full_scan(k1, k2)
        j, found = _worst_sample(k1, k2, TS)
    assert j == i
    np.testing.assert_array_equal(found, value)


@pytest.mark.parametrize("make", [near_ties, the_axes])
def test_near_ties_are_decided_by_the_radius(
    make: Callable[[np.random.Generator], tuple[np.ndarray, np.ndarray]],
) -> None:
    """The cases are what they say: the worst sample is not the one of the largest |lambda|."""
    k1, k2 = make(np.random.default_rng(0))
    size = np.abs(inverse_eigenvalues(k1, k2)).max(axis=0)
    assert full_scan(k1, k2)[0] != int(np.argmax(size))


def test_new_values_of_a_block_are_checked_as_its_constructor_checks_them() -> None:
    block = ResonantFeedforward(omega_s=2000.0)
    changed = block.with_values(zeta_s=0.3, rate=2)
    assert changed.rate == 2
    expected = ResonantFeedforward(rate=2, **{**block.parameters, "zeta_s": 0.3}).parameters
    assert changed.parameters.keys() == expected.keys()
    for name, value in expected.items():
        np.testing.assert_array_equal(changed.parameters[name], value, err_msg=name)
    for changes, key in (({"omega_s": -1.0}, "omega_s"), ({"nothing": 1.0}, "nothing")):
        with pytest.raises(BuildError) as caught:
            block.with_values(**changes)
        assert caught.value.key == key
    with pytest.raises(BuildError, match="must lie on the beam"):  # its cross-parameter check
        SnapLTIFeedforward().with_values(r_nominal=5.0)
