"""One rule turns a time into samples everywhere: the samples k >= 0 with k Ts < t, a t within
a relative 1e-9 of a multiple of Ts counting as that multiple. The expected counts are those
of the decimals as written, in exact arithmetic (Fraction), never the engine's own output."""

from __future__ import annotations

import math
from fractions import Fraction

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from blocks import BuildError, Diagram, Spec, System
from blocks.sampling import MAX_SAMPLES, samples_before, samples_for
from ltvff.jobs import measure
from ltvff.study import study_settings

Ts = 1e-3
# (t as written, why it is there); off the grid, just off it, on it with float error
TIMES = [
    ("0.0025", "half a sample: 3, where rounding half to even gave 2"),
    ("0.0035", "half a sample: 4"),
    ("0.00251", "just past half a sample"),
    ("0.0024999999", "just before half a sample"),
    ("0.0030000001", "1e-7 samples past a multiple: one more sample"),
    ("0.0000001", "a tenth of a sample: the sample at t = 0"),
    ("0.001", "one sample"),
    ("0.043", "0.043 / 1e-3 = 42.99999999999999"),
    ("4.001", "4.001 / 1e-3 = 4001.0000000000005"),
]


def exact_count(t: str, sample_time: str = "1e-3") -> int:
    """How many k >= 0 have k Ts < t for the decimals as written, in exact arithmetic."""
    return math.ceil(Fraction(t) / Fraction(sample_time))


def ramp() -> Diagram:
    """y = 2 t: quick to build, so that every case can build its own."""
    d = Diagram("ramp")
    d.add("ramp", "ramp")
    d.add("g", "gain", gain=2.0)
    d.connect("ramp.y", "g.u")
    return d


@pytest.fixture(scope="module")
def system() -> System:
    return ramp().build(Ts)


@pytest.fixture(scope="module")
def spec() -> Spec:
    """The same diagram as a spec, to be given a sim.t_end."""
    return ramp().to_spec(Ts)


def advanced_to(system: System, t: float) -> int:
    """The samples a fresh simulator has computed after advance_to(t)."""
    sim = system.simulator()
    sim.advance_to(t)
    return sim.k


@pytest.mark.parametrize(("t", "why"), TIMES)
def test_every_way_to_give_a_time_counts_the_same_samples(
    t: str, why: str, system: System, spec: Spec
) -> None:
    """samples_for, run(t_end), advance_to(t), run() of a build with t_end, and a spec's
    sim.t_end (built and run, and measured as `ltvff run` and the sweep do) all agree."""
    expected = exact_count(t)
    timed = spec.with_overrides([f"sim.t_end={t}"])
    assert system.samples_for(float(t)) == expected, why
    assert system.run(t_end=float(t), progress=False).samples == expected, why
    assert advanced_to(system, float(t)) == expected, why
    assert timed.build().run(progress=False).samples == expected, why
    outcome = measure(timed, study_settings(timed))
    assert outcome.results is not None and outcome.results.samples == expected, why


@pytest.mark.parametrize("n", [1, 3, 43, 51, 4001, 10**6 + 3, 123_456_789, 2**40 + 1])
def test_a_multiple_of_ts_with_float_error_is_that_many_samples(n: int) -> None:
    """n samples of Ts, whether t = n * 1e-3 is above, below or at n Ts in floats."""
    assert samples_for(n * Ts, Ts) == n
    assert samples_before(n / 1000, Ts) == n


def test_times_accumulated_in_floats_count_as_the_multiple() -> None:
    """1000 additions of 1e-3 give 1.0000000000000007: 1000 samples, not 1001; the paper's
    0.34 s at 1e-4 s is 3400."""
    t = 0.0
    for _ in range(1000):
        t += Ts
    assert t > 1.0 and samples_for(t, Ts) == 1000
    assert samples_for(0.34, 1e-4) == 3400


def test_within_a_relative_1e_9_of_a_multiple_counts_as_the_multiple() -> None:
    """3 (1 + 1e-10) samples is 3; 3 (1 + 1e-8) is 4; 3 (1 - 1e-10) is 3."""
    assert samples_before(3e-3 * (1 + 1e-10), Ts) == 3
    assert samples_before(3e-3 * (1 + 1e-8), Ts) == 4
    assert samples_before(3e-3 * (1 - 1e-10), Ts) == 3


def test_time_zero_is_no_samples_and_advance_to_the_past_does_nothing(system: System) -> None:
    assert samples_before(0.0, Ts) == 0 and advanced_to(system, 0.0) == 0
    sim = system.simulator()
    sim.advance_to(0.0035)
    sim.advance_to(0.002)
    assert sim.k == 4


@pytest.mark.parametrize("bad", [0, 0.0, -1e-3, math.nan, math.inf, "0.1", True])
def test_run_refuses_a_t_end_that_is_not_a_positive_number(system: System, bad: object) -> None:
    with pytest.raises(BuildError, match="must be a positive number of seconds") as info:
        system.run(t_end=bad, progress=False)  # type: ignore[arg-type]
    assert info.value.key == "t_end"


@pytest.mark.parametrize("bad", [-1e-3, math.nan, math.inf, "0.1", True])
def test_advance_to_refuses_a_time_that_is_not_a_number_from_zero(
    system: System, bad: object
) -> None:
    with pytest.raises(BuildError, match="must be a non-negative number of seconds") as info:
        system.simulator().advance_to(bad)  # type: ignore[arg-type]
    assert info.value.key == "t"


def test_more_samples_than_a_float_counts_exactly_are_refused(system: System) -> None:
    """t_end / Ts must stay below 2**53, where consecutive counts are still apart."""
    assert samples_for((MAX_SAMPLES - 2**20) * Ts, Ts) > 0
    with pytest.raises(BuildError, match="counted exactly") as info:
        system.run(t_end=1e300, progress=False)
    assert info.value.key == "t_end"
    with pytest.raises(BuildError, match="counted exactly") as info:
        system.simulator().advance_to(2 * MAX_SAMPLES * Ts)
    assert info.value.key == "t"


def test_run_without_arguments_runs_the_t_end_of_the_build(system: System) -> None:
    assert ramp().build(Ts, t_end=0.0025).run(progress=False).samples == 3
    with pytest.raises(BuildError, match="this system has no t_end") as info:
        system.run(progress=False)
    assert info.value.key == "t_end"


def test_run_refuses_both_t_end_and_samples(system: System) -> None:
    with pytest.raises(BuildError, match="not both") as info:
        system.run(t_end=0.01, samples=5, progress=False)
    assert info.value.key == "samples"


def test_measure_refuses_a_spec_without_t_end_or_with_too_many_samples(spec: Spec) -> None:
    """Before building: a spec whose diagram would not build still fails on sim.t_end."""
    broken = spec.with_overrides(["blocks.g.type=nope"])
    with pytest.raises(BuildError, match="missing: the run length") as info:
        measure(broken, study_settings(broken))
    assert info.value.key == "sim.t_end"
    huge = broken.with_overrides(["sim.t_end=1e300"])
    with pytest.raises(BuildError, match="counted exactly") as info:
        measure(huge, study_settings(huge))
    assert info.value.key == "sim.t_end"


TIME = st.floats(min_value=0.0, max_value=0.1, exclude_min=True)


@settings(max_examples=200, deadline=None)
@given(t=TIME, earlier=TIME)
def test_run_and_advance_to_agree_and_keep_to_the_rule(
    system: System, t: float, earlier: float
) -> None:
    """For any t: run(t_end=t), advance_to(t) (also after advance_to(earlier)) and samples_for
    give the same count c, with (c - 1) Ts < t <= c Ts up to the relative 1e-9."""
    count = system.samples_for(t)
    assert (count - 1) * Ts < t * (1 + 1e-9) and t * (1 - 1e-9) <= count * Ts
    assert system.run(t_end=t, progress=False).samples == count
    assert advanced_to(system, t) == count
    sim = system.simulator()
    sim.advance_to(earlier)
    sim.advance_to(t)
    assert sim.k == max(count, system.samples_for(earlier))


@pytest.mark.parametrize("key", ["Ts", "t_end"])
def test_an_integer_beyond_any_float_is_refused_naming_its_key(key):
    """From Python a spec can hold any int (a file is bounded to 64 bits): no OverflowError."""
    sim = {"Ts": 1e-3, "t_end": 1.0, key: 10**400}
    with pytest.raises(BuildError, match=f"^sim.{key}: must be a positive number of seconds"):
        Spec({"sim": sim, "blocks": {}}).build(mode="python")
