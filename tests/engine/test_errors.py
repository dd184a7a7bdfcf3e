"""Every build-time error names its culprit and says what would be valid."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from blocks import Block, BuildError, Diagram, LtvffError, SimulationError, parse_spec
from blocks.library.discrete import Delay

Ts = 1e-3


def expect(message_parts: list[str], build, key: str | None = None) -> BuildError:
    with pytest.raises(BuildError) as info:
        build()
    text = str(info.value)
    for part in message_parts:
        assert part in text, f"{part!r} not in {text!r}"
    if key is not None:
        assert info.value.key == key
    return info.value


def test_unknown_block_type_lists_the_known_ones():
    expect(
        ["unknown block type 'gian'", "gain", "sum"],
        lambda: Diagram().add("g", "gian"),
        key="g.type",
    )


def test_unknown_parameter_lists_the_valid_ones():
    expect(
        ["unknown parameter 'gian'", "valid: gain, width, rate"],
        lambda: Diagram().add("g", "gain", gian=2.0),
        key="g.gian",
    )


def test_missing_parameter():
    expect(
        ["missing parameter 'A'"], lambda: Diagram().add("ss", "state_space", B=1, C=1), key="ss.A"
    )


@pytest.mark.parametrize(
    ("params", "words", "key"),
    [
        ({"value": [[1.0], [2.0]]}, ["scalar or a vector"], "c.value"),
        ({"value": []}, ["must not be empty"], "c.value"),
        ({"value": np.nan}, ["must be finite"], "c.value"),
        ({"value": "one"}, ["must be a number"], "c.value"),
        ({"value": [1.0, np.inf]}, ["must be finite"], "c.value"),
    ],
)
def test_parameter_of_wrong_shape_or_not_finite(params, words, key):
    expect(words, lambda: Diagram().add("c", "constant", **params), key=key)


@pytest.mark.parametrize(
    ("kind", "params", "key"),
    [("delay", {"samples": 1e308}, "z.samples"), ("gain", {"width": 10**6}, "z.width")],
)
def test_absurd_sizes_are_refused_before_allocating(kind, params, key):
    expect(["must be"], lambda: Diagram().add("z", kind, **params), key=key)


def test_state_space_shape_mismatch_names_the_matrix():
    expect(
        ["must have 2 rows"],
        lambda: Diagram().add("ss", "state_space", A=np.eye(2), B=[[1.0]], C=[[1.0, 0.0]]),
        key="ss.B",
    )


@pytest.mark.parametrize("rate", [0, -1, 1.5, "2", True])
def test_rate_must_be_a_positive_integer(rate):
    expect(
        ["rate must be a positive integer"],
        lambda: Diagram().add("g", "gain", rate=rate),
        key="g.rate",
    )


@pytest.mark.parametrize("Ts_bad", [0.0, -1e-3, float("nan"), float("inf"), "1e-3"])
def test_sample_time_must_be_positive(Ts_bad):
    d = Diagram()
    d.add("c", "constant")
    expect(["sample time must be a positive number"], lambda: d.build(Ts_bad), key="Ts")


def two_gains() -> Diagram:
    d = Diagram()
    d.add("src", "constant")
    d.add("g", "gain")
    d.add("h", "gain")
    return d


def test_unknown_port_names_the_valid_ones():
    d = two_gains()
    d.connect("src.y", "g.in")
    d.connect("g.y", "h.u")
    expect(
        ["wire src.y -> g.in", "no input port 'in'", "inputs: u"], lambda: d.build(Ts), key="g.in"
    )
    d = two_gains()
    d.connect("src.out", "g.u")
    expect(["no output port 'out'", "outputs: y"], lambda: d.build(Ts), key="src.out")


def test_unknown_block_in_wire():
    d = two_gains()
    d.connect("nope.y", "g.u")
    expect(["no block nope", "blocks: src, g, h"], lambda: d.build(Ts))


def test_unconnected_input():
    d = two_gains()
    d.connect("src.y", "g.u")
    expect(["input h.u", "not connected", "src.y"], lambda: d.build(Ts), key="h.u")


def test_input_connected_twice():
    d = two_gains()
    d.connect("src.y", "g.u")
    d.connect("src.y", "h.u")
    d.connect("g.y", "h.u")
    expect(
        ["input h.u is connected twice", "from src.y and from g.y"], lambda: d.build(Ts), key="h.u"
    )


def test_width_mismatch():
    d = Diagram()
    d.add("src", "constant", value=[1.0, 2.0])
    d.add("g", "gain", gain=[[1.0, 2.0, 3.0]])
    d.connect("src.y", "g.u")
    expect(
        ["width mismatch on wire src.y -> g.u", "width 2", "expects 3"],
        lambda: d.build(Ts),
        key="g.u",
    )


def test_algebraic_loop_reported_as_cycle_of_ports():
    d = Diagram()
    d.add("src", "constant")
    d.add("s", "sum", signs="+-")
    d.add("g", "gain", gain=0.5)
    d.connect("src.y", "s.u1")
    d.connect("s.y", "g.u")
    d.connect("g.y", "s.u2")
    error = expect(["algebraic loop through ports"], lambda: d.build(Ts))
    text = str(error)
    cycle = text.split("ports ")[1].split(";")[0].split(" -> ")
    assert cycle[0] == cycle[-1]
    assert set(cycle) == {"s.y", "g.u", "g.y", "s.u2"}
    # consecutive ports follow the signal: an output feeds the input that follows it
    assert all(
        a.split(".")[0] == b.split(".")[0] for a, b in zip(cycle[1::2], cycle[2::2], strict=False)
    )


class SplitFeedthrough(Block):
    """Two outputs: `held` from the state only (no feedthrough), `direct` = u (feedthrough)."""

    type_name = ""
    inputs = {"u": 1}
    outputs = {"held": 1, "direct": 1}
    state_size = 1
    feedthrough = {"held": (), "direct": ("u",)}

    @staticmethod
    @numba.njit
    def output(t, p, x, u, y):
        y.held[0] = x[0]
        y.direct[0] = 2.0 * u.u[0]

    @staticmethod
    @numba.njit
    def update(t, p, x, u):
        x[0] = u.u[0] + 1.0


def test_loop_through_a_non_feedthrough_port_is_no_loop():
    """held -> g -> u is a loop at block level, not at port level: it builds and runs right.

    Per sample: held = x, g = 3 held, direct = 2 g, and x+ = g + 1.
    """
    d = Diagram()
    d.add("b", SplitFeedthrough())
    d.add("g", "gain", gain=3.0)
    d.connect("b.held", "g.u")
    d.connect("g.y", "b.u")
    results = d.build(Ts).run(samples=5)
    x, held, direct = 0.0, [], []
    for _ in range(5):
        held.append(x)
        direct.append(2 * 3 * x)
        x = 3 * x + 1
    np.testing.assert_array_equal(results["b.held"], held)
    np.testing.assert_array_equal(results["b.direct"], direct)


def test_loop_through_the_feedthrough_port_is_a_loop():
    d = Diagram()
    d.add("b", SplitFeedthrough())
    d.add("g", "gain")
    d.connect("b.direct", "g.u")
    d.connect("g.y", "b.u")
    expect(["algebraic loop", "b.direct", "g.u"], lambda: d.build(Ts))


def test_errors_in_subsystems_carry_the_outer_name():
    inner = Diagram("inner")
    inner.add("g", "gain")
    inner.add("h", "gain")
    inner.connect("g.y", "h.u")
    inner.export_input("u", "g.u")
    outer = Diagram()
    outer.add("src", "constant")
    outer.add("sub", inner)
    expect(["input sub.g.u", "not connected"], lambda: outer.build(Ts), key="sub.g.u")
    outer.connect("src.y", "sub.nope")
    expect(["subsystem sub exports no input port 'nope'", "inputs: u"], lambda: outer.build(Ts))


def test_register_rejects_non_blocks():
    from blocks import register

    with pytest.raises(TypeError):
        register(int)


def test_parameter_names_cannot_shadow_block_attributes():
    from blocks import Param

    with pytest.raises(TypeError, match="taken by Block"):
        type("Bad", (Delay,), {"rate": Param(1.0)})


def test_non_finite_output_stops_the_run_naming_sample_block_and_port():
    """1 / (t - 0.05) is infinite at sample 50: the error names it; samples before are kept."""
    d = Diagram()
    d.add("one", "constant")
    d.add("t", "ramp", slope=1.0, initial=-0.05)
    d.add("div", "product", ops="*/")
    d.add("g", "gain")
    d.connect("one.y", "div.u1")
    d.connect("t.y", "div.u2")
    d.connect("div.y", "g.u")
    system = d.build(1e-3)
    with pytest.raises(SimulationError) as info:
        system.run(samples=200, chunk=16)
    text = str(info.value)
    assert "sample 50" in text and "t = 0.05 s" in text and "div.y" in text, text
    kept = info.value.results
    assert kept.samples == 50
    np.testing.assert_allclose(kept["div.y"], 1 / (np.arange(50) * 1e-3 - 0.05), rtol=1e-9)
    assert isinstance(info.value, LtvffError)


def test_diverging_state_stops_the_run_naming_the_block():
    """An unstable discrete system x+ = 1e200 x overflows at its third update."""
    d = Diagram()
    d.add("u", "constant")
    d.add("ss", "state_space", A=[[1e200]], B=[[1.0]], C=[[0.0]], x0=[1.0])
    d.connect("u.y", "ss.u")
    with pytest.raises(SimulationError, match="state of block ss at sample 1"):
        d.build(Ts).run(samples=10)


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("[sim]\nTs = 1e-3\n[blocks.a]\ntype = 'constant'\nvalue = 'x'\n", "blocks.a.value"),
        ("[sim]\nTs = -1\n", "sim.Ts"),
        ("[sim]\nTs = 1e-3\nfoo = 1\n", "sim.foo"),
        ("[sim]\nTs = 1e-3\n[blocks.a]\ntype = 'nope'\n", "blocks.a.type"),
        ("[sim]\nTs = 1e-3\n[blocks.a]\nvalue = 1\n", "blocks.a"),
        ("connect = ['a.y => b.u']\n[sim]\nTs = 1e-3\n", "connect[0]"),
        ("[sim]\nTs = 1e-3\n[blocks.a]\ntype = 'gain'\nrate = 0\n", "blocks.a.rate"),
        ("[sim]\nTs = 1e-3\nlog = ['zz.y']\n[blocks.a]\ntype = 'constant'\n", "sim.log"),
        ("[simulation]\nTs = 1e-3\n", "sim"),
        ("[sim\nTs = 1e-3\n", "<spec>"),
    ],
)
def test_spec_errors_name_the_spec_key(text, key):
    with pytest.raises(BuildError) as info:
        parse_spec(text).build(mode="python")
    assert info.value.key == key, str(info.value)


class NeedsRamp(Block):
    """A sink that insists on being driven by a ramp of slope <= 1 over the run."""

    type_name = ""
    inputs = {"u": 1}

    def bind(self, wiring):
        source, port = wiring.source("u")
        if source.type_name != "ramp" or float(source.slope) * (wiring.t_end or 0) > 1:
            raise BuildError(f"must be driven by a slow ramp, got {source.type_name}.{port}", "u")
        return self

    @staticmethod
    @numba.njit
    def output(t, p, x, u, y):
        pass


def test_blocks_check_their_wiring_at_build():
    d = Diagram()
    d.add("r", "ramp", slope=2.0)
    d.add("sink", NeedsRamp())
    d.connect("r.y", "sink.u")
    d.build(Ts, mode="python", t_end=0.4)
    expect(["must be driven by a slow ramp"], lambda: d.build(Ts, t_end=1.0), key="sink.u")
