"""The first `ltvff run --no-rerun` of the paper scenario in a new process, as a ratio to the
floor of a new process (`python -c "import numpy"`): on an empty cache (everything compiles:
the kernels in this process and a fork of it, then the loop), the same without forks
(LTVFF_FORK_WORKERS=0: one function after the other; ltvff's workers are off too, so only its
compile_s compares), as a new diagram of known blocks (their kernels cached, only the loop
compiles), and warm (the loop loaded from the cache); with the compile seconds alone
(metrics.json's compile_s). The kernels' helpers are in numba's cache beside the sources, as
after any first run of the installed package.

    python -m pytest benchmarks/test_compile_speed.py -q -s   # ~2 min; results/compile_speed.json

The figures are the fastest of the rounds (the least disturbed by other load), the slowest
beside them.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from blocks.forks import FORK_ENV
from blocks.loop_cache import CACHE_ENV
from blocks.system import versions
from ltvff.metrics import write_json
from ltvff.study import packaged_scenario

RESULTS = "benchmarks/results/compile_speed.json"
ROOT = Path(__file__).resolve().parents[1]
LTVFF = str(Path(sys.executable).with_name("ltvff"))  # the console script of this environment
NOTICE = "ltvff: compiling the loop of diagram 'paper'"
ROUNDS = {"floor": 5, "empty cache": 2, "empty cache, no fork": 2, "kernels cached": 2, "warm": 3}

Run = dict[str, Any]


def timed(
    command: list[str], cache: Path, **environ: str
) -> tuple[float, subprocess.CompletedProcess[str]]:
    """Wall seconds of `command` in a new process using the cache folder `cache` (and the
    environment variables `environ`)."""
    environment = {**os.environ, CACHE_ENV: str(cache), **environ}
    started = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, cwd=ROOT, env=environment)
    seconds = time.perf_counter() - started
    assert done.returncode == 0, done.stderr
    return seconds, done


class Folders:
    """New folders under one temporary root, owner-only as ltvff requires of a cache folder."""

    def __init__(self, root: Path) -> None:
        self.root, self.count = root, 0
        self.filled: Path | None = None  # a cache holding the paper scenario's kernels and loop

    def new(self) -> Path:
        self.count += 1
        folder = self.root / str(self.count)
        folder.mkdir(mode=0o700)
        return folder

    def run(self, cache: Path, **environ: str) -> Run:
        """`ltvff run --no-rerun` of the paper scenario with `cache` (and the environment
        variables `environ`), into a new folder: wall and compile seconds, whether it said
        that it compiled, and the cache folder."""
        out = self.new()
        command = [LTVFF, "run", packaged_scenario(), "--no-rerun", "--out", str(out)]
        seconds, done = timed(command, cache, **environ)
        timing = json.loads((out / "metrics.json").read_text())["timing"]
        announced = NOTICE in done.stderr
        return {"wall_s": seconds, "compile_s": timing["compile_s"], "announced": announced}


@pytest.fixture(scope="module")
def folders(tmp_path_factory: pytest.TempPathFactory) -> Folders:
    return Folders(tmp_path_factory.mktemp("compile_speed"))


@pytest.fixture
def filled(folders: Folders) -> Path:
    """The cache that the first empty-cache run filled."""
    if folders.filled is None:
        pytest.skip("needs the empty-cache runs of this file, in this run")
    return folders.filled


@pytest.fixture(scope="module")
def runs() -> dict[str, list[Run]]:
    """The runs of each case, filled by the benchmarks below."""
    return {case: [] for case in ROUNDS}


def bench(
    benchmark: Any, runs: dict[str, list[Run]], case: str, one_run: Callable[[], Run]
) -> None:
    benchmark.group = "first ltvff run of the paper scenario"
    benchmark.pedantic(lambda: runs[case].append(one_run()), rounds=ROUNDS[case], iterations=1)


def test_floor_a_new_python_importing_numpy(benchmark, folders, runs) -> None:
    command = [sys.executable, "-c", "import numpy"]
    bench(benchmark, runs, "floor", lambda: {"wall_s": timed(command, folders.root)[0]})


def test_empty_cache(benchmark, folders, runs) -> None:
    """Everything compiles: the blocks' kernels and the loop; the run says so."""

    def empty() -> Path:
        cache = folders.new()
        folders.filled = folders.filled or cache
        return cache

    bench(benchmark, runs, "empty cache", lambda: folders.run(empty()))
    assert all(run["announced"] for run in runs["empty cache"])


def test_empty_cache_without_the_fork(benchmark, folders, runs) -> None:
    """Everything compiles in one process, one function after the other."""
    no_fork = {FORK_ENV: "0"}
    bench(benchmark, runs, "empty cache, no fork", lambda: folders.run(folders.new(), **no_fork))
    assert all(run["announced"] for run in runs["empty cache, no fork"])


def test_kernels_cached(benchmark, folders, filled, runs) -> None:
    """A new diagram of known blocks: the kernels load from the cache, the loop compiles."""

    def kernels_only() -> Path:
        cache = folders.new()
        shutil.copytree(filled / "kernels", cache / "kernels")
        return cache

    bench(benchmark, runs, "kernels cached", lambda: folders.run(kernels_only()))
    assert all(run["announced"] for run in runs["kernels cached"])


def test_warm_cache(benchmark, folders, filled, runs) -> None:
    """The loop loads from the cache: nothing compiles, nothing is said."""
    bench(benchmark, runs, "warm", lambda: folders.run(filled))
    assert not any(run["announced"] for run in runs["warm"])


def summary(case_runs: list[Run], floor_s: float) -> dict[str, Any]:
    """Fastest and slowest wall (and compile) seconds of a case's rounds, fastest / floor."""
    found: dict[str, Any] = {}
    for key in ("wall_s", "compile_s"):
        values = [run[key] for run in case_runs if key in run]
        if values:
            found[key] = [round(min(values), 3), round(max(values), 3)]
    found["wall_to_floor"] = round(found["wall_s"][0] / floor_s, 2)
    return found


def test_report_compile_speed(request: pytest.FixtureRequest, runs, capsys) -> None:
    """Each case against the floor, into results/compile_speed.json."""
    if not all(runs.values()):
        pytest.skip("needs every case of this file in this run")
    floor_s = min(run["wall_s"] for run in runs["floor"])
    numbers: dict[str, Any] = {case: summary(found, floor_s) for case, found in runs.items()}
    write_json(
        request.config.rootpath / RESULTS,
        {
            **numbers,
            "machine": {"cpus": os.cpu_count(), **versions()},
            "updated": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        },
    )
    with capsys.disabled():
        print("\nfirst ltvff run of the paper scenario, seconds (fastest, slowest of the rounds):")
        for case, found in numbers.items():
            print(f"  {case:21}", ", ".join(f"{key} {value}" for key, value in found.items()))
