"""A sweep end to end: check the plan against the spec, compile once, skip what a previous
attempt finished, run the rest on an executor, record each row as it arrives, rank, plot."""

from __future__ import annotations

import contextlib
import math
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from blocks import BuildError, LtvffError, Spec
from blocks.system import versions
from ltvff.drawing import Drawer
from ltvff.metrics import METRIC_KEYS, METRIC_UNIT
from ltvff.outputs import claim_folder, named, write_spec
from ltvff.overrides import key_problem, override_lines, override_notes, refusals_text
from ltvff.settings import study_settings
from ltvff.study import check_study
from ltvff.variants import Variant, refuse_untaken

from .compose import sweep_plan
from .executors import Executor, Processes
from .figure_plan import axis_units, sweep_figure_task
from .keys import loop_signature, numeric_key, value_problem
from .plan import SWEEP_KEYS, PlannedRun, RandomAxis, SweepPlan
from .progress import SweepProgress
from .store import SweepStore, spec_digest
from .worker import OUTCOME_COLUMNS, TIMING_COLUMNS, SweepBase

BEST = 5
STUDY_NEEDED = (
    "a sweep measures the [study] error signal and the spec has none: add a [study] table "
    "(error = 'err.y', and scan_interval = [t0, t1] or setpoint = 'NAME')"
)
RESULTS_FOLDER = "results"
BEST_SPEC = "best.toml"  # `ltvff run` of it repeats the best run, with its recording
UNITS = {
    **dict.fromkeys(METRIC_KEYS, METRIC_UNIT),
    **dict.fromkeys(TIMING_COLUMNS, "s"),
}  # runs.csv's


@dataclass
class SweepResult:
    """The rows of a sweep (plan order), where they were written, and how fast it went."""

    plan: SweepPlan
    rows: list[dict[str, Any]]
    out: Path
    files: list[Path] = field(default_factory=list)
    resumed: int = 0
    elapsed_s: float = 0.0
    workers: int = 1

    def column(self, name: str) -> np.ndarray:
        """One column over every row (NaN where a failed run has no metric)."""
        if self.rows and name not in self.rows[0]:
            raise KeyError(f"no column {name!r}; columns: {', '.join(self.rows[0])}")
        return np.array([row.get(name) for row in self.rows])

    def best(self, n: int = BEST, metric: str | None = None) -> list[dict[str, Any]]:
        """The n finished runs with the smallest metric (default: the plan's)."""
        metric = metric or self.plan.metric
        done = [row for row in self.rows if row["status"] == "ok" and math.isfinite(row[metric])]
        return sorted(done, key=lambda row: row[metric])[:n]

    def counts(self) -> dict[str, int]:
        """Rows per status."""
        return dict(Counter(row["status"] for row in self.rows))


def columns(plan: SweepPlan, saved: bool = False) -> list[str]:
    """The table's columns: identity, swept values, outcome, metrics, timing (and the file of
    each run's results when they are saved)."""
    head = ["run", "key"] + (["variant"] if plan.variants else [])
    return head + list(plan.keys) + list(OUTCOME_COLUMNS) + (["results"] if saved else [])


def _swept(base: SweepBase, plan: SweepPlan) -> dict[str | None, Variant]:
    """The variants the plan runs (the spec itself when none)."""
    return {name: base.variant(name) for name in plan.variants or (None,)}


def _untaken(
    bases: Mapping[str | None, Spec], plan: SweepPlan
) -> dict[str | None, tuple[str, ...]]:
    """The swept keys each spec does not take; a key that none of them takes is refused,
    saying why each refuses it."""
    problems = {
        name: {key: key_problem(spec, key) for key in plan.keys} for name, spec in bases.items()
    }
    for key in plan.keys:
        if all(found[key] for found in problems.values()):
            raise BuildError(
                refusals_text({n: str(found[key]) for n, found in problems.items()}), key
            )
    return {name: tuple(k for k, why in found.items() if why) for name, found in problems.items()}


def check_plan(bases: Mapping[str | None, Spec], plan: SweepPlan) -> SweepPlan:
    """The plan fitted to the specs it runs (a spec whose blocks do not declare a swept key
    runs once over it, as the reference) and checked before anything runs: [study] present,
    every swept key taken by one spec at least, every grid value and random bound accepted by
    every spec that takes its key."""
    if any("study" not in spec.data for spec in bases.values()):
        raise BuildError(STUDY_NEEDED, "study")
    untaken = _untaken(bases, plan)
    tried = [(a.key, v) for a in plan.grid for v in a.values]
    tried += [(a.key, _bound(a, v)) for a in plan.random for v in (a.low, a.high)]
    for key, value in tried:
        for name, spec in bases.items():
            why = None if key in untaken[name] else value_problem(spec, key, value)
            if why is not None:
                by = "" if name is None else f" by variant {name}"
                raise BuildError(f"{value!r} is refused{by}: {why}", key)
    return replace(plan, untaken={name: keys for name, keys in untaken.items() if keys})


def _check_overrides(
    overrides: Sequence[tuple[str, Any]], found: Mapping[str | None, Variant], plan: SweepPlan
) -> None:
    """Every --set value of a block parameter accepted by its block in each variant that takes
    it and whose runs do not all set it (value_problem: its kind, shape and bounds), as
    `ltvff run` refuses it: a value its block refuses would fail every run. A --set of a key
    that every run sets is refused: the plan's values would replace it in every run."""
    for key, value in overrides:
        if plan.runs and all(key in run.values for run in plan.runs):
            raise BuildError(
                f"every run of the sweep sets it (the plan sweeps it), so --set {key}="
                f"{value!r} would never be used: drop that --set, or the axis",
                key,
            )
        for name, variant in found.items():
            if key in variant.not_applied or key in plan.taken(name):
                continue
            why = value_problem(variant.spec, key, value)
            if why is not None:
                by = "" if name is None else f"refused by variant {name}: "
                raise BuildError(f"{by}{why}", key)


def _check_study(base: SweepBase, plan: SweepPlan) -> None:
    """The study of each variant's first run checked on a build that does not compile (its
    scanning interval and window, the signals it reads logged): a mistake there would fail
    every run. A run whose values its blocks refuse is left to fail in its row."""
    first: dict[str | None, PlannedRun] = {}
    for run in plan.runs:
        first.setdefault(run.variant, run)
    for name, run in first.items():
        spec = base.spec_for(run)
        try:
            system = spec.build(mode="python")
        except LtvffError:
            continue
        try:
            check_study(study_settings(spec), system)
        except LtvffError as exc:
            raise base.variant(name).error(exc) from None


def fitted_plan(base: SweepBase, plan: SweepPlan) -> SweepPlan:
    """The plan fitted to the variants it runs and checked as far as it can be before a run,
    for `ltvff sweep` and `ltvff check` alike: the --set keys (the rule of
    ltvff.variants.variants, over the swept variants) and values (_check_overrides), the swept
    keys and values (check_plan), and each variant's study (_check_study)."""
    found = _swept(base, plan)
    refuse_untaken(base.spec.overrides, found)
    fitted = check_plan({name: variant.spec for name, variant in found.items()}, plan)
    _check_overrides(base.spec.overrides, found, fitted)
    _check_study(base, fitted)
    return fitted


def _bound(axis: RandomAxis, value: float) -> float | int:
    return int(value) if axis.integer else value


def warm(base: SweepBase, plan: SweepPlan, runs: Sequence[PlannedRun]) -> None:
    """Build here one run of each variant and each combination of what decides its loop (the
    values of structural keys, the shapes of numeric ones: loop_signature), so that every loop
    is compiled once, before the workers start (local workers are forked from this process,
    with these systems to set the numbers of their runs in; Dask workers find the loops in the
    disk cache)."""
    numeric = {
        variant: {k: numeric_key(base.variant(variant).spec, k) for k in plan.taken(variant)}
        for variant in plan.variants or (None,)
    }
    first: dict[tuple[Any, ...], PlannedRun] = {}
    for run in runs:
        taken = numeric[run.variant]
        values = {key: value for key, value in run.values.items() if key in taken}
        first.setdefault((run.variant, *loop_signature(values, taken)), run)
    for run in first.values():
        with contextlib.suppress(Exception):  # it fails again in its worker, with its row
            spec = base.spec_for(run)
            base.system_for(run, spec)
            # and its numbers set once (System.with_values): what a worker's first run would
            # find out (the build's warnings of the blocks bound again, the checks' tables)
            # is found here once, not in every worker (10-30 ms each)
            base.system_for(run, spec)


def run_sweep(
    spec: Spec,
    plan: SweepPlan,
    out: str | Path,
    executor: Executor | None = None,
    mode: str = "compiled",
    progress: bool | None = None,
    report: Callable[[str], None] = print,
    save_results: bool = False,
    force: bool = False,
) -> SweepResult:
    """Run every planned run not already finished in `out`; rows written as they arrive.
    `out` is checked first (claim_folder: a folder of another spec is refused, unless `force`,
    which starts it afresh); spec.toml is the spec with this plan as its [sweep].
    save_results: each run's results.npz in out/results/KEY.npz (a remote Dask cluster must
    see the same folder). Its figure is drawn by a Drawer's worker, warmed up during the runs."""
    with Drawer(ahead=False) as drawer:  # its worker warms up during the runs
        started = time.perf_counter()
        saved = Path(out).resolve() / RESULTS_FOLDER if save_results else None
        base = SweepBase(spec, mode, saved)
        plan = fitted_plan(base, plan)
        swept = _swept(base, plan)
        notes = override_notes(spec.overrides, swept)
        for line in override_lines(note for note in notes if note["not_applied"]):
            report(line)
        executor = executor or Processes()
        resolved = _resolved(spec, plan)
        claim_folder(Path(out), resolved, "sweep", force, ignored=("sweep",))
        store = SweepStore(Path(out), columns(plan, save_results))
        finished = store.open(
            {
                "scenario": spec.name,
                "source": spec.source,
                "mode": mode,
                "spec_digest": spec_digest(spec.data, mode),
                "plan": plan.describe(),
                "overrides": notes,
                "units": UNITS,
                "versions": versions(),
                "spec": spec.data,
            },
            {run.key: run.index for run in plan.runs},
            fresh=force,
        )
        write_spec(Path(out), resolved, "sweep")
        todo = [run for run in plan.runs if run.key not in finished]
        resumed = len(plan.runs) - len(todo)
        if resumed:
            report(f"{resumed} of {len(plan.runs)} runs already finished in {out}: skipped")
        warm(base, plan, todo)
        meter = SweepProgress(len(todo), enabled=progress)
        try:
            if todo:
                for row in executor.run(base, todo):
                    store.add(row)
                    meter.update(row)
            elapsed = time.perf_counter() - started
            rows = store.sorted_rows()
            result = SweepResult(plan, rows, store.out, [], resumed, elapsed, executor.workers)
            units = axis_units((v.spec for v in swept.values()), plan.keys)
            task = sweep_figure_task(result, units)
            drawer.submit([] if task is None else [task])  # drawn while the tables are written
        finally:
            meter.finish()
            store.close()
        result.files = store.files()
        best = _write_best(base, plan, result)
        if best is None:  # a previous sweep's best is not this one's
            (result.out / BEST_SPEC).unlink(missing_ok=True)
        result.files += drawer.drawn() + ([] if best is None else [best])
        report(summary(result))
        return result


def _plan_table(plan: SweepPlan) -> dict[str, Any]:
    """The plan as a [sweep] table, which sweep_plan reads back as the same plan."""
    described = plan.describe()
    return {key: described[key] for key in SWEEP_KEYS if described[key] not in (None, [], {})}


def _resolved(spec: Spec, plan: SweepPlan) -> Spec:
    """The spec.toml of a sweep: the spec (--set applied) named for its folder, with the plan
    as its [sweep], so that `ltvff sweep spec.toml` runs this sweep again."""
    resolved = named(spec, spec.name, "sim.name")
    resolved.data["sweep"] = _plan_table(plan)
    return resolved


def _write_best(base: SweepBase, plan: SweepPlan, result: SweepResult) -> Path | None:
    """best.toml: the spec of the best run, without its [sweep], for `ltvff run`; named
    <scenario>_best, so that its run writes out/<scenario>_best, not over out/<scenario>."""
    best = result.best(1)
    if not best:
        return None
    run = next(run for run in plan.runs if run.key == best[0]["key"])
    spec = base.spec_for(run)
    spec.data.pop("sweep", None)
    return named(spec, best_name(spec), "sim.name").write(result.out / BEST_SPEC)


def best_name(spec: Spec) -> str:
    """The name best.toml gives its spec: <scenario>_best."""
    return f"{spec.name}_best"


def _values_text(row: dict[str, Any], plan: SweepPlan) -> str:
    shown = [f"variant={row['variant']}"] if plan.variants else []
    shown += [f"{key}={_short(row[key])}" for key in plan.keys if row.get(key) is not None]
    return ", ".join(shown)


def _short(value: Any) -> str:
    return f"{value:.6g}" if isinstance(value, float) else str(value)


def summary(result: SweepResult, n: int = BEST) -> str:
    """Counts, speed, the best runs and the first failures, as printed by `ltvff sweep`."""
    counts = result.counts()
    ran = len(result.rows) - result.resumed
    lines = [
        f"{len(result.rows)} runs ({', '.join(f'{v} {k}' for k, v in counts.items())}); "
        f"{ran} ran in {result.elapsed_s:.1f} s on {result.workers} "
        f"worker{'s' if result.workers != 1 else ''} "
        f"({ran / max(result.elapsed_s, 1e-9):.1f} runs/s)"
    ]
    metric = result.plan.metric
    best = result.best(n)
    if best:
        lines.append(f"best {len(best)} by {metric}:")
        lines += [
            f"  {i}. {row[metric] * 1e9:.4g} nm  run {row['run']}: {_values_text(row, result.plan)}"
            for i, row in enumerate(best, 1)
        ]
    failures = [row for row in result.rows if row["status"] != "ok"]
    for row in failures[:3]:
        lines.append(
            f"  run {row['run']} {row['status']} ({_values_text(row, result.plan)}): {row['error']}"
        )
    if len(failures) > 3:
        lines.append(f"  ... {len(failures) - 3} more not ok: see the error column")
    lines.append("wrote " + ", ".join(str(path) for path in result.files))
    if best:
        lines.append(f"the best run again, recorded: ltvff run {result.out / BEST_SPEC}")
    return "\n".join(lines)


def check_sweep(spec: Spec) -> str:
    """What `ltvff check` checks of a spec's [sweep]: its plan, fitted and checked as a sweep
    does before its first run (fitted_plan), without compiling; a line saying what runs."""
    plan = fitted_plan(SweepBase(spec, "python"), sweep_plan(spec))
    references = [
        f"{variant} is the reference over {', '.join(keys)} (not declared by its blocks)"
        for variant, keys in plan.untaken.items()
    ]
    return "; ".join([f"sweep: {len(plan.runs)} runs checked", *references])
