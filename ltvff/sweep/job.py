"""A sweep end to end: check the plan against the spec, compile once, skip what a previous
attempt finished, run the rest on an executor, record each row as it arrives, rank, plot."""

from __future__ import annotations

import contextlib
import json
import math
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from blocks import BuildError, Spec

from .executors import Executor, Processes
from .keys import key_problem, numeric_key, value_problem
from .plan import PlannedRun, RandomAxis, SweepPlan
from .progress import SweepProgress
from .store import SweepStore, spec_digest
from .worker import OUTCOME_COLUMNS, SweepBase

BEST = 5
STUDY_NEEDED = (
    "a sweep measures the [study] error signal and the spec has none: add a [study] table "
    "(error = 'err.y', and scan_interval = [t0, t1] or setpoint = 'NAME')"
)
RESULTS_FOLDER = "results"
BEST_SPEC = "best.toml"  # `ltvff run` of it repeats the best run, with its recording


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


def _bases(base: SweepBase, plan: SweepPlan) -> dict[str | None, Spec]:
    """The spec of each variant the plan runs (the spec itself when none)."""
    return {name: base.variant(name) for name in plan.variants or (None,)}


def check_plan(bases: Mapping[str | None, Spec], plan: SweepPlan) -> None:
    """Every swept key settable, and every grid value and random bound accepted by its block,
    in at least one of the swept specs; [study] present. Refused before anything runs."""
    if any("study" not in spec.data for spec in bases.values()):
        raise BuildError(STUDY_NEEDED, "study")
    settable: dict[str, list[Spec]] = {}
    for key in plan.keys:
        problems = {name: key_problem(spec, key) for name, spec in bases.items()}
        settable[key] = [bases[name] for name, problem in problems.items() if problem is None]
        if not settable[key]:
            raise BuildError(str(next(iter(problems.values()))), key)
    tried = [(a.key, v) for a in plan.grid for v in a.values]
    tried += [(a.key, _bound(a, v)) for a in plan.random for v in (a.low, a.high)]
    for key, value in tried:
        refusals = [value_problem(base, key, value) for base in settable[key]]
        if all(refusals):
            raise BuildError(f"{value!r} is refused: {refusals[0]}", key)


def _bound(axis: RandomAxis, value: float) -> float | int:
    return int(value) if axis.integer else value


def _warm(
    base: SweepBase,
    bases: Mapping[str | None, Spec],
    plan: SweepPlan,
    runs: Sequence[PlannedRun],
) -> None:
    """Build here one run of each variant and each combination of structural values (block
    types, integers, choices), so that every loop is compiled once, before the workers start
    (local workers are forked from this process; Dask workers find it in the disk cache)."""
    structural = {
        variant: [key for key in plan.keys if not numeric_key(spec, key)]
        for variant, spec in bases.items()
    }
    first: dict[tuple[Any, ...], PlannedRun] = {}
    for run in runs:
        shape = tuple(json.dumps(run.values[key]) for key in structural[run.variant])
        first.setdefault((run.variant, *shape), run)
    for run in first.values():
        with contextlib.suppress(Exception):  # it fails again in its worker, with its row
            base.spec_for(run).build(base.mode)


def run_sweep(
    spec: Spec,
    plan: SweepPlan,
    out: str | Path,
    executor: Executor | None = None,
    mode: str = "compiled",
    progress: bool | None = None,
    report: Callable[[str], None] = print,
    save_results: bool = False,
) -> SweepResult:
    """Run every planned run not already finished in `out`; rows written as they arrive.
    save_results: each run's results.npz in out/results/KEY.npz (a remote Dask cluster must
    see the same folder)."""
    started = time.perf_counter()
    saved = Path(out).resolve() / RESULTS_FOLDER if save_results else None
    base = SweepBase(spec, mode, saved)
    bases = _bases(base, plan)
    check_plan(bases, plan)
    executor = executor or Processes()
    store = SweepStore(Path(out), columns(plan, save_results))
    finished = store.open(
        {
            "scenario": spec.name,
            "source": spec.source,
            "mode": mode,
            "spec_digest": spec_digest(spec.data, mode),
            "plan": plan.describe(),
            "spec": spec.data,
        },
        {run.key: run.index for run in plan.runs},
    )
    todo = [run for run in plan.runs if run.key not in finished]
    resumed = len(plan.runs) - len(todo)
    if resumed:
        report(f"{resumed} of {len(plan.runs)} runs already finished in {out}: skipped")
    _warm(base, bases, plan, todo)
    meter = SweepProgress(len(todo), enabled=progress)
    try:
        if todo:
            for row in executor.run(base, todo):
                store.add(row)
                meter.update(row)
    finally:
        meter.finish()
        store.close()
    rows = store.sorted_rows()
    files = store.files()
    result = SweepResult(
        plan, rows, store.out, files, resumed, time.perf_counter() - started, executor.workers
    )
    from .figures import save_sweep_figure

    figure = save_sweep_figure(result)
    if figure is not None:
        result.files.append(figure)
    best = _write_best(base, plan, result)
    if best is not None:
        result.files.append(best)
    report(summary(result))
    return result


def _write_best(base: SweepBase, plan: SweepPlan, result: SweepResult) -> Path | None:
    """best.toml: the spec of the best run, without its [sweep], for `ltvff run`."""
    best = result.best(1)
    if not best:
        return None
    run = next(run for run in plan.runs if run.key == best[0]["key"])
    spec = base.spec_for(run)
    spec.data.pop("sweep", None)
    return spec.write(result.out / BEST_SPEC)


def _values_text(row: dict[str, Any], plan: SweepPlan) -> str:
    shown = [f"variant={row['variant']}"] if plan.variants else []
    shown += [f"{key}={_short(row[key])}" for key in plan.keys]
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
