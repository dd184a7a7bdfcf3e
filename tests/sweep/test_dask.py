"""A sweep on a Dask LocalCluster of two worker processes gives the rows of the local pool."""

from __future__ import annotations

from pathlib import Path

import pytest

from ltvff.metrics import METRIC_KEYS
from ltvff.scenario import load_scenario
from ltvff.sweep import Dask, InProcess, make_plan, parse_grid, run_sweep
from tests.sweep.test_sweep import FAR, SHORT, killer_sweep, quiet

pytest.importorskip("dask.distributed")


def test_local_cluster_rows_equal_in_process_rows(tmp_path: Path) -> None:
    spec = load_scenario(None, [*SHORT, *FAR])
    plan = make_plan(
        [
            parse_grid("blocks.ff.omega_s=1800,2600,12000"),
            parse_grid("blocks.fb.crossover_hz=90,110"),
        ]
    )
    executor = Dask("local", workers=2)
    on_dask = run_sweep(spec, plan, tmp_path / "dask", executor, report=quiet)
    here = run_sweep(spec, plan, tmp_path / "here", InProcess(), report=quiet)
    assert executor.workers == 2
    assert len({row["worker"] for row in on_dask.rows}) == 2  # both workers ran runs
    for a, b in zip(on_dask.rows, here.rows, strict=True):
        assert (a["key"], a["status"], a["error"]) == (b["key"], b["status"], b["error"])
        if a["status"] == "ok":
            assert [a[k] for k in METRIC_KEYS] == [b[k] for k in METRIC_KEYS]
    assert on_dask.counts() == {"ok": 4, "failed": 2}  # omega_s = 12000 is infeasible here


def test_a_run_that_kills_its_workers_is_lost_and_the_others_finish(killer_block, tmp_path):
    import dask

    spec, plan = killer_sweep(killer_block)
    # a task queued on a worker that dies counts that death too: one task per worker at a
    # time keeps the deaths on the killing runs (each allowed one retry, then lost)
    settings = {
        "distributed.scheduler.allowed-failures": 1,
        "distributed.scheduler.worker-saturation": 1.0,
    }
    with dask.config.set(settings):
        result = run_sweep(spec, plan, tmp_path, Dask("local", workers=2), report=quiet)
    for row in result.rows:
        assert row["status"] == ("lost" if row["blocks.killer.die"] else "ok"), row["error"]


def test_an_unreachable_scheduler_is_a_clear_error(tmp_path: Path) -> None:
    from blocks import BuildError

    spec = load_scenario(None, SHORT)
    plan = make_plan([parse_grid("blocks.ff.zeta_s=0.1,0.2")])
    with pytest.raises(BuildError, match="cannot reach the Dask scheduler") as error:
        run_sweep(spec, plan, tmp_path, Dask("tcp://127.0.0.1:9", timeout_s=1.0), report=quiet)
    assert error.value.key == "--dask"
