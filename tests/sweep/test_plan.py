"""Sweep plans: axis syntax, run counts and keys, random draws, the [sweep] table, errors."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from blocks import BuildError, Spec
from ltvff.sweep import declared_sweep, make_plan, parse_grid, parse_random
from ltvff.sweep.job import check_plan
from ltvff.sweep.plan import run_key


def test_grid_values_are_toml_values_or_bare_strings() -> None:
    assert parse_grid("blocks.ff.omega_s=1500, 2e3,2500.5").values == (1500, 2000.0, 2500.5)
    assert parse_grid("blocks.ff.k1_form=printed,corrected").values == ("printed", "corrected")
    assert parse_grid("a.b=abc,-5, 2.5").values == ("abc", -5, 2.5)  # each on its own
    assert parse_grid('blocks.x.f="m:f", "m:g"').values == ("m:f", "m:g")
    assert parse_grid("blocks.g.gain=[1.0, 2.0], [3.0, 4.0]").values == ([1.0, 2.0], [3.0, 4.0])


def test_grid_ranges_are_evenly_or_log_spaced() -> None:
    assert parse_grid("a.b=0:1e-4:5").values == tuple(np.linspace(0.0, 1e-4, 5))
    spaced = np.array(parse_grid("a.b=10:1000:3:log").values)
    np.testing.assert_allclose(spaced, [10.0, 100.0, 1000.0], rtol=1e-15)
    assert parse_grid("a.b=2:2:1").values == (2,)
    whole = parse_grid("a.b=2:6:5").values
    assert whole == (2, 3, 4, 5, 6) and all(type(v) is int for v in whole)  # stay integers
    assert parse_grid("a.b=2:6:3").values == (2, 4, 6)
    assert parse_grid("a.b=2:6:4").values == tuple(np.linspace(2.0, 6.0, 4))
    assert all(type(v) is float for v in parse_grid("a.b=2.0:6:5").values)


@pytest.mark.parametrize(
    ("text", "why"),
    [
        ("blocks.ff.omega_s", "KEY=VALUES"),
        ("=1,2", "KEY=VALUES"),
        ("blocks..x=1", "KEY=VALUES"),
        ("a.b=1,1", "repeated"),
        ("a.b=0:1:0", "N >= 1"),
        ("a.b=-1:1:3:log", "LO, HI > 0"),
    ],
)
def test_bad_grids_name_the_option(text: str, why: str) -> None:
    with pytest.raises(BuildError, match=why) as error:
        parse_grid(text)
    assert error.value.key is not None and error.value.key.startswith("--grid")


def test_random_axes_uniform_log_and_integer() -> None:
    uniform, log, integer = (
        parse_random("a.b=1e11:2e11"),
        parse_random("a.c=1e-3:1e1:log"),
        parse_random("a.d=3:9:int"),
    )
    assert (uniform.low, uniform.high, uniform.log, uniform.integer) == (1e11, 2e11, False, False)
    assert log.log and not log.integer
    assert integer.integer and (integer.low, integer.high) == (3, 9)
    assert not parse_random("a.e=0:1").integer  # whole bounds alone do not make integers
    rng = np.random.default_rng(1)
    drawn = np.array(log.draw(rng, 4000))
    assert drawn.min() >= 1e-3 and drawn.max() <= 1e1
    # log-uniform: each decade holds a quarter of the draws (binomial sd 0.7%)
    decades = np.histogram(np.log10(drawn), bins=[-3, -2, -1, 0, 1])[0] / drawn.size
    np.testing.assert_allclose(decades, 0.25, atol=0.03)
    whole = integer.draw(rng, 500)
    assert all(isinstance(v, int) for v in whole) and set(whole) == set(range(3, 10))


@pytest.mark.parametrize(
    "text", ["a.b=2:1", "a.b=1:2:x", "a.b=0:1:log", "a.b=inf:1", "a.b=1", "a.b=0.5:2:int"]
)
def test_bad_random_axes_name_the_option(text: str) -> None:
    with pytest.raises(BuildError) as error:
        parse_random(text)
    assert error.value.key is not None and error.value.key.startswith("--random")


def test_runs_are_variants_times_grid_times_draws_with_stable_keys() -> None:
    grid = [parse_grid("a.x=1,2,3"), parse_grid("a.y=p,q")]
    random = [parse_random("a.z=0:1")]
    plan = make_plan(grid, random, samples=4, seed=7, variants=["v1", "v2"])
    assert len(plan.runs) == 2 * 3 * 2 * 4
    assert [run.index for run in plan.runs] == list(range(48))
    assert len({run.key for run in plan.runs}) == 48
    again = make_plan(grid, random, samples=4, seed=7, variants=["v1", "v2"])
    assert [run.key for run in again.runs] == [run.key for run in plan.runs]
    other_seed = make_plan(grid, random, samples=4, seed=8, variants=["v1", "v2"])
    assert {run.key for run in other_seed.runs}.isdisjoint(run.key for run in plan.runs)
    first = plan.runs[0]
    assert first.key == run_key("v1", {"a.x": 1, "a.y": "p", "a.z": first.values["a.z"]})


def test_every_grid_point_and_variant_sees_the_same_draws() -> None:
    plan = make_plan(
        [parse_grid("a.x=1,2")], [parse_random("a.z=0:1")], samples=3, variants=["u", "v"]
    )
    draws: dict[tuple[str | None, int], list[float]] = {}
    for run in plan.runs:
        draws.setdefault((run.variant, run.values["a.x"]), []).append(run.values["a.z"])
    assert len({tuple(d) for d in draws.values()}) == 1
    assert len(set(next(iter(draws.values())))) == 3


def test_plans_need_something_to_sweep_and_samples_for_draws() -> None:
    with pytest.raises(BuildError, match="nothing to sweep"):
        make_plan([])
    with pytest.raises(BuildError, match="samples") as error:
        make_plan([], [parse_random("a.z=0:1")])
    assert error.value.key == "--samples"
    with pytest.raises(BuildError, match="beyond a sweep's limit"):
        make_plan([], [parse_random("a.z=0:1")], samples=10**7)
    with pytest.raises(BuildError, match="swept twice"):
        make_plan([parse_grid("a.x=1,2")], [parse_random("a.x=0:1")], samples=2)
    with pytest.raises(BuildError, match="scan_max_abs_e") as error:
        make_plan([parse_grid("a.x=1,2")], metric="rms")
    assert error.value.key == "--metric"


def test_declared_sweep_table() -> None:
    declared = declared_sweep(
        {
            "grid": {"blocks.ff.omega_s": [1500.0, 2000.0]},
            "random": {"blocks.plant.E": [1.9e11, 2.3e11], "blocks.ff.zeta_s": [0.1, 1, "log"]},
            "samples": 5,
            "seed": 3,
            "variants": ["snap_lti"],
            "metric": "scan_rms_e",
        }
    )
    plan = make_plan(**declared)
    assert (
        len(plan.runs) == 2 * 5 and plan.metric == "scan_rms_e" and plan.variants == ("snap_lti",)
    )
    assert plan.random[1].log and not plan.random[0].integer


@pytest.mark.parametrize(
    ("table", "key"),
    [
        ({"grids": {}}, "sweep.grids"),
        ({"grid": [1, 2]}, "sweep.grid"),
        ({"grid": {"a.b": []}}, "sweep.grid a.b"),
        ({"random": {"a.b": [1.0]}}, "sweep.random.a.b"),
        ({"random": {"a.b": [1.0, 2.0, "cubic"]}}, "sweep.random.a.b"),
        ({"random": {"a.b": [1.0, 2.0]}}, "sweep.samples"),
        ({"grid": {"a.b": [1]}, "seed": -1}, "sweep.seed"),
        ({"grid": {"a.b": [1]}, "samples": 2.5}, "sweep.samples"),
        ({"grid": {"a.b": [1]}, "metric": "max"}, "sweep.metric"),
    ],
)
def test_bad_declared_sweeps_name_the_key(table: dict, key: str) -> None:
    with pytest.raises(BuildError) as error:
        declared_sweep(table)
    assert error.value.key == key


def test_the_spec_sweep_with_the_callers_on_top() -> None:
    from ltvff.scenario import load_scenario
    from ltvff.sweep import sweep_plan

    spec = load_scenario()
    spec.data["sweep"] = {"grid": {"blocks.ff.zeta_s": [0.1, 0.2]}, "variants": True}
    declared = sweep_plan(spec)
    assert declared.keys == ("blocks.ff.zeta_s",) and len(declared.variants) == 8
    mine = sweep_plan(spec, [parse_grid("blocks.fb.crossover_hz=90,110,130")], variants=["acc"])
    assert mine.keys == ("blocks.fb.crossover_hz",) and mine.variants == ("acc",)
    assert len(mine.runs) == 3
    spec.data["sweep"]["variants"] = "all"
    with pytest.raises(BuildError) as error:
        sweep_plan(spec)
    assert error.value.key == "sweep.variants"


def test_a_variant_that_does_not_take_a_key_runs_once_over_it_with_the_same_keys() -> None:
    """Its runs cover the keys it takes only (the same draws); the other runs keep their keys."""
    grid, random = [parse_grid("a.x=1,2,3"), parse_grid("a.y=p,q")], [parse_random("a.z=0:1")]
    full = make_plan(grid, random, samples=4, variants=["ref", "v"])
    fitted = replace(full, untaken={"ref": ("a.x", "a.z")})
    ref = [run for run in fitted.runs if run.variant == "ref"]
    assert len(ref) == 2 and len(fitted.runs) == 2 + 3 * 2 * 4  # ref: one run per a.y value
    assert [run.values for run in ref] == [{"a.y": "p"}, {"a.y": "q"}]
    assert all(run.unset == ("a.x", "a.z") for run in ref)
    assert [run.index for run in fitted.runs] == list(range(26))
    kept = {run.key for run in full.runs if run.variant == "v"}
    assert {run.key for run in fitted.runs if run.variant == "v"} == kept  # resumable as before
    draws_only = replace(full, untaken={"ref": ("a.x", "a.y")})
    z = [run.values["a.z"] for run in draws_only.runs if run.variant == "ref"]
    assert z == [run.values["a.z"] for run in full.runs[:4]]  # the draws every variant sees
    assert draws_only.describe()["untaken"] == {"ref": ["a.x", "a.y"]}


def test_equal_integer_draws_are_one_run() -> None:
    plan = make_plan([], [parse_random("a.n=3:4:int")], samples=10, seed=1)
    assert sorted(run.values["a.n"] for run in plan.runs) == [3, 4]
    assert len({run.key for run in plan.runs}) == len(plan.runs)


def _spec(kind: str) -> Spec:
    """A spec holding one block b of type `kind` (and a [study], as a sweep needs)."""
    return Spec({"study": {}, "blocks": {"b": {"type": kind}}})


def test_check_plan_fits_the_plan_to_what_each_variant_takes() -> None:
    bases = {"gain": _spec("gain"), "saturation": _spec("saturation")}
    plan = make_plan([parse_grid("blocks.b.lower=-1,-2")], variants=["gain", "saturation"])
    fitted = check_plan(bases, plan)
    assert fitted.untaken == {"gain": ("blocks.b.lower",)}
    assert [(run.variant, dict(run.values)) for run in fitted.runs] == [
        ("gain", {}),
        ("saturation", {"blocks.b.lower": -1}),
        ("saturation", {"blocks.b.lower": -2}),
    ]


def test_a_value_refused_by_any_variant_that_takes_the_key_is_refused() -> None:
    """width = 5000 suits a saturation (<= 1e6) but not a gain (<= 4096)."""
    bases = {"saturation": _spec("saturation"), "gain": _spec("gain")}
    plan = make_plan([parse_grid("blocks.b.width=2,5000")], variants=["saturation", "gain"])
    with pytest.raises(
        BuildError, match="5000 is refused by variant gain: must be an integer >= 1 and <= 4096"
    ) as e:
        check_plan(bases, plan)
    assert e.value.key == "blocks.b.width"
    nobody = make_plan([parse_grid("blocks.b.nope=1,2")], variants=["saturation", "gain"])
    with pytest.raises(BuildError, match="no variant takes it: saturation: a saturation block"):
        check_plan(bases, nobody)
