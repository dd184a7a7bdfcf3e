"""Spec files: reading, overrides, subsystems, and the round trip back to TOML."""

from __future__ import annotations

import numpy as np
import pytest

from blocks import BuildError, Diagram, load_spec, parse_spec

from .test_step_api import loop_subsystem

LOOP_SPEC = """
connect = ["ref.y -> loop.r", "loop.y -> twice.u"]

[sim]
name = "nested"
Ts = 1e-2
t_end = 0.4
log = ["loop.y", "twice.y"]

[blocks.ref]
type = "step"

[blocks.loop]
type = "p_loop"

[blocks.twice]
type = "gain"
gain = 2.0

[subsystems.p_loop]
connect = ["err.y -> ctrl.u", "ctrl.y -> plant.u", "plant.y -> err.u2"]
inputs = { r = "err.u1" }
outputs = { y = "plant.y" }

[subsystems.p_loop.blocks.err]
type = "sum"
signs = "+-"

[subsystems.p_loop.blocks.ctrl]
type = "gain"
gain = 20.0

[subsystems.p_loop.blocks.plant]
type = "lti"
num = [1.0]
den = [1.0, 0.0]
"""


def test_spec_with_subsystem_runs_like_its_python_twin():
    spec = parse_spec(LOOP_SPEC)
    system = spec.build()
    results = system.run(t_end=spec.sim()["t_end"])
    assert results.samples == 40
    assert list(results) == ["loop.y", "twice.y"]
    expected = 1 - (1 - 20 * 1e-2) ** np.arange(40)
    np.testing.assert_allclose(results["loop.y"], expected, rtol=1e-12)
    assert results.metadata["spec"]["sim"]["name"] == "nested"


def test_overrides_with_dotted_keys():
    spec = parse_spec(LOOP_SPEC).with_overrides(
        ["subsystems.p_loop.blocks.ctrl.gain=50", "sim.t_end=0.2", "blocks.twice.gain=-1.5"]
    )
    assert spec.sim()["t_end"] == 0.2
    results = spec.build().run(t_end=spec.sim()["t_end"])
    expected = 1 - (1 - 50 * 1e-2) ** np.arange(20)
    np.testing.assert_allclose(results["twice.y"], -1.5 * expected, rtol=1e-12)


@pytest.mark.parametrize(
    ("assignment", "key", "words"),
    [
        ("blocks.nope.gain=1", "blocks.nope.gain", "blocks has no 'nope'"),
        ("sim.Ts=abc", "sim.Ts", "positive number"),
        ("blocks.twice.gain=[1, 2", "blocks.twice.gain", "number"),
        ("nodots", None, "KEY=VALUE"),
    ],
)
def test_bad_overrides_name_the_key(assignment, key, words):
    with pytest.raises(BuildError) as info:
        parse_spec(LOOP_SPEC).with_overrides([assignment]).build(mode="python")
    assert words in str(info.value)
    if key:
        assert info.value.key == key


def test_nothing_is_evaluated():
    """A value that looks like code stays a string, and the error says so."""
    spec = parse_spec(LOOP_SPEC).with_overrides(["blocks.twice.gain=__import__('os')"])
    with pytest.raises(BuildError, match="must be a number"):
        spec.build(mode="python")


@pytest.mark.parametrize("name", ["outer", "my outer loop"])  # any name: only paths need plain
def test_round_trip_diagram_to_toml_and_back(tmp_path, name):
    outer = Diagram(name)
    outer.add("ref", "sine", frequency_hz=3.0, amplitude=[1.0])
    outer.add("loop", loop_subsystem())
    outer.add("twice", "gain", gain=[[2.0]], rate=2)
    outer.connect("ref.y", "loop.r")
    outer.connect("loop.y", "twice.u")
    first = outer.to_spec(Ts=1e-2, t_end=0.3)
    path = first.write(tmp_path / "outer.toml")
    again = load_spec(path)
    assert again.data == first.data
    assert again.to_toml() == first.to_toml()
    rebuilt = again.diagram().to_spec(Ts=1e-2, t_end=0.3)
    assert rebuilt.to_toml() == first.to_toml()
    a = outer.build(1e-2).run(samples=30)
    b = again.build().run(samples=30)
    for name in a:
        np.testing.assert_array_equal(a[name], b[name])


def test_unregistered_block_cannot_be_written():
    from .test_errors import SplitFeedthrough

    d = Diagram()
    d.add("b", SplitFeedthrough())
    with pytest.raises(BuildError, match="not registered"):
        d.to_spec(Ts=1e-3)


def test_function_source_by_module_path():
    spec = parse_spec(
        "[sim]\nTs = 0.01\n[blocks.f]\ntype = 'function'\n"
        "function = 'tests.engine.user_functions:damped_cosine'\n"
    )
    results = spec.build().run(samples=20)
    t = np.arange(20) * 0.01
    np.testing.assert_allclose(results["f.y"], np.exp(-t) * np.cos(5 * t), rtol=1e-13)
    assert spec.diagram().to_spec(0.01).data["blocks"]["f"]["function"] == (
        "tests.engine.user_functions:damped_cosine"
    )
    bad = parse_spec("[sim]\nTs = 0.01\n[blocks.f]\ntype = 'function'\nfunction = 'os:nope'\n")
    with pytest.raises(BuildError, match="has no attribute 'nope'") as info:
        bad.build(mode="python")
    assert info.value.key == "blocks.f.function"


def test_build_errors_inside_subsystems_name_their_spec_key():
    """An input left open inside the subsystem is named by its table in [subsystems]."""
    spec = parse_spec(LOOP_SPEC.replace('"plant.y -> err.u2"]', "]"))
    with pytest.raises(BuildError) as info:
        spec.build(mode="python")
    assert info.value.key == "subsystems.p_loop.blocks.err.u2", str(info.value)


def test_extends_overlays_a_parent_spec(tmp_path):
    (tmp_path / "parent.toml").write_text(LOOP_SPEC)
    (tmp_path / "child.toml").write_text(
        'extends = "parent.toml"\n[sim]\nt_end = 0.2\n[blocks.twice]\ntype = "gain"\ngain = -3.0\n'
    )
    child = load_spec(tmp_path / "child.toml")
    assert child.sim()["t_end"] == 0.2 and child.sim()["Ts"] == 1e-2
    assert child.data["blocks"]["twice"] == {"type": "gain", "gain": -3.0}
    assert child.data["blocks"]["ref"] == {"type": "step"}
    results = child.build().run(t_end=0.2)
    np.testing.assert_allclose(results["twice.y"], -3 * (1 - 0.8 ** np.arange(20)), rtol=1e-12)
    (tmp_path / "parent.toml").write_text('extends = "child.toml"\n' + LOOP_SPEC)
    with pytest.raises(BuildError, match="in a circle") as info:
        load_spec(tmp_path / "child.toml")
    assert info.value.key == "extends"


def test_values_without_a_spec_form_cannot_be_written():
    """A local njit function has no 'module:function' path: writing says so, naming the block."""
    import numba

    @numba.njit
    def local(t):
        return t

    d = Diagram()
    d.add("f", "function", function=local)
    with pytest.raises(BuildError, match="no spec-file form") as info:
        d.to_spec(Ts=1e-3)
    assert info.value.key == "f"
