"""Simulator.set_param on a setpoint or POI reaches the feedforward bound to it: the run is
the run of a diagram built with the new value; an infeasible change is refused whole."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest

from blocks import BuildError, Results
from ltvff.study import load_scenario

SHORT = ["blocks.setpoint.distance=0.01", "sim.t_end=0.15"]
SAMPLES = 1500
COMPARED = ("ff.u", "err.y", "plant.y")


def built_with(overrides: Sequence[str]) -> Results:
    return load_scenario(None, [*SHORT, *overrides]).build().run(samples=SAMPLES, progress=False)


def changed_by_set_param(changes: dict[str, float]) -> Results:
    simulator = load_scenario(None, SHORT).build().simulator()
    for name, value in changes.items():
        simulator.set_param(name, value)
    simulator.advance(SAMPLES)
    return simulator.results()


@pytest.mark.parametrize(
    ("name", "value"), [("setpoint.distance", 0.012), ("poi.r0", 0.12), ("setpoint.t0", 0.02)]
)
def test_feedforward_follows_a_changed_setpoint_or_poi(name: str, value: float) -> None:
    original = built_with([])
    direct = built_with([f"blocks.{name}={value!r}"])
    changed = changed_by_set_param({name: value})
    for signal in COMPARED:
        np.testing.assert_array_equal(changed[signal], direct[signal])
    assert not np.array_equal(direct["ff.u"], original["ff.u"])  # the change matters


def test_an_infeasible_change_is_refused_and_changes_nothing() -> None:
    simulator = load_scenario(None, SHORT).build().simulator()
    with pytest.raises(BuildError, match="infeasible") as error:
        simulator.set_param("poi.r0", 0.25)  # the POI would reach C < 0 beyond omega_1's bound
    assert error.value.key == "ff.omega_s"
    simulator.advance(SAMPLES)
    for signal in COMPARED:
        np.testing.assert_array_equal(simulator.results()[signal], built_with([])[signal])
