"""One run of a sweep, wherever it executes: the spec with the run's values set, its system
made (the worker's system of the same structure with the run's numbers set, System.with_values,
or built), run and measured into one row. A run logs only the signals its study reads (unless
each run's results are saved): the outputs nothing else reads, such as the beam's shape, are
not computed."""

from __future__ import annotations

import math
import os
import socket
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from blocks import BuildError, LtvffError, SimulationError, Spec, System
from blocks.sampling import spec_samples
from blocks.spec import set_dotted
from ltvff.jobs import Outcome
from ltvff.metrics import METRIC_KEYS, error_metrics
from ltvff.settings import StudySettings, study_settings
from ltvff.study import logged, resolve_study, study_signals
from ltvff.variants import Variant, base_variant, variants

from .keys import loop_signature, numeric_key
from .plan import PlannedRun

TIMING_COLUMNS = ("build_s", "compile_s", "run_s", "total_s")


@dataclass
class SweepBase:
    """The spec a sweep varies, with its variants resolved once per worker and the systems
    the worker built, one per structure and signals logged (the numbers of each run are set in
    them), beside the system of each structure logging what its spec logs."""

    spec: Spec
    mode: str = "compiled"
    save_to: Path | None = None  # a folder for each run's results.npz, when wanted
    _variants: dict[str | None, Variant] = field(default_factory=dict, repr=False)
    _reusable: dict[tuple[Any, ...], tuple[dict[str, bool], dict[str, bool]]] = field(
        default_factory=dict, repr=False
    )
    _systems: dict[tuple[Any, ...], System] = field(default_factory=dict, repr=False)
    _as_specified: dict[tuple[Any, ...], System] = field(default_factory=dict, repr=False)
    _logs: dict[tuple[Any, ...], tuple[Any, ...]] = field(default_factory=dict, repr=False)

    def variant(self, name: str | None) -> Variant:
        """Variant `name` (None: the spec itself), overrides applied where it takes them;
        every variant is resolved at the first request, once per process."""
        if name not in self._variants:
            declared = variants(self.spec) if name is not None else {}
            self._variants.update({None: base_variant(self.spec), **declared})
        if name not in self._variants:
            known = ", ".join(v for v in self._variants if v is not None)
            raise BuildError(f"no variant {name!r}; declared: {known}", "--variant")
        return self._variants[name]

    def spec_for(self, run: PlannedRun) -> Spec:
        """The run's spec: its variant (or the base) with the run's values set (the tables on
        their way copied, the others shared with the variant's)."""
        base = self.variant(run.variant).spec
        data = dict(base.data)
        for key, value in run.values.items():
            _copy_along(data, key)
            set_dotted(data, key, value)
        overrides = (*base.overrides, *run.values.items())
        return Spec(data, base.source, base.extra_sections, overrides)

    def system_for(self, run: PlannedRun, spec: Spec) -> System:
        """The system of `spec`, the run's, logging what its study reads (measured_log): the
        worker's system of the same structure and log with the run's numbers set
        (System.with_values: no rebuild, no recompile), else built, and kept for the next runs
        of its structure."""
        numbers, structure = self._split(run)
        as_specified = self._as_specified.get(structure)
        if as_specified is not None:
            built = self._systems.get(self._measured_log(structure, spec, as_specified))
            if built is not None:
                try:
                    return built.with_values(numbers, spec.data)
                except LtvffError:
                    pass  # the build says what is wrong with these values, as it would anyway
        as_specified = spec.build(mode="python")  # checked and bound; its loop not compiled
        self._as_specified.setdefault(structure, as_specified)
        structure_and_log = self._measured_log(structure, spec, as_specified)
        system = as_specified.logging(structure_and_log[-1], self.mode)
        self._systems.setdefault(structure_and_log, system)
        return system

    def _measured_log(
        self, structure: tuple[Any, ...], spec: Spec, system: System
    ) -> tuple[Any, ...]:
        """The structure with the signals a run of `spec` logs (measured_log), found once per
        structure and study settings."""
        try:
            settings: StudySettings | None = study_settings(spec)
        except LtvffError:
            settings = None  # the run fails on them, as it would
        key = (structure, settings)
        if key not in self._logs:
            self._logs[key] = (*structure, self.measured_log(settings, system))
        return self._logs[key]

    def measured_log(self, settings: StudySettings | None, system: System) -> tuple[str, ...]:
        """The signals a run of study `settings` logs, `system` (of its structure) logging what
        its spec says: those its study reads (ltvff.study.study_signals) when every one of
        them is logged there and the runs' results are not saved, else all of them (a study
        that fails, or reads a signal not logged, then fails in the run as it would)."""
        if self.save_to is not None or settings is None:
            return system.logged
        try:
            reads = study_signals(settings, system)
        except LtvffError:
            return system.logged
        if any(signal not in system.logged for signal in reads):
            return system.logged
        return tuple(signal for signal in system.logged if signal in reads)

    def _split(self, run: PlannedRun) -> tuple[dict[str, Any], tuple[Any, ...]]:
        """The run's values that System.with_values sets ('block.param': a number of a top-level
        block that sizes nothing), and what else decides its system: the variant, the keys,
        the other values (the shapes of the numbers; the study's settings do not count)."""
        keys = (run.variant, tuple(run.values))
        if keys not in self._reusable:
            spec = self.variant(run.variant).spec
            reusable = {
                key: key.count(".") == 2 and key.startswith("blocks.") and numeric_key(spec, key)
                for key in run.values
            }
            same = {key: reusable[key] or key.startswith("study.") for key in run.values}
            self._reusable[keys] = reusable, same
        reusable, same = self._reusable[keys]
        numbers = {k.partition(".")[2]: v for k, v in run.values.items() if reusable[k]}
        return numbers, (*keys, loop_signature(run.values, same))

    def __getstate__(self) -> dict[str, Any]:
        # workers resolve the variants themselves
        return {"spec": self.spec, "mode": self.mode, "save_to": self.save_to}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(**state)  # type: ignore[misc]


def _copy_along(data: dict[str, Any], key: str) -> None:
    """Replace the tables on the way to dotted `key` in `data` by copies (set_dotted says
    what is missing)."""
    node = data
    for part in key.split(".")[:-1]:
        table = node.get(part)
        if not isinstance(table, dict):
            return
        node[part] = dict(table)
        node = node[part]


def worker_name() -> str:
    """host:pid of this process."""
    return f"{socket.gethostname()}:{os.getpid()}"


def _outcome(status: str, error: str) -> dict[str, Any]:
    """What a row holds beside the run's identity and values, before it is measured."""
    return {
        "status": status,
        "error": error,
        "warnings": "",
        **dict.fromkeys(METRIC_KEYS, math.nan),
        "samples": 0,
        **dict.fromkeys(TIMING_COLUMNS, math.nan),
        "loop_reused": None,
        "worker": worker_name(),
    }


OUTCOME_COLUMNS = tuple(_outcome("", ""))


def empty_row(run: PlannedRun, status: str, error: str) -> dict[str, Any]:
    """A row without measurements; status: ok, failed (build or bug), diverged (numerical
    stop) or lost (its worker died). The swept keys the run does not set hold None."""
    identity = {"run": run.index, "key": run.key, "variant": run.variant}
    return {**identity, **dict.fromkeys(run.unset), **run.values, **_outcome(status, error)}


def run_one(base: SweepBase, run: PlannedRun) -> dict[str, Any]:
    """Build, run and measure one planned run; a failure is a row with its error, never an
    exception (a bug in a block must not stop the other runs either)."""
    started = time.perf_counter()
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            spec = base.spec_for(run)
            samples = spec_samples(spec.sim())
            outcome = measured(base.system_for(run, spec), study_settings(spec), samples)
    except LtvffError as exc:
        row = empty_row(run, "failed", str(exc))
    except Exception as exc:  # a bug in a block: recorded in the row, the sweep goes on
        row = empty_row(run, "failed", f"{type(exc).__name__}: {exc}")
    else:
        status = "diverged" if outcome.error is not None else "ok"
        row = empty_row(run, status, outcome.error or "")
        results, system = outcome.results, outcome.system
        assert results is not None and system is not None
        row.update(outcome.metrics or {})
        row.update(results.metadata.get("timing", {}))
        row["samples"] = results.samples
        row["loop_reused"] = system.loop_reused
        if base.save_to is not None:
            saved = results.save(base.save_to / f"{run.key}.npz")
            row["results"] = f"{saved.parent.name}/{saved.name}"
    row["warnings"] = "; ".join(dict.fromkeys(str(w.message) for w in caught))
    row["total_s"] = time.perf_counter() - started
    return row


def measured(system: System, settings: StudySettings, samples: int) -> Outcome:
    """A run of `samples` of a built system, measured by its study (as ltvff.jobs.measure
    measures a spec it builds); a numerical stop is an outcome, not an exception."""
    study = resolve_study(settings, system)
    outcome = Outcome(system=system, study=study)
    try:
        outcome.results = system.run(samples=samples, progress=False)
    except SimulationError as exc:
        outcome.results, outcome.error = exc.results, str(exc)
        return outcome
    if study.scan is not None:
        error = logged(outcome.results, study.error, "study.error")
        outcome.metrics = error_metrics(outcome.results.t, error, study.scan, study.window)
    return outcome
