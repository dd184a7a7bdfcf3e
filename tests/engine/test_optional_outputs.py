"""An optional output (Block.optional_outputs) is computed only when a block reads it or the run
logs it: unread, its kernel gets an empty array, and the NaN/Inf check leaves its slot alone."""

from __future__ import annotations

import numpy as np
import pytest

from blocks import Block, BuildError, Diagram, SimulationError, System, kernel
from blocks.codegen import skipped_outputs

MODES = ("compiled", "python")
SAMPLES = 20


class Probe(Block):
    """y = t, and the optional `blown`: NaN at every element it is given, counted in x."""

    type_name = ""
    outputs = {"y": 1, "blown": 3}
    optional_outputs = ("blown",)
    state_size = 1

    @kernel
    def output(t, p, x, u, y):
        y.y[0] = t
        for i in range(y.blown.shape[0]):
            y.blown[i] = np.nan
            x[0] += 1.0


def diagram(read: bool) -> Diagram:
    """The probe, and a gain reading `blown` when `read`."""
    d = Diagram("optional")
    d.add("probe", Probe())
    if read:
        d.add("reader", "gain", gain=[[1.0, 1.0, 1.0]])
        d.connect("probe.blown", "reader.u")
    return d


def build(mode: str, read: bool, log: list[str]) -> System:
    return diagram(read).build(0.5, mode=mode, log=log)


def skipped(system: System) -> frozenset[str]:
    """The outputs the system's loop skips."""
    logged = [(system.signals[name].start, system.signals[name].stop) for name in system.logged]
    return skipped_outputs(system.layout.block_layouts, logged)


@pytest.mark.parametrize("mode", MODES)
def test_an_unread_optional_output_is_not_computed(mode: str) -> None:
    """Not read, not logged: its kernel loop runs over nothing, the run is finite."""
    system = build(mode, read=False, log=["probe.y"])
    assert skipped(system) == {"probe.blown"}
    sim = system.simulator()
    sim.advance(SAMPLES)
    np.testing.assert_array_equal(sim.results()["probe.y"], 0.5 * np.arange(SAMPLES))
    assert sim.state("probe")[0] == 0.0  # the kernel never saw an element of it


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize(("read", "log"), [(False, ["probe"]), (True, ["probe.y"])])
def test_a_logged_or_read_optional_output_is_computed_and_checked(
    mode: str, read: bool, log: list[str]
) -> None:
    """Logged (here through its block's name) or read by a block: computed, and its NaN stops
    the run at the first sample, naming it."""
    system = build(mode, read=read, log=log)
    assert skipped(system) == frozenset()
    with (
        np.errstate(all="ignore"),
        pytest.raises(SimulationError, match=r"probe\.blown at sample 0"),
    ):
        system.run(samples=SAMPLES, progress=False)


def test_outputs_not_declared_optional_are_always_computed() -> None:
    """A block without optional outputs keeps computing (and checking) what nobody reads."""
    d = Diagram("plain")
    d.add("one", "constant")
    d.add("unread", "gain", gain=2.0)
    d.connect("one.y", "unread.u")
    system = d.build(0.5, log=["one.y"])
    assert skipped(system) == frozenset()
    assert "sig[1:2]" in system.source  # the gain's y, in full


@pytest.mark.parametrize("mode", MODES)
def test_asking_for_a_skipped_output_says_it_is_not_computed(mode: str) -> None:
    """Simulator.signal of a skipped output is refused (it would read a value nobody wrote),
    naming it and how to have it computed; a computed output of the same block reads."""
    system = build(mode, read=False, log=["probe.y"])
    assert system.skipped == {"probe.blown"}
    sim = system.simulator()
    sim.advance(3)
    assert sim.signal("probe.y")[0] == 1.0
    with pytest.raises(BuildError, match=r"not computed.*sim\.log") as error:
        sim.signal("probe.blown")
    assert error.value.key == "probe.blown"
    logged = build(mode, read=False, log=["probe"]).simulator()
    with np.errstate(all="ignore"), pytest.raises(SimulationError):
        logged.advance(1)  # logged: computed (its NaN stops the run)
