"""One run of a sweep, wherever it executes: the spec with the run's values set, built (the
compiled loop is reused from the worker's previous runs), run and measured into one row."""

from __future__ import annotations

import copy
import math
import os
import socket
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from blocks import BuildError, LtvffError, Spec
from blocks.spec import set_dotted
from ltvff.jobs import measure
from ltvff.metrics import METRIC_KEYS
from ltvff.settings import study_settings
from ltvff.variants import Variant, base_variant, variants

from .plan import PlannedRun

TIMING_COLUMNS = ("build_s", "compile_s", "run_s", "total_s")


@dataclass
class SweepBase:
    """The spec a sweep varies, with its variants resolved once per worker."""

    spec: Spec
    mode: str = "compiled"
    save_to: Path | None = None  # a folder for each run's results.npz, when wanted
    _variants: dict[str | None, Variant] = field(default_factory=dict, repr=False)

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
        """The run's spec: its variant (or the base) with the run's values set."""
        base = self.variant(run.variant).spec
        data = copy.deepcopy(base.data)
        for key, value in run.values.items():
            set_dotted(data, key, value)
        overrides = (*base.overrides, *run.values.items())
        return Spec(data, base.source, base.extra_sections, overrides)

    def __getstate__(self) -> dict[str, Any]:
        # workers resolve the variants themselves
        return {"spec": self.spec, "mode": self.mode, "save_to": self.save_to}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(**state)  # type: ignore[misc]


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
            outcome = measure(spec, study_settings(spec), base.mode)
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
