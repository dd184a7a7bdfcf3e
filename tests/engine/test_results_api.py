"""Results as a user of python-control and pandas expects: a short repr, keys() the names,
to_pandas() a DataFrame indexed by t, plot() a Figure of chosen signals."""

from __future__ import annotations

import sys

import numpy as np
import pandas
import pytest

from blocks import Results

TS = 1e-4
N = 3400
T = np.arange(N) * TS
RESULTS = Results(
    T,
    {
        "err.y": np.sin(T),
        "ff.u": np.cos(T),
        "beam.y": np.column_stack([T, 2 * T, 3 * T]),  # a 3-wide vector signal
    },
    {"Ts": TS},
)


def test_repr_shows_sizes_and_names_not_arrays() -> None:
    """Results(3400 samples, Ts=0.0001 s, signals: err.y, ff.u, beam.y), on one short line."""
    assert repr(RESULTS) == "Results(3400 samples, Ts=0.0001 s, signals: err.y, ff.u, beam.y)"


def test_repr_of_many_signals_says_how_many() -> None:
    """Past eight names the repr says how many there are instead of listing them."""
    many = Results(T[:2], {f"b{i}.y": T[:2] for i in range(20)}, {"Ts": TS})
    text = repr(many)
    assert text.startswith("Results(2 samples, Ts=0.0001 s, signals: b0.y, b1.y,")
    assert text.endswith(", ... (20 in all))") and "b8.y" not in text


def test_keys_are_the_names() -> None:
    """keys() lists (and prints) the signal names; the views never print the arrays."""
    assert list(RESULTS.keys()) == ["err.y", "ff.u", "beam.y"]
    assert repr(RESULTS.keys()) == "dict_keys(['err.y', 'ff.u', 'beam.y'])"
    assert len(repr(RESULTS.values())) < 200 and len(repr(RESULTS.items())) < 200


def test_to_pandas_has_a_column_per_scalar_and_per_vector_entry() -> None:
    """Indexed by t; err.y and ff.u as they are, beam.y as beam.y[0], beam.y[1], beam.y[2]."""
    frame = RESULTS.to_pandas()
    assert isinstance(frame, pandas.DataFrame)
    assert frame.index.name == "t"
    np.testing.assert_array_equal(frame.index.to_numpy(), T)
    assert list(frame.columns) == ["err.y", "ff.u", "beam.y[0]", "beam.y[1]", "beam.y[2]"]
    np.testing.assert_array_equal(frame["err.y"].to_numpy(), np.sin(T))
    np.testing.assert_array_equal(frame["beam.y[2]"].to_numpy(), 3 * T)


def test_to_pandas_without_pandas_says_how_to_install_it(monkeypatch: pytest.MonkeyPatch) -> None:
    """pandas is optional: its absence is an ImportError naming the pip command."""
    monkeypatch.setitem(sys.modules, "pandas", None)
    with pytest.raises(ImportError, match="pip install pandas"):
        RESULTS.to_pandas()


def test_plot_draws_one_axis_per_chosen_signal() -> None:
    """An axis per name over t [s], labelled with the name; a vector signal, a line per entry."""
    import matplotlib.pyplot as plt

    fig = RESULTS.plot("ff.u", "beam.y")
    try:
        first, second = fig.axes
        assert (first.get_ylabel(), second.get_ylabel()) == ("ff.u", "beam.y")
        assert second.get_xlabel() == "t [s]"
        (line,) = first.get_lines()
        np.testing.assert_array_equal(line.get_xdata(), T)
        np.testing.assert_array_equal(line.get_ydata(), np.cos(T))
        entries = second.get_lines()
        assert len(entries) == 3
        np.testing.assert_array_equal(entries[1].get_ydata(), 2 * T)
        assert [t.get_text() for t in second.get_legend().get_texts()] == [
            "beam.y[0]",
            "beam.y[1]",
            "beam.y[2]",
        ]
    finally:
        plt.close(fig)


def test_plot_of_an_unknown_signal_names_the_known_ones() -> None:
    """A KeyError listing the logged signals, before any figure is made."""
    import matplotlib.pyplot as plt

    before = plt.get_fignums()
    with pytest.raises(KeyError, match=r"logged: err\.y, ff\.u, beam\.y"):
        RESULTS.plot("err.u")
    assert plt.get_fignums() == before
