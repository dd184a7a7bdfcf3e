"""Sweep throughput: 200 paper runs (3400 samples each) as one sweep on every core, against
the same runs done one by one in this process the way `ltvff run` does them (load the spec,
apply the --set overrides, build, run, measure; no figures or recording, which a sweep does
not make either). Target: sweep runs/s >= 0.8 x cores x serial runs/s."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from blocks import BuildError
from ltvff.cli import main
from ltvff.jobs import measure
from ltvff.metrics import write_json
from ltvff.study import load_scenario, packaged_scenario, study_settings
from ltvff.sweep import Dask, Processes, SweepPlan, grid_axis, make_plan, run_sweep
from ltvff.sweep.executors import Executor

RESULTS = "benchmarks/results/sweep_speed.json"
ROUNDS = 3
TARGET = 0.8


def _plan() -> SweepPlan:
    omega = [float(v) for v in np.linspace(1500.0, 3500.0, 20)]
    zeta = [float(v) for v in np.linspace(0.3, 0.8, 10)]
    return make_plan(
        [grid_axis("blocks.ff.omega_s", omega, "grid"), grid_axis("blocks.ff.zeta_s", zeta, "grid")]
    )


PLAN = _plan()


def serial_runs() -> None:
    """Every planned run as an in-process `ltvff run` would do it."""
    for run in PLAN.runs:
        spec = load_scenario(
            str(packaged_scenario()), [f"{k}={v!r}" for k, v in run.values.items()]
        )
        outcome = measure(spec, study_settings(spec))
        assert outcome.metrics is not None, outcome.error


def sweep_runs(executor: Executor) -> None:
    """The same runs as one sweep into a fresh folder (tables and figure included)."""
    out = Path(tempfile.mkdtemp(prefix="ltvff-sweep-bench-"))
    try:
        spec = load_scenario(str(packaged_scenario()), [])
        result = run_sweep(spec, PLAN, out, executor, progress=False, report=lambda _: 0)
        assert result.counts() == {"ok": len(PLAN.runs)}, result.counts()
    finally:
        shutil.rmtree(out, ignore_errors=True)


def cli_runs(n: int) -> float:
    """Runs per second of literal `ltvff run --no-rerun --set ...` calls in this process (they
    also write results.npz, metrics.json and four figures: for information only)."""
    out = Path(tempfile.mkdtemp(prefix="ltvff-run-bench-"))
    try:
        started = time.perf_counter()
        for run in PLAN.runs[:n]:
            assignments = [arg for k, v in run.values.items() for arg in ("--set", f"{k}={v!r}")]
            assert main(["run", *assignments, "--no-rerun", "--force", "--out", str(out)]) == 0
        return n / (time.perf_counter() - started)
    finally:
        shutil.rmtree(out, ignore_errors=True)


def _fastest(work: Callable[[], None]) -> float:
    times = []
    for _ in range(ROUNDS):
        started = time.perf_counter()
        work()
        times.append(time.perf_counter() - started)
    return min(times)


@pytest.fixture(scope="module", autouse=True)
def warm() -> None:
    serial_runs()  # compiled loop loaded, caches warm: both sides start equal


def test_serial_runs(benchmark: Any) -> None:
    benchmark.group = "200 paper runs"
    benchmark.pedantic(serial_runs, rounds=ROUNDS)


def test_sweep_runs(benchmark: Any) -> None:
    benchmark.group = "200 paper runs"
    benchmark.pedantic(lambda: sweep_runs(Processes()), rounds=ROUNDS)


def test_report_sweep_efficiency(
    request: pytest.FixtureRequest, capsys: pytest.CaptureFixture[str]
) -> None:
    """Runs per second of both, and the sweep's share of cores x serial throughput."""
    cores = os.cpu_count() or 1
    serial = len(PLAN.runs) / _fastest(serial_runs)
    swept = len(PLAN.runs) / _fastest(lambda: sweep_runs(Processes(cores)))
    try:  # for information: a LocalCluster started and stopped by each sweep
        on_dask = len(PLAN.runs) / _fastest(lambda: sweep_runs(Dask("local", cores)))
    except BuildError:  # dask not installed
        on_dask = None
    numbers = {
        "runs": len(PLAN.runs),
        "samples_per_run": 3400,
        "cores": cores,
        "serial_runs_per_s": serial,
        "sweep_runs_per_s": swept,
        "efficiency": swept / (cores * serial),
        "target": TARGET,
        "meets_target": swept >= TARGET * cores * serial,
        "dask_local_runs_per_s": on_dask,
        "ltvff_run_cli_runs_per_s": cli_runs(10),
    }
    write_json(request.config.rootpath / RESULTS, numbers)
    with capsys.disabled():
        print("\nsweep throughput:", json.dumps(numbers))
