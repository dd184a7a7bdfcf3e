"""What a sweep runs: grid and random axes over dotted spec keys, times variants, as a list of
runs each named by a stable key (so a restarted sweep knows what it has done).

    --grid blocks.ff.omega_s=1500,2000,2500     values are TOML values (strings may go bare)
    --grid blocks.ff.advance=0:1e-4:5           LO:HI:N evenly spaced, LO:HI:N:log log-spaced
    --grid blocks.plant.n_modes=2:10:9          (integers when LO, HI and the steps are whole)
    --random blocks.plant.E=1.8e10:2.2e10       uniform in [LO, HI]; LO:HI:log log-uniform;
                                                LO:HI:int integers in [LO, HI]

The runs are variants x grid points x random draws; the same draws serve every grid point and
variant (common random numbers: differences between them are not sampling noise).

A variant whose blocks do not declare a swept key runs once over that key, as the reference:
over the grid points and draws of the keys it takes only (one run if it takes none), its rows
without a value for the others (empty in the tables; a horizontal line in the figure). A key
that no swept variant declares, and a value refused by any variant that takes its key, are
errors before anything runs. The plan learns what each variant takes from the specs
(`job.check_plan`); the same run always has the same key, so a restarted sweep skips it.

In a spec file:

    [sweep]
    grid = { "blocks.ff.omega_s" = [1500.0, 2000.0] }
    random = { "blocks.plant.E" = [1.8e10, 2.2e10] }   # or [LO, HI, "log"], [LO, HI, "int"]
    samples = 20
    seed = 0
    variants = true            # or a list of variant names
    metric = "scan_max_abs_e"  # what the best runs are ranked by
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from blocks import BuildError
from blocks.spec import parse_assignment
from ltvff.metrics import METRIC_KEYS

DEFAULT_METRIC = "scan_max_abs_e"
MAX_RUNS = 10**6  # a plan is held in memory, with a key per run
SWEEP_KEYS = ("grid", "random", "samples", "seed", "variants", "metric")
_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_RANGE = re.compile(rf"^({_NUMBER}):({_NUMBER}):(\d+)(?::(log))?$")
_INTERVAL = re.compile(rf"^({_NUMBER}):({_NUMBER})(?::(log|int))?$")
DISTRIBUTIONS = ("linear", "log", "int")


@dataclass(frozen=True)
class GridAxis:
    """A spec key and the values it takes, one run each."""

    key: str
    values: tuple[Any, ...]


@dataclass(frozen=True)
class RandomAxis:
    """A spec key drawn from [low, high]: uniform, log-uniform, or integers."""

    key: str
    low: float
    high: float
    log: bool = False
    integer: bool = False

    def draw(self, rng: np.random.Generator, n: int) -> list[Any]:
        """n values from this axis's distribution."""
        if self.integer:
            return [int(v) for v in rng.integers(int(self.low), int(self.high), n, endpoint=True)]
        if self.log:
            return [float(v) for v in np.exp(rng.uniform(np.log(self.low), np.log(self.high), n))]
        return [float(v) for v in rng.uniform(self.low, self.high, n)]


@dataclass(frozen=True)
class PlannedRun:
    """One run of a sweep: its position, its key, its variant, the values it sets, and the
    swept keys its variant does not take (its row has no value there)."""

    index: int
    variant: str | None
    values: Mapping[str, Any]
    key: str = ""
    unset: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "key", run_key(self.variant, self.values))


@dataclass(frozen=True)
class SweepPlan:
    """The axes of a sweep and every run they make; `untaken`: the swept keys each variant
    does not take (it runs once over them, as the reference)."""

    grid: tuple[GridAxis, ...] = ()
    random: tuple[RandomAxis, ...] = ()
    samples: int = 0
    seed: int = 0
    variants: tuple[str, ...] = ()
    metric: str = DEFAULT_METRIC
    untaken: Mapping[str | None, tuple[str, ...]] = field(default_factory=dict)
    runs: tuple[PlannedRun, ...] = field(default=(), init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "runs", tuple(self._make_runs()))

    @property
    def keys(self) -> tuple[str, ...]:
        """The swept spec keys, grid first."""
        return tuple(a.key for a in self.grid) + tuple(a.key for a in self.random)

    def taken(self, variant: str | None) -> tuple[str, ...]:
        """The swept keys `variant` takes, grid first."""
        return tuple(key for key in self.keys if key not in self.untaken.get(variant, ()))

    def _draws(self) -> list[dict[str, Any]]:
        """The random draws, one dict per sample ([{}] without random axes)."""
        if not self.random:
            return [{}]
        rng = np.random.default_rng(self.seed)
        columns = {axis.key: axis.draw(rng, self.samples) for axis in self.random}
        return [{k: column[i] for k, column in columns.items()} for i in range(self.samples)]

    def _make_runs(self) -> Iterable[PlannedRun]:
        """Per variant, its grid points times the draws, over the keys it takes only; a run
        that repeats one already planned (equal integer draws) is left out."""
        draws = self._draws()
        planned: set[str] = set()
        for variant in self.variants or (None,):
            taken = self.taken(variant)
            unset = tuple(key for key in self.keys if key not in taken)
            axes = [axis for axis in self.grid if axis.key in taken]
            for point in itertools.product(*(axis.values for axis in axes)):
                values = dict(zip((axis.key for axis in axes), point, strict=True))
                for draw in draws:
                    drawn = {k: v for k, v in draw.items() if k in taken}
                    run = PlannedRun(len(planned), variant, {**values, **drawn}, unset=unset)
                    if run.key not in planned:
                        planned.add(run.key)
                        yield run

    def describe(self) -> dict[str, Any]:
        """The plan as plain data, for sweep.json."""
        return {
            "grid": {axis.key: list(axis.values) for axis in self.grid},
            "random": {
                axis.key: [axis.low, axis.high, _distribution(axis)] for axis in self.random
            },
            "samples": self.samples,
            "seed": self.seed,
            "variants": list(self.variants),
            "untaken": {str(variant): list(keys) for variant, keys in self.untaken.items()},
            "metric": self.metric,
            "runs": len(self.runs),
        }


def _distribution(axis: RandomAxis) -> str:
    """The distribution of a random axis, as a [sweep] table names it."""
    return "int" if axis.integer else "log" if axis.log else "linear"


def run_key(variant: str | None, values: Mapping[str, Any]) -> str:
    """A stable name of a run from what it changes (the same run always gets the same key)."""
    text = json.dumps({"variant": variant, "set": dict(values)}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _split_assignment(text: str, option: str) -> tuple[str, str]:
    key, sep, raw = text.partition("=")
    key, raw = key.strip(), raw.strip()
    if not sep or not key or not raw or any(not part for part in key.split(".")):
        raise BuildError(f"must read KEY=VALUES with a dotted spec KEY, got {text!r}", option)
    return key, raw


def parse_grid(text: str) -> GridAxis:
    """'KEY=V1,V2,...' (TOML values) or 'KEY=LO:HI:N[:log]' as a grid axis."""
    key, raw = _split_assignment(text, "--grid")
    spaced = _RANGE.match(raw)
    if spaced:
        low, high, n, log = float(spaced[1]), float(spaced[2]), int(spaced[3]), bool(spaced[4])
        values = _spaced(key, low, high, n, log)
        whole = all(re.fullmatch(r"[-+]?\d+", spaced[i]) for i in (1, 2))
        if whole and not log and all(v.is_integer() for v in values):
            return GridAxis(key, tuple(int(v) for v in values))  # 2:6:5 is 2, 3, 4, 5, 6
        return GridAxis(key, tuple(values))
    try:
        values = tomllib.loads(f"v = [{raw}]")["v"]
    except tomllib.TOMLDecodeError:  # bare strings among them: each value on its own
        values = [parse_assignment(f"{key}={part}")[1] for part in raw.split(",")]
    return grid_axis(key, values, "--grid")


def _spaced(key: str, low: float, high: float, n: int, log: bool) -> list[float]:
    if n < 1 or (log and not (low > 0 and high > 0)):
        raise BuildError(
            f"LO:HI:N needs N >= 1 (and LO, HI > 0 for :log), got {low:g}:{high:g}:{n}",
            f"--grid {key}",
        )
    if n > MAX_RUNS:  # refused before the values are made: 1e9 of them fill the memory
        raise BuildError(
            f"{n} grid values is beyond a sweep's limit of {MAX_RUNS} runs", f"--grid {key}"
        )
    values = np.geomspace(low, high, n) if log else np.linspace(low, high, n)
    return [float(v) for v in values]


def grid_axis(key: str, values: Sequence[Any], where: str) -> GridAxis:
    """A grid axis from a list of values, checked non-empty and without repeats."""
    if not isinstance(values, list | tuple) or not values or any(v == "" for v in values):
        raise BuildError(f"a grid needs one or more values, got {values!r}", f"{where} {key}")
    texts = [json.dumps(v, sort_keys=True) for v in values]
    if len(set(texts)) != len(texts):
        raise BuildError(f"repeated values in {values!r}", f"{where} {key}")
    return GridAxis(key, tuple(values))


def parse_random(text: str) -> RandomAxis:
    """'KEY=LO:HI', 'KEY=LO:HI:log' or 'KEY=LO:HI:int' as a random axis."""
    key, raw = _split_assignment(text, "--random")
    found = _INTERVAL.match(raw)
    if not found:
        raise BuildError(
            f"must read KEY=LO:HI, KEY=LO:HI:log or KEY=LO:HI:int, got {text!r}", "--random"
        )
    return random_axis(key, [float(found[1]), float(found[2])], found[3] or "linear", "--random")


def random_axis(key: str, bounds: Sequence[Any], distribution: str, where: str) -> RandomAxis:
    """A random axis over [LO, HI], checked: finite, LO < HI, positive for log, whole for int."""
    low, high = (float(b) for b in bounds)
    log, integer = distribution == "log", distribution == "int"
    if not (math.isfinite(low) and math.isfinite(high) and low < high) or (log and low <= 0):
        raise BuildError(
            f"needs finite LO < HI (LO > 0 for log), got [{low:g}, {high:g}]", f"{where} {key}"
        )
    if integer and not (low.is_integer() and high.is_integer()):
        raise BuildError(
            f"int draws need whole LO and HI, got [{low:g}, {high:g}]", f"{where} {key}"
        )
    return RandomAxis(key, low, high, log, integer)


def _unique_keys(axes: Sequence[GridAxis | RandomAxis]) -> None:
    keys = [axis.key for axis in axes]
    for key in keys:
        if keys.count(key) > 1:
            raise BuildError("swept twice: give each key one --grid or --random", key)


def check_samples(samples: Any, seed: Any, random: Sequence[RandomAxis], where: str) -> None:
    """samples a positive integer when there are random axes; seed an integer."""
    for name, value in (("samples", samples), ("seed", seed)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, int)):
            raise BuildError(f"must be an integer, got {value!r}", f"{where}{name}")
    if random and (samples is None or samples < 1):
        raise BuildError("random axes need a number of samples >= 1", f"{where}samples")
    if seed is not None and seed < 0:
        raise BuildError(f"must be >= 0, got {seed}", f"{where}seed")


def check_metric(metric: Any, where: str) -> str:
    """One of the study's metric names."""
    if metric not in METRIC_KEYS:
        raise BuildError(f"must be one of {', '.join(METRIC_KEYS)}, got {metric!r}", where)
    return str(metric)


def make_plan(
    grid: Sequence[GridAxis],
    random: Sequence[RandomAxis] = (),
    samples: int | None = None,
    seed: int | None = None,
    variants: Sequence[str] = (),
    metric: str = DEFAULT_METRIC,
) -> SweepPlan:
    """A checked plan; at least one axis or more than one variant."""
    _unique_keys([*grid, *random])
    check_samples(samples, seed, random, "--")
    if not grid and not random and not variants:
        raise BuildError("nothing to sweep: give --grid, --random or --variants", "sweep")
    count = math.prod(len(a.values) for a in grid) * max(len(variants), 1)
    count *= int(samples or 1) if random else 1
    if count > MAX_RUNS:
        raise BuildError(
            f"{count} runs is beyond a sweep's limit of {MAX_RUNS}: split it into several",
            "sweep",
        )
    return SweepPlan(
        grid=tuple(grid),
        random=tuple(random),
        samples=int(samples or 0) if random else 0,
        seed=int(seed or 0),
        variants=tuple(variants),
        metric=check_metric(metric, "--metric"),
    )


def declared_sweep(table: Any) -> dict[str, Any]:
    """The [sweep] table of a spec as make_plan's arguments (variants as given: bool or list)."""
    if not isinstance(table, dict):
        raise BuildError("must be a table", "sweep")
    for key in table:
        if key not in SWEEP_KEYS:
            raise BuildError(f"unknown key; valid: {', '.join(SWEEP_KEYS)}", f"sweep.{key}")
    grid_table = table.get("grid", {})
    random_table = table.get("random", {})
    for name, value in (("grid", grid_table), ("random", random_table)):
        if not isinstance(value, dict):
            raise BuildError('must be a table of "dotted.key" = ...', f"sweep.{name}")
    grid = [grid_axis(k, v, "sweep.grid") for k, v in grid_table.items()]
    random = [_declared_random(k, v) for k, v in random_table.items()]
    check_samples(table.get("samples"), table.get("seed"), random, "sweep.")
    return {
        "grid": grid,
        "random": random,
        "samples": table.get("samples"),
        "seed": table.get("seed"),
        "variants": table.get("variants", False),
        "metric": check_metric(table.get("metric", DEFAULT_METRIC), "sweep.metric"),
    }


def _declared_random(key: str, value: Any) -> RandomAxis:
    where = f"sweep.random.{key}"
    numbers = (
        isinstance(value, list)
        and len(value) in (2, 3)
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value[:2])
    )
    if not numbers or (len(value) == 3 and value[2] not in DISTRIBUTIONS):
        raise BuildError(f'must be [LO, HI] or [LO, HI, "log" | "int"], got {value!r}', where)
    return random_axis(key, value[:2], value[2] if len(value) == 3 else "linear", "sweep.random")
