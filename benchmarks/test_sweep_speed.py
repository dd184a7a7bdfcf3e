"""Sweep speed: the issue's 200 paper runs (3400 samples each; --grid
blocks.ff.omega_s=1000:4000:20 --grid blocks.ff.zeta_s=0.05:0.5:10), with the default settings
and with one RK4 substep (--set blocks.ff.substeps=1).

Per run: the build (a rebuild, spec.build, against the worker's System.with_values), the
Python overhead (a run in the worker less its build and its loop) and the loop (run_s).
Throughput on every core, against the loop alone on every core (cores / loop s per run), with
the part of the pool's wall time that no run took (pool_outside_runs_ms) and the parent's CPU
time in it (pool_parent_cpu_ms). The sweep end to end, `ltvff sweep` as a subprocess without a
server and through a warm one (`ltvff serve`), against `python -c "import numpy"`, with the part
of it that is not the runs' (a sweep of one run).
Targets (issue 12): >= 400 runs/s default, >= 1000 runs/s with one substep, <= 1.5 s end to
end.
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from benchmarks.served import CONSOLE, served_count, served_environment, warm_server
from blocks import Spec
from ltvff.metrics import write_json
from ltvff.scenario import load_scenario
from ltvff.sweep import Processes, make_plan, parse_grid
from ltvff.sweep.job import warm
from ltvff.sweep.plan import SweepPlan
from ltvff.sweep.worker import SweepBase, run_one

RESULTS = "benchmarks/results/sweep_speed.json"
ROUNDS = 3
POOL_ROUNDS = 5  # of the headline throughput: the fastest pass is the least disturbed
GRID = ["blocks.ff.omega_s=1000:4000:20", "blocks.ff.zeta_s=0.05:0.5:10"]
ONE_RUN = ["blocks.ff.omega_s=2000"]
SETTINGS = {"default": [], "one_substep": ["blocks.ff.substeps=1"]}
TARGET_RUNS_PER_S = {"default": 400.0, "one_substep": 1000.0}
TARGET_END_TO_END_S = 1.5
PLAN: SweepPlan = make_plan([parse_grid(axis) for axis in GRID])
CORES = os.cpu_count() or 1


def spec_of(setting: str) -> Spec:
    return load_scenario(None, SETTINGS[setting])


def fastest(work: Callable[[], Any], rounds: int = ROUNDS) -> float:
    """Seconds of the fastest of `rounds` calls (the machine is shared: the least disturbed)."""
    times = []
    for _ in range(rounds):
        started = time.perf_counter()
        work()
        times.append(time.perf_counter() - started)
    return min(times)


def warmed(setting: str) -> SweepBase:
    """A worker base warmed as a sweep's parent warms it before it forks its workers."""
    base = SweepBase(spec_of(setting))
    warm(base, PLAN, PLAN.runs)
    return base


def in_process_rows(base: SweepBase) -> list[dict[str, Any]]:
    return [run_one(base, run) for run in PLAN.runs]


def on_every_core(base: SweepBase) -> list[dict[str, Any]]:
    rows = list(Processes(CORES).run(base, PLAN.runs))
    assert len(rows) == len(PLAN.runs) and all(row["status"] == "ok" for row in rows)
    return rows


def pool_pass(base: SweepBase) -> tuple[float, float, float]:
    """The fastest of POOL_ROUNDS sweeps on every core: its seconds, those of them that no run
    took (the workers' start and end, handing runs over, a worker left without work), and the
    parent's CPU seconds (forking the workers, handing runs over, reading rows), which the
    workers' cores give up."""
    passes = []
    for _ in range(POOL_ROUNDS):
        started, cpu = time.perf_counter(), time.process_time()
        rows = on_every_core(base)
        wall_s, cpu_s = time.perf_counter() - started, time.process_time() - cpu
        passes.append((wall_s, wall_s - sum(row["total_s"] for row in rows) / CORES, cpu_s))
    return min(passes)


def cli_sweep(setting: str, axes: list[str] = GRID, served: bool = False) -> None:
    """`ltvff sweep` over `axes` (the plan's) into a fresh folder, as a user types it; `served`:
    through the warm server (`ltvff serve`) that the `server` fixture runs, else without one."""
    out = Path(tempfile.mkdtemp(prefix="ltvff-sweep-bench-"))
    sets = [arg for assignment in SETTINGS[setting] for arg in ("--set", assignment)]
    grid = [arg for axis in axes for arg in ("--grid", axis)]
    env = served_environment() if served else {**os.environ, "LTVFF_SERVER": "0"}
    try:
        subprocess.run(
            [*CONSOLE, "sweep", *grid, *sets, "--out", str(out)],
            check=True,
            capture_output=True,
            env=env,
        )
    finally:
        shutil.rmtree(out, ignore_errors=True)


def python_floor() -> None:
    subprocess.run([sys.executable, "-c", "import numpy"], check=True)


@pytest.fixture(scope="module")
def server() -> Any:
    """A warm server for the served end-to-end rows."""
    with warm_server("ltvff-sweep-bench-server-") as folder:
        yield folder


@pytest.fixture(scope="module")
def bases() -> dict[str, SweepBase]:
    return {setting: warmed(setting) for setting in SETTINGS}


@pytest.mark.parametrize("setting", SETTINGS)
def test_rebuild_per_run(benchmark: Any, setting: str) -> None:
    benchmark.group = "one paper run's system"
    spec = spec_of(setting)
    benchmark.pedantic(spec.build, rounds=10)


@pytest.mark.parametrize("setting", SETTINGS)
def test_with_values_per_run(benchmark: Any, bases: dict[str, SweepBase], setting: str) -> None:
    benchmark.group = "one paper run's system"
    system = next(iter(bases[setting]._systems.values()))
    benchmark.pedantic(lambda: system.with_values({"ff.omega_s": 2000.0}), rounds=10)


@pytest.mark.parametrize("setting", SETTINGS)
def test_sweep_on_every_core(benchmark: Any, bases: dict[str, SweepBase], setting: str) -> None:
    benchmark.group = "200 paper runs"
    benchmark.pedantic(lambda: on_every_core(bases[setting]), rounds=ROUNDS)


@pytest.mark.parametrize("setting", SETTINGS)
def test_cli_sweep_end_to_end(benchmark: Any, setting: str) -> None:
    benchmark.group = "ltvff sweep, 200 paper runs"
    benchmark.pedantic(lambda: cli_sweep(setting), rounds=ROUNDS)


@pytest.mark.parametrize("setting", SETTINGS)
def test_cli_sweep_end_to_end_served(benchmark: Any, server: Path, setting: str) -> None:
    benchmark.group = "ltvff sweep, 200 paper runs, through ltvff serve"
    benchmark.pedantic(lambda: cli_sweep(setting, served=True), rounds=ROUNDS)


def per_run(base: SweepBase, setting: str) -> dict[str, float]:
    """Seconds per run of each part in the fastest of POOL_ROUNDS passes over the plan in this
    process (medians over its runs: the parts of one pass add up), and the sweep's throughput
    on every core."""
    rebuild_s = fastest(spec_of(setting).build, 10)
    parts = ("build_s", "run_s", "total_s")
    passes = [in_process_rows(base) for _ in range(POOL_ROUNDS)]
    medians = [
        {key: statistics.median(row[key] for row in rows) for key in parts} for rows in passes
    ]
    build_s, loop_s, total_s = (min(medians, key=lambda m: m["total_s"])[key] for key in parts)
    wall_s, pool_s, parent_cpu_s = pool_pass(base)
    runs_per_s = len(PLAN.runs) / wall_s
    ideal = CORES / loop_s  # the loop alone on every core, nothing else
    return {
        "rebuild_ms": rebuild_s * 1e3,
        "with_values_ms": build_s * 1e3,
        "loop_ms": loop_s * 1e3,
        "overhead_ms": (total_s - build_s - loop_s) * 1e3,
        "in_process_ms": total_s * 1e3,
        "pool_outside_runs_ms": pool_s * 1e3,
        "pool_parent_cpu_ms": parent_cpu_s * 1e3,
        "runs_per_s": runs_per_s,
        "loop_alone_runs_per_s": ideal,
        "ratio_to_loop_alone": runs_per_s / ideal,
        "target_runs_per_s": TARGET_RUNS_PER_S[setting],
        "meets_target": runs_per_s >= TARGET_RUNS_PER_S[setting],
    }


def end_to_end(setting: str, floor_s: float, served: bool = False) -> dict[str, float]:
    """The sweep's wall time, and what of it a sweep of one run takes (the command's start,
    checks, build, tables and figure): the rest is the runs'; `served`: through the server."""
    wall_s = fastest(lambda: cli_sweep(setting, served=served))
    one_run_s = fastest(lambda: cli_sweep(setting, ONE_RUN, served))
    return {
        "wall_s": wall_s,
        "one_run_wall_s": one_run_s,
        "runs_part_s": wall_s - one_run_s,
        "ratio_to_python_floor": wall_s / floor_s,
        "target_s": TARGET_END_TO_END_S,
        "meets_target": wall_s <= TARGET_END_TO_END_S,
    }


def test_report_sweep_speed(
    request: pytest.FixtureRequest,
    bases: dict[str, SweepBase],
    server: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Every number above (fastest of repeated passes), into results/."""
    floor_s = fastest(python_floor)
    numbers: dict[str, Any] = {
        "runs": len(PLAN.runs),
        "samples_per_run": 3400,
        "cores": CORES,
        "grid": GRID,
        "python_floor_s": floor_s,
    }
    for setting in SETTINGS:
        numbers[setting] = per_run(bases[setting], setting)
        numbers[setting]["end_to_end"] = end_to_end(setting, floor_s)
        numbers[setting]["end_to_end_served"] = end_to_end(setting, floor_s, served=True)
    assert served_count() >= 4 * ROUNDS, "the served rows ran in their own processes"
    write_json(request.config.rootpath / RESULTS, numbers)
    with capsys.disabled():
        print("\nsweep speed:", json.dumps(numbers, indent=1))
