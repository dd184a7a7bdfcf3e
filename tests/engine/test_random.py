"""Property tests: random diagrams agree compiled and in Python; malformed specs fail cleanly."""

from __future__ import annotations

import contextlib
import copy

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from blocks import Diagram, LtvffError, Spec, parse_spec

from .helpers import assert_same_results, build_both

SAMPLES = 40


@st.composite
def random_diagrams(draw) -> Diagram:
    """A source and 2-6 gains, sums, delays and state-space blocks, with feedback via delays."""
    d = Diagram("random")
    d.add(
        "src",
        "table",
        values=draw(st.lists(st.floats(-10, 10), min_size=SAMPLES, max_size=SAMPLES)),
    )
    kinds = draw(
        st.lists(st.sampled_from(["gain", "sum", "delay", "state_space"]), min_size=2, max_size=6)
    )
    names = ["src"]
    inputs: list[tuple[int, str]] = []
    for i, kind in enumerate(kinds):
        name = f"b{i}"
        rate = draw(st.integers(1, 3))
        if kind == "gain":
            d.add(name, "gain", gain=draw(st.floats(-2, 2)), rate=rate)
            ports = ["u"]
        elif kind == "sum":
            d.add(name, "sum", signs=draw(st.sampled_from(["++", "+-", "-+"])), rate=rate)
            ports = ["u1", "u2"]
        elif kind == "delay":
            d.add(name, "delay", samples=draw(st.integers(1, 3)), rate=rate)
            ports = ["u"]
        else:
            n = draw(st.integers(1, 3))
            A = 0.9 * np.diag(draw(st.lists(st.floats(-1, 1), min_size=n, max_size=n)))
            B = np.ones((n, 1))
            C = np.array([draw(st.lists(st.floats(-1, 1), min_size=n, max_size=n))])
            D = draw(st.sampled_from([0.0, 0.5]))
            d.add(name, "state_space", A=A, B=B, C=C, D=D, rate=rate)
            ports = ["u"]
        inputs += [(i, port) for port in ports]
        names.append(name)
    delays = [names[i + 1] for i, kind in enumerate(kinds) if kind == "delay"]
    for i, port in inputs:
        earlier = names[: i + 1]
        later_delays = [n for n in delays if int(n[1:]) >= i]
        source = draw(st.sampled_from(earlier + later_delays))
        d.connect(f"{source}.y", f"b{i}.{port}")
    return d


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_diagrams())
def test_random_diagrams_agree_compiled_and_in_python(diagram):
    compiled, python = build_both(diagram, 1e-3)
    assert_same_results(compiled.run(samples=SAMPLES), python.run(samples=SAMPLES))


VALID = parse_spec(
    """
connect = ["src.y -> err.u1", "z.y -> err.u2", "err.y -> k.u", "k.y -> z.u"]
[sim]
Ts = 1e-3
t_end = 0.01
[blocks.src]
type = "sine"
frequency_hz = 5.0
[blocks.err]
type = "sum"
signs = "+-"
[blocks.k]
type = "state_space"
A = [[0.5]]
B = [[1.0]]
C = [[1.0]]
D = [[0.1]]
[blocks.z]
type = "delay"
samples = 2
"""
).data

junk = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-3, 3),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.lists(st.floats(-5, 5), max_size=3),
    st.lists(st.lists(st.integers(-2, 2), max_size=3), max_size=3),
    st.dictionaries(st.text(max_size=4), st.integers(), max_size=2),
)


def _paths(node, prefix=()):
    if isinstance(node, dict):
        for key, value in node.items():
            yield (*prefix, key)
            yield from _paths(value, (*prefix, key))
    elif isinstance(node, list):
        for index, value in enumerate(node):
            yield (*prefix, index)
            yield from _paths(value, (*prefix, index))


@st.composite
def malformed_specs(draw) -> dict:
    data = copy.deepcopy(VALID)
    for _ in range(draw(st.integers(1, 3))):
        paths = list(_paths(data))
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = data
        for step in path[:-1]:
            parent = parent[step]
        action = draw(st.sampled_from(["replace", "delete", "add"]))
        if action == "delete" and isinstance(parent, dict):
            del parent[path[-1]]
        elif action == "add" and isinstance(parent, dict):
            parent[draw(st.text(min_size=1, max_size=5))] = draw(junk)
        else:
            parent[path[-1]] = draw(junk)
    return data


@settings(max_examples=300, deadline=None)
@given(malformed_specs())
def test_malformed_specs_end_in_the_projects_error(data):
    with contextlib.suppress(LtvffError):
        Spec(data).build(mode="python")


@settings(max_examples=100, deadline=None)
@given(st.text(max_size=60))
def test_arbitrary_text_is_a_spec_error_or_a_spec(text):
    with contextlib.suppress(LtvffError):
        parse_spec(text).build(mode="python")
