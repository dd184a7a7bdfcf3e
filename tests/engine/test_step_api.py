"""The step API, chunking, loggers, results files and subsystems."""

from __future__ import annotations

import numpy as np
import pytest

from blocks import Block, BuildError, Diagram, Param, Results, kernel

from .helpers import p_loop
from .test_semantics import Ts, closed_loop


@pytest.fixture(scope="module")
def loop_system():
    return closed_loop(20.0).build(Ts)


def test_advance_read_change_go_on(loop_system):
    """Run 30 samples at K = 20, switch to K = 50, run on: each segment has its closed form."""
    sim = loop_system.simulator()
    sim.advance(30)
    assert sim.k == 30 and sim.time == pytest.approx(30 * Ts)
    y30 = sim.state("plant")[0]
    assert y30 == pytest.approx(1 - (1 - 20 * Ts) ** 30, rel=1e-12)
    np.testing.assert_allclose(sim.signal("plant.y"), [1 - (1 - 20 * Ts) ** 29], rtol=1e-12)
    sim.set_param("ctrl.gain", 50.0)
    sim.advance_to(0.5)
    assert sim.k == 50
    y = sim.results()["plant.y"]
    k = np.arange(20)
    expected = 1 - (1 - y30) * (1 - 50 * Ts) ** k
    np.testing.assert_allclose(y[30:], expected, rtol=1e-12)
    # the system itself is untouched: a new simulation uses the built gain
    fresh = loop_system.simulator()
    fresh.advance(1)
    assert fresh.signal("ctrl.y")[0] == pytest.approx(20.0)  # 20 * (1 - 0)


def test_set_param_rejects_structural_changes(loop_system):
    sim = loop_system.simulator()
    with pytest.raises(BuildError, match="rebuild"):
        sim.set_param("ctrl.gain", [[1.0, 2.0]])
    with pytest.raises(BuildError, match="unknown parameter 'gian'"):
        sim.set_param("ctrl.gian", 1.0)
    with pytest.raises(BuildError, match="no block 'nope'"):
        sim.set_param("nope.gain", 1.0)


class Fan(Block):
    """y = gain u on each of the `n` entries of its output: `n` sizes the port."""

    type_name = "test_fan"
    inputs = {"u": 1}
    n = Param(2, "entries of y", kind="integer", minimum=1, structural=True)
    gain = Param(1.0, "gain")

    def output_widths(self) -> dict[str, int]:
        return {"y": self.n}

    @kernel
    def output(t, p, x, u, y):
        for i in range(y.y.shape[0]):
            y.y[i] = p.gain[0] * u.u[0]


@pytest.fixture(scope="module")
def fan_system():
    d = Diagram("fan")
    d.add("src", "step")
    d.add("fan", Fan(gain=3.0))
    d.connect("src.y", "fan.u")
    return d.build(Ts)


@pytest.mark.parametrize(
    ("name", "value"),
    [("fan.n", 2), ("fan.n", 3), ("fan.rate", 2), ("src.rate", 1)],
)
def test_set_param_refuses_structural_parameters_up_front(fan_system, name, value):
    """A parameter declared structural, or the rate, is refused even with its current value:
    the compiled loop holds what it sizes."""
    sim = fan_system.simulator()
    with pytest.raises(BuildError, match=r"is structural \(.*\): rebuild the diagram") as error:
        sim.set_param(name, value)
    assert error.value.key == name


def test_set_param_refuses_non_numeric_parameters(loop_system):
    """Text, choice, function and object parameters are structural unless declared otherwise."""
    sim = loop_system.simulator()
    with pytest.raises(BuildError, match="'signs' is structural") as error:
        sim.set_param("err.signs", "+-")
    assert error.value.key == "err.signs"


def test_set_param_on_a_number_runs_on_without_recompiling(fan_system):
    sim = fan_system.simulator()
    sim.advance(2)
    sim.set_param("fan.gain", 5.0)
    sim.advance(2)
    np.testing.assert_array_equal(sim.results()["fan.y"], [[3.0, 3.0]] * 2 + [[5.0, 5.0]] * 2)
    assert len(fan_system.loop.signatures) == 1  # one compiled loop serves both gains


def test_chunking_does_not_change_results(loop_system):
    whole = loop_system.run(samples=1000, chunk=4096)
    pieces = loop_system.run(samples=1000, chunk=7)
    np.testing.assert_array_equal(whole["plant.y"], pieces["plant.y"])


class Collect:
    """A logger that keeps what it receives."""

    def __init__(self):
        self.started, self.finished, self.chunks = 0, 0, []

    def start(self, system, samples):
        self.started = samples

    def chunk(self, t, signals):
        self.chunks.append((t, signals))

    def finish(self):
        self.finished += 1


def test_loggers_receive_every_chunk(loop_system):
    logger = Collect()
    results = loop_system.run(samples=100, chunk=32, loggers=[logger], keep=False)
    assert logger.started == 100 and logger.finished == 1
    assert [len(t) for t, _ in logger.chunks] == [32, 32, 32, 4]
    t = np.concatenate([t for t, _ in logger.chunks])
    np.testing.assert_allclose(t, np.arange(100) * Ts)
    y = np.concatenate([s["plant.y"] for _, s in logger.chunks])
    np.testing.assert_allclose(y, 1 - (1 - 20 * Ts) ** np.arange(100), rtol=1e-12)
    assert results.samples == 0  # keep=False: nothing held in memory


def test_results_round_trip_through_npz(loop_system, tmp_path):
    results = loop_system.run(samples=50)
    path = results.save(tmp_path / "out" / "results.npz")
    loaded = Results.load(path)
    assert list(loaded) == list(results)
    np.testing.assert_array_equal(loaded.t, results.t)
    np.testing.assert_array_equal(loaded["plant.y"], results["plant.y"])
    assert loaded.metadata["timing"].keys() == {"build_s", "compile_s", "run_s"}
    assert loaded.metadata["versions"]["numba"]
    assert [p.name for p in path.parent.iterdir()] == ["results.npz"]  # no temporary left


def test_log_selects_signals():
    results = closed_loop(1.0).build(Ts, log=["plant.y", "err"]).run(samples=3)
    assert list(results) == ["plant.y", "err.y"]
    with pytest.raises(BuildError, match=r"cannot log 'plnt\.y'"):
        closed_loop(1.0).build(Ts, log=["plnt.y"])


def loop_subsystem() -> Diagram:
    inner = p_loop(20.0)
    inner.export_input("r", "err.u1")
    inner.export_output("y", "plant.y")
    return inner


def test_subsystem_flattens_with_dotted_names():
    outer = Diagram("outer")
    outer.add("ref", "step")
    loop = outer.add("loop", loop_subsystem())
    outer.add("twice", "gain", gain=2.0)
    outer.connect("ref.y", loop.r)
    outer.connect(loop.y, "twice.u")
    system = outer.build(Ts)
    assert "loop.plant.y" in system.signals and "loop.y" in system.signals
    results = system.run(samples=40)
    expected = 1 - (1 - 20 * Ts) ** np.arange(40)
    np.testing.assert_allclose(results["loop.plant.y"], expected, rtol=1e-12)
    np.testing.assert_allclose(results["twice.y"], 2 * expected, rtol=1e-12)
    with pytest.raises(BuildError, match="has no port 'z'"):
        _ = loop.z
