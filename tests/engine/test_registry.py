"""Block types by name: entry points of installed distributions, listings, interop objects."""

from __future__ import annotations

import io
import sys
import textwrap

import numpy as np
import pytest

from blocks import Diagram, ProgressBar, block_types, parse_spec, registry

FAKE_MODULE = '''
import blocks


class Triple(blocks.Block):
    """y = 3 u, published by a third-party distribution."""

    type_name = "triple"
    inputs = {"u": 1}
    outputs = {"y": 1}

    @blocks.kernel
    def output(t, p, x, u, y):
        y.y[0] = 3.0 * u.u[0]
'''


@pytest.fixture
def third_party(tmp_path, monkeypatch):
    """An installed distribution (dist-info on sys.path) whose entry point adds 'triple'."""
    (tmp_path / "fake_ltvff_plugin.py").write_text(FAKE_MODULE)
    info = tmp_path / "fake_ltvff_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: fake-ltvff-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[ltvff.blocks]\ntriple = fake_ltvff_plugin:Triple\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    registry._entry_points.cache_clear()
    yield
    registry._entry_points.cache_clear()
    registry._REGISTERED.pop("triple", None)
    sys.modules.pop("fake_ltvff_plugin", None)


def test_entry_point_block_is_usable_by_name_in_a_spec(third_party):
    spec = parse_spec(
        textwrap.dedent("""
        connect = ["src.y -> t.u"]
        [sim]
        Ts = 0.1
        [blocks.src]
        type = "ramp"
        [blocks.t]
        type = "triple"
        """)
    )
    results = spec.build().run(samples=5)
    np.testing.assert_allclose(results["t.y"], 3 * 0.1 * np.arange(5))
    assert "triple" in block_types()


def test_block_listing_covers_the_library():
    names = set(block_types())
    assert {
        "constant",
        "step",
        "ramp",
        "sine",
        "table",
        "function",
        "gain",
        "sum",
        "product",
        "saturation",
        "delay",
        "integrator",
        "state_space",
        "lti",
    } <= names


def test_lti_from_python_control_object():
    control = pytest.importorskip("control")
    d = Diagram()
    d.add("src", "step")
    d.add("plant", "lti", system=control.tf([2.0], [1.0, 3.0]))
    d.connect("src.y", "plant.u")
    y = d.build(1e-2).run(samples=50)["plant.y"]
    # exact ZOH of 2/(s+3) under a unit step: (2/3)(1 - exp(-3 t)) at the samples
    np.testing.assert_allclose(y, 2 / 3 * (1 - np.exp(-3 * np.arange(50) * 1e-2)), rtol=1e-12)
    assert d.to_spec(1e-2).data["blocks"]["plant"]["A"] == [[-3.0]]


def test_progress_bar_draws_on_its_stream():
    from .test_semantics import closed_loop

    stream = io.StringIO()
    closed_loop(1.0).build(1e-3).run(
        samples=50, chunk=10, loggers=[ProgressBar(stream, force=True)], progress=False
    )
    text = stream.getvalue()
    assert text.count("\r") == 5 and "100.0%" in text and text.endswith("\n")
