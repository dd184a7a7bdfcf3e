"""Every signal and every state is checked for NaN and Inf at every sample, logged or not.

One diagram of four branches, each non-finite at one chosen sample only and finite again
after it, with nothing logged that shows it: 1 / (t - t0) through a saturation (which maps
+-Inf to its limits); the same at rate 3; (t - t0) / (t - t0), NaN at one odd sample, read
only by a gain at rate 2; and a state that is 1 / (t - t0) after each update, which no output
reads. The branches differ only in numbers, so every case shares one compiled loop.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from blocks import Block, Diagram, Param, SimulationError, System, kernel

Ts = 2.0**-10  # binary: k Ts and t0 = K Ts are exact, so t - t0 is exactly 0 at sample K
NEVER = -0.5  # a sample index no sample reaches: that branch stays finite
AT = 51  # the one non-finite sample: odd (the rate-2 gain skips it), a multiple of 3
SAMPLES = 200
LOG = ["sat.y", "sat3.y", "held.y", "blind.y"]
# Chunk sizes that put sample AT in the middle of a chunk, first in its chunk, last in its
# chunk, and alone in its chunk.
CHUNKS = (4096, AT, AT + 1, 1)
MODES = ("compiled", "python")


class Blind(Block):
    """x = 1 / (t - at) after each update, and an output that never reads x: the state is
    Inf from the update at t = at to the next update only."""

    type_name = ""
    outputs = {"y": 1}
    state_size = 1
    at = Param(0.0, "time of the pole [s]")

    @kernel
    def output(t, p, x, u, y):
        y.y[0] = 0.0

    @kernel
    def update(t, p, x, u):
        x[0] = 1.0 / (t - p.at[0])


def pole(d: Diagram, name: str, at: float, rate: int = 1) -> None:
    """Block `name`: u1 / u2 with u2 = t - at Ts, 0 at sample `at` only; u1 left to wire."""
    d.add(f"{name}_t", "ramp", initial=-at * Ts)
    d.add(name, "product", ops="*/", rate=rate)
    d.connect(f"{name}_t.y", f"{name}.u2")


def diagram(inf: float, inf_rate3: float, nan: float, state: float) -> Diagram:
    """The four branches, non-finite at samples inf, inf_rate3, nan and state (NEVER: not)."""
    d = Diagram("nonfinite")
    d.add("one", "constant")
    for name, saturation, at, rate in (("div", "sat", inf, 1), ("div3", "sat3", inf_rate3, 3)):
        pole(d, name, at, rate)
        d.add(saturation, "saturation")
        d.connect("one.y", f"{name}.u1")
        d.connect(f"{name}.y", f"{saturation}.u")
    pole(d, "nan", nan)
    d.connect("nan_t.y", "nan.u1")  # (t - t0) / (t - t0): 1, and 0 / 0 at sample `nan`
    d.add("held", "gain", rate=2)
    d.connect("nan.y", "held.u")
    d.add("blind", Blind(at=state * Ts))
    return d


@functools.cache
def system(
    mode: str,
    inf: float = NEVER,
    inf_rate3: float = NEVER,
    nan: float = NEVER,
    state: float = NEVER,
) -> System:
    """The diagram built once per mode and numbers (new numbers reuse the compiled loop)."""
    return diagram(inf, inf_rate3, nan, state).build(Ts, mode=mode, log=LOG)


def expected(samples: int, inf: float = NEVER, inf_rate3: float = NEVER) -> dict[str, np.ndarray]:
    """The logged columns of the first `samples` samples, from the branches' formulas: the
    saturated poles 1 / ((k - at) Ts), the rate-3 one held from its last multiple of 3, the
    rate-2 gain's 1 (it reads only even samples) and 0."""
    k = np.arange(samples)
    return {
        "sat.y": np.clip(1.0 / ((k - inf) * Ts), -1.0, 1.0),
        "sat3.y": np.clip(1.0 / ((k - k % 3 - inf_rate3) * Ts), -1.0, 1.0),
        "held.y": np.ones(samples),
        "blind.y": np.zeros(samples),
    }


def failure(built: System, chunk: int) -> SimulationError:
    """The SimulationError of a run of SAMPLES samples in chunks of `chunk`."""
    with np.errstate(all="ignore"), pytest.raises(SimulationError) as info:  # python mode's 1/0
        built.run(samples=SAMPLES, chunk=chunk, progress=False)
    return info.value


def expect(error: SimulationError, culprit: str, sample: int, kept: dict[str, np.ndarray]) -> None:
    """The error names `culprit` and `sample`, and keeps the samples before it: `kept`."""
    assert f"non-finite {culprit} at sample {sample} (t = {sample * Ts:.6g} s)" in str(error)
    assert error.key == culprit.split(" ")[-1]
    assert list(error.results) == LOG
    for name in LOG:
        np.testing.assert_array_equal(error.results[name], kept[name], err_msg=name)


@pytest.mark.parametrize("mode", MODES)
def test_a_finite_run_is_not_stopped(mode: str) -> None:
    """No branch non-finite: every sample computed as the formulas say."""
    results = system(mode).run(samples=SAMPLES, chunk=AT, progress=False)
    for name, column in expected(SAMPLES).items():
        np.testing.assert_array_equal(results[name], column, err_msg=name)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("chunk", CHUNKS)
def test_inf_in_one_sample_of_an_unlogged_signal_stops_the_run(mode: str, chunk: int) -> None:
    """div.y = 1 / (t - t0) is Inf at sample AT only; the logged saturation hides it."""
    error = failure(system(mode, inf=AT), chunk)
    expect(error, "output div.y", AT, expected(AT, inf=AT))


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("chunk", CHUNKS)
def test_inf_held_by_a_multirate_block_stops_the_run(mode: str, chunk: int) -> None:
    """div3 (rate 3) is Inf from its sample AT to AT + 2; its saturation hides it."""
    error = failure(system(mode, inf_rate3=AT), chunk)
    expect(error, "output div3.y", AT, expected(AT, inf_rate3=AT))


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("chunk", CHUNKS)
def test_nan_that_no_block_reads_stops_the_run(mode: str, chunk: int) -> None:
    """nan.y is NaN at the odd sample AT only; its one reader runs at even samples."""
    expect(failure(system(mode, nan=AT), chunk), "output nan.y", AT, expected(AT))


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("chunk", CHUNKS)
def test_state_inf_until_the_next_update_stops_the_run(mode: str, chunk: int) -> None:
    """blind's state is Inf after the update of sample AT only: named at that sample, whose
    outputs (all finite) are kept."""
    error = failure(system(mode, state=AT), chunk)
    expect(error, "state of block blind", AT, expected(AT + 1))
