"""OpenBLAS's idle threads do not take the cores from ltvff's own work: the console has them
sleep after ~0.1 ms instead of spinning ~0.1 s (at start and after every threaded call), and
a sweep's forked workers inherit one BLAS thread instead of starting OpenBLAS's pools again
(a fork stops them; their threads spin as they start)."""

from __future__ import annotations

import glob
import json
import os
import subprocess
import sys
import textwrap
from typing import Any

import pytest
import threadpoolctl

from ltvff.console import BLAS_SPIN
from ltvff.sweep import Processes, make_plan, parse_grid

VARIABLE, SPIN = BLAS_SPIN
POOLS = [info for info in threadpoolctl.threadpool_info() if info["internal_api"] == "openblas"]
needs_pools = pytest.mark.skipif(
    not POOLS or min(info["num_threads"] for info in POOLS) < 2,
    reason="no OpenBLAS with a thread pool here",
)

# A main that prints, as JSON, the variable and whether NumPy was loaded before it was set;
# then, once NumPy's and SciPy's OpenBLAS have started their pools and sat idle, the CPU
# ticks that the process's other threads took.
MAIN = textwrap.dedent(
    """
    import glob, json, os, sys, time, types

    def main(argv):
        found = {"value": os.environ.get(%(variable)r), "numpy_first": "numpy" in sys.modules}
        import numpy, scipy.linalg
        time.sleep(0.3)
        ticks = 0
        for task in glob.glob("/proc/self/task/*"):
            if int(os.path.basename(task)) != os.getpid():
                fields = open(task + "/stat").read().rsplit(")", 1)[1].split()
                ticks += int(fields[11]) + int(fields[12])
        print(json.dumps({**found, "idle_thread_ticks": ticks}))
        return 0
    """
) % {"variable": VARIABLE}
THROUGH_CONSOLE = MAIN + textwrap.dedent(
    """
    fake = types.ModuleType("ltvff.cli")  # the console script, with this main as ltvff.cli's
    def leave(code):
        sys.stdout.flush()
        os._exit(code)

    fake.main, fake.leave = main, leave
    sys.modules["ltvff.cli"] = fake
    from ltvff.console import console
    console()
    """
)
ALONE = MAIN + "main([])\n"  # a Python process of the user's, numpy imported as it comes


def probed(program: str, environment: dict[str, str]) -> dict[str, Any]:
    """What `program` (THROUGH_CONSOLE or ALONE) found, run in `environment` without a server."""
    done = subprocess.run(
        [sys.executable, "-c", program],
        env={**environment, "LTVFF_SERVER": "0"},
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(done.stdout)


# What limits OpenBLAS's pool, which a test before may have left set here (Dask sets them to 1
# for its workers in this process's environment): without them, its default pool.
POOL_LIMITS = ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS")


def without_variable() -> dict[str, str]:
    """This environment without the spin's variable, OpenBLAS's pool as it comes."""
    unset = (VARIABLE, *POOL_LIMITS)
    return {key: value for key, value in os.environ.items() if key not in unset}


def test_the_console_sets_the_spin_before_numpy_loads_and_keeps_the_users() -> None:
    found = probed(THROUGH_CONSOLE, without_variable())
    assert found["value"] == SPIN and not found["numpy_first"]
    assert probed(THROUGH_CONSOLE, {**without_variable(), VARIABLE: "25"})["value"] == "25"


@needs_pools
def test_idle_blas_threads_take_no_cpu_under_the_console() -> None:
    """OpenBLAS's default, 2^28 cycles (~0.1 s) for each new thread, is 5 to 10 ticks of 10 ms
    a thread (20 here, two pools of one); the console's 2^18 cycles is none, but for a tick
    that the kernel's sampling may charge a thread that ran briefly as it fell."""
    spinning = probed(ALONE, without_variable())["idle_thread_ticks"]
    assert spinning >= 5 * len(POOLS)  # the test can fail
    assert probed(THROUGH_CONSOLE, without_variable())["idle_thread_ticks"] <= spinning / 5


def _probe_row(base: Any, run: Any) -> dict[str, Any]:
    """A row saying what BLAS a worker runs with: its limits and its threads."""
    return {
        "run": run.index,
        "total_s": 0.001,
        "blas": tuple(info["num_threads"] for info in threadpoolctl.threadpool_info()),
        "threads": len(glob.glob("/proc/self/task/*")),
    }


@needs_pools
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="workers are forked on Linux")
def test_forked_workers_run_one_blas_thread_and_start_no_pool(monkeypatch) -> None:
    """A worker's threads are its own three (runs, tasks read, its parent watched): no
    OpenBLAS pool started in it; the parent's limits come back when the pool ends."""
    monkeypatch.setattr("ltvff.sweep.executors.run_one", _probe_row)
    before = [info["num_threads"] for info in threadpoolctl.threadpool_info()]
    runs = make_plan([parse_grid("blocks.ff.zeta_s=0.1:0.5:6")]).runs
    rows = list(Processes(2).run(None, runs))  # type: ignore[arg-type]
    assert sorted(row["run"] for row in rows) == [run.index for run in runs]
    assert {row["blas"] for row in rows} == {tuple(1 for _ in before)}
    assert {row["threads"] for row in rows} == {3}
    assert [info["num_threads"] for info in threadpoolctl.threadpool_info()] == before
