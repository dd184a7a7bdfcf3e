"""A worker builds one system per structure and sets each run's numbers in it
(System.with_values): its rows are those of a rebuild per run, metrics, warnings and errors
alike; local workers take runs in batches."""

from __future__ import annotations

import math
import pickle
from typing import Any

import pytest

from blocks import Spec
from ltvff.scenario import load_scenario
from ltvff.sweep import grid_axis, make_plan, parse_grid
from ltvff.sweep.executors import MAX_BATCH, batch_size, run_resident
from ltvff.sweep.plan import SweepPlan
from ltvff.sweep.worker import TIMING_COLUMNS, SweepBase, run_one

SHORT = ["blocks.setpoint.distance=0.01", "sim.t_end=0.15"]
FAR = ["blocks.poi.r0=0.2"]  # omega_s > 9118 rad/s is infeasible
UNCOMPARED = (*TIMING_COLUMNS, "worker", "loop_reused")  # the loop of a first build loads


@pytest.fixture
def builds(monkeypatch) -> list[Spec]:
    """Every spec built from here on."""
    built: list[Spec] = []
    build = Spec.build

    def counted(self: Spec, mode: str = "compiled") -> Any:
        built.append(self)
        return build(self, mode)

    monkeypatch.setattr(Spec, "build", counted)
    return built


def comparable(row: dict[str, Any]) -> dict[str, Any]:
    """A row without what differs from one run to the next of the same values (NaN as None)."""
    return {
        key: None if isinstance(value, float) and math.isnan(value) else value
        for key, value in row.items()
        if key not in UNCOMPARED
    }


def rows_both_ways(spec: Spec, plan: SweepPlan) -> tuple[list[dict], list[dict]]:
    """The plan's rows from one worker, and from a worker per run (a build per run)."""
    worker = SweepBase(spec)
    reused = [run_one(worker, run) for run in plan.runs]
    rebuilt = [run_one(SweepBase(spec), run) for run in plan.runs]
    return reused, rebuilt


def test_runs_of_one_structure_are_built_once(builds: list[Spec]) -> None:
    spec = load_scenario(None, SHORT)
    plan = make_plan(
        [parse_grid("blocks.ff.omega_s=1800,2600"), parse_grid("blocks.setpoint.v_max=0.1,0.125")]
    )
    worker = SweepBase(spec)
    rows = [run_one(worker, run) for run in plan.runs]
    assert len(builds) == 1
    assert all(row["status"] == "ok" and row["compile_s"] == 0.0 for row in rows[1:])
    rebuilt = [run_one(SweepBase(spec), run) for run in plan.runs]
    assert len(builds) == 1 + len(plan.runs)
    assert [comparable(row) for row in rows] == [comparable(row) for row in rebuilt]
    assert len({row["scan_rms_e"] for row in rows}) == 4


def test_warnings_and_failures_are_those_of_a_rebuild() -> None:
    spec = load_scenario(None, [*SHORT, *FAR])
    plan = make_plan(
        [parse_grid("blocks.ff.omega_s=2000,12000"), parse_grid("blocks.fb.crossover_hz=100,5000")]
    )
    reused, rebuilt = rows_both_ways(spec, plan)
    assert [comparable(row) for row in reused] == [comparable(row) for row in rebuilt]
    assert {row["status"] for row in reused} == {"ok", "failed", "diverged"}
    assert any("unstable" in row["warnings"] for row in reused)


def test_the_study_settings_and_sim_keys_change_what_they_should(builds: list[Spec]) -> None:
    spec = load_scenario(None, SHORT)
    plan = make_plan(
        [grid_axis("study.T_w", [0.005, 0.01], "grid"), parse_grid("sim.t_end=0.14,0.15")]
    )
    worker = SweepBase(spec)
    reused = [run_one(worker, run) for run in plan.runs]
    assert len(builds) == 2  # one system per t_end; the window is the measure's
    rebuilt = [run_one(SweepBase(spec), run) for run in plan.runs]
    assert [comparable(row) for row in reused] == [comparable(row) for row in rebuilt]


def test_local_workers_take_about_a_twentieth_of_a_second_of_runs_per_task() -> None:
    assert batch_size([]) == 1
    assert batch_size([0.005] * 9 + [1.0]) == 10
    assert batch_size([1.0, math.nan]) == 1
    assert batch_size([1e-9]) == MAX_BATCH


def test_each_dask_task_brings_a_copy_of_the_base_yet_builds_once(builds: list[Spec]) -> None:
    spec = load_scenario(None, SHORT)
    plan = make_plan([parse_grid("blocks.ff.omega_s=1800,2200,2600")])
    rows = [run_resident(pickle.loads(pickle.dumps(SweepBase(spec))), run) for run in plan.runs]
    assert len(builds) == 1 and [row["status"] for row in rows] == ["ok"] * 3
    run_resident(SweepBase(load_scenario(None, [*SHORT, *FAR])), plan.runs[0])
    assert len(builds) == 2  # another sweep: its own build


def test_a_run_logs_what_its_study_reads_unless_its_results_are_saved(tmp_path) -> None:
    """The paper study reads the error, the feedforward force, the setpoint's reference and the
    POI driving the plant: a sweep's run logs these alone, and the beam's outputs that no block
    reads (its shape at 21 display points, its sensors, its rigid-body position) are not
    computed. A sweep that saves each run's results logs everything the spec logs."""
    spec = load_scenario(None, SHORT)
    run = make_plan([parse_grid("blocks.ff.omega_s=1800")]).runs[0]
    base = SweepBase(spec)
    measured = base.system_for(run, base.spec_for(run))
    assert sorted(measured.logged) == ["err.y", "ff.u", "poi.r_p", "setpoint.ref"]
    assert {"plant.shape", "plant.y_sensors", "plant.y_rb"} <= measured.skipped
    saving = SweepBase(spec, save_to=tmp_path)
    saved = saving.system_for(run, saving.spec_for(run))
    assert saved.logged == tuple(spec.data["sim"]["log"]) and not saved.skipped
