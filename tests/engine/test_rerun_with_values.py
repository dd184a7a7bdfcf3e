"""System.with_values: a system with new parameter values that equals a rebuild of the changed
spec (results, initial state, blocks, warnings, spec metadata) while sharing the compiled loop,
binding again only the blocks that the change reaches."""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import pytest

import controllers.pid_blocks
from blocks import BuildError, Spec, System
from ltvff.scenario import load_scenario

from .helpers import assert_same_results

SHORT = ["blocks.setpoint.distance=0.01", "sim.t_end=0.15"]
CHANGES = {
    "ff.omega_s": 2500.0,
    "ff.zeta_s": 0.3,
    "setpoint.v_max": 0.1,  # moves the scanning interval too
}


def paper(*assignments: str, delay: bool = False) -> Spec:
    """The paper scenario, short; with `delay`, a delay block (initial 1e-7) in the feedback."""
    spec = load_scenario(None, [*SHORT, *assignments])
    if delay:
        spec.data["blocks"]["delay"] = {"type": "delay", "initial": 1e-7}
        spec.data["connect"] = [w for w in spec.data["connect"] if w != "err.y -> fb.e"]
        spec.data["connect"] += ["err.y -> delay.u", "delay.y -> fb.e"]
        spec.data["sim"]["t_end"] = 0.03  # a Python-mode run: short
    return spec


def assignments(values: Mapping[str, Any]) -> list[str]:
    return [f"blocks.{name}={value!r}" for name, value in values.items()]


def rebuilt(spec: Spec, values: Mapping[str, Any]) -> Spec:
    """The spec with `values` set as the command line sets them."""
    return spec.with_overrides(assignments(values))


def warned(make: Callable[[], System]) -> tuple[System, list[str]]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        system = make()
    return system, [str(w.message) for w in caught]


@pytest.fixture(scope="module")
def root() -> System:
    return paper().build()


def assert_same_system(derived: System, full: System) -> None:
    """The same numbers everywhere a run reads them, and the same results."""
    np.testing.assert_array_equal(derived.layout.x0, full.layout.x0)
    assert len(derived.layout.kernel_arrays) == len(full.layout.kernel_arrays)
    for a, b in zip(derived.layout.kernel_arrays, full.layout.kernel_arrays, strict=True):
        np.testing.assert_array_equal(a, b)
    assert {p: b.spec_values() for p, b in derived.blocks.items()} == {
        p: b.spec_values() for p, b in full.blocks.items()
    }
    assert_same_results(derived.run(progress=False), full.run(progress=False))


def test_new_values_give_what_a_rebuild_gives(root: System) -> None:
    changed = rebuilt(paper(), CHANGES)
    derived, said = warned(lambda: root.with_values(CHANGES, changed.data))
    full, rebuild_said = warned(changed.build)
    assert said == rebuild_said
    assert_same_system(derived, full)
    assert derived.loop is root.loop and derived.digest == full.digest
    assert derived.metadata()["spec"] == full.metadata()["spec"] == changed.data
    assert derived.metadata()["timing"]["compile_s"] == 0.0
    assert derived.blocks["setpoint"].parameters["v_max"] == 0.1  # what the study reads


def test_the_system_it_came_from_is_unchanged(root: System) -> None:
    before = root.run(progress=False)
    root.with_values({"ff.omega_s": 1500.0, "setpoint.v_max": 0.05})
    assert_same_results(root.run(progress=False), before)
    assert root.blocks["setpoint"].parameters["v_max"] == 0.125


def test_a_new_initial_state_is_derived_again() -> None:
    spec = paper(delay=True)
    values = {"delay.initial": -3e-7, **CHANGES}
    root = spec.build(mode="python")
    derived = root.with_values(values)
    full = rebuilt(spec, values).build(mode="python")
    assert derived.layout.x0[derived.states["delay"]][0] == -3e-7
    assert_same_system(derived, full)


def test_only_the_blocks_the_change_reaches_are_bound_again(monkeypatch, root: System) -> None:
    checks: list[object] = []
    unstable = controllers.pid_blocks.unstable_positions

    def counted(*args: object, **kwargs: object) -> list[float]:
        checks.append(args)
        return unstable(*args, **kwargs)

    monkeypatch.setattr(controllers.pid_blocks, "unstable_positions", counted)
    root.with_values({"ff.omega_s": 2100.0, "ff.zeta_s": 0.2})
    assert checks == []  # the PID's loop check: not run for a change of the feedforward
    assert root._bound_again({"ff": root.layout.flat.blocks["ff"]}) == ("ff",)
    root.with_values({"fb.crossover_hz": 90.0})  # and once at the old values, for its warnings
    first = len(checks)
    root.with_values({"fb.crossover_hz": 95.0})
    assert first >= 1 and len(checks) == first + 1


def test_warnings_are_those_of_a_rebuild() -> None:
    unstable = {"fb.crossover_hz": 400.0}
    loud, _ = warned(paper(*assignments(unstable)).build)
    for values in ({"ff.omega_s": 2000.0}, {"fb.crossover_hz": 100.0}):
        changed = rebuilt(paper(*assignments(unstable)), values)
        _, said = warned(lambda v=values, c=changed: loud.with_values(v, c.data))
        _, rebuild_said = warned(changed.build)
        assert said == rebuild_said
    assert any("unstable" in text for text in said_for(loud, {"ff.omega_s": 2000.0}))
    quiet = paper().build()
    assert any("unstable" in text for text in said_for(quiet, unstable))


def said_for(system: System, values: Mapping[str, Any]) -> list[str]:
    return warned(lambda: system.with_values(values))[1]


@pytest.mark.parametrize(
    ("values", "key", "match"),
    [
        ({"plant.n_modes": 3}, "plant.n_modes", "structural"),
        ({"ff.rate": 2}, "ff.rate", "structural"),
        ({"nothing.gain": 1.0}, "nothing.gain", "no block"),
        ({"position.gain": [[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]]}, "position.gain", "structure"),
        ({"ff.omega_s": -1.0}, "ff.omega_s", "omega_s|positive|>"),
    ],
)
def test_what_needs_a_rebuild_or_is_refused_says_so(
    root: System, values: dict[str, Any], key: str, match: str
) -> None:
    with pytest.raises(BuildError, match=match) as caught:
        root.with_values(values)
    assert caught.value.key == key


def test_a_simulator_of_the_new_system_takes_set_param(root: System) -> None:
    derived = root.with_values({"ff.omega_s": 2400.0})
    sim = derived.simulator()
    sim.advance(500)
    sim.set_param("ff.zeta_s", 0.4)
    sim.advance(500)
    assert sim.results().samples == 1000
