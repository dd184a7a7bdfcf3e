"""Sweeps on local processes: rows equal the runs done one by one, failures are rows, a dead
worker costs only its run, an interrupted sweep resumes, tables and figures."""

from __future__ import annotations

import csv
import json
import math
import re
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from blocks import BuildError, Results, Spec
from ltvff.jobs import measure
from ltvff.metrics import METRIC_KEYS
from ltvff.scenario import SECTIONS, load_scenario, packaged_scenario
from ltvff.settings import study_settings
from ltvff.sweep import (
    InProcess,
    Processes,
    SweepPlan,
    grid_axis,
    make_plan,
    parse_grid,
    run_sweep,
    sweep_plan,
)
from ltvff.sweep.figures import sweep_figure
from ltvff.sweep.job import columns, fitted_plan
from ltvff.sweep.keys import numeric_key
from ltvff.sweep.plan import PlannedRun
from ltvff.sweep.worker import SweepBase

SHORT = ["blocks.setpoint.distance=0.01", "sim.t_end=0.15"]  # 1500 samples, as tests/study
README = (Path(__file__).resolve().parents[2] / "README.md").read_text()
FAR = ["blocks.poi.r0=0.2"]  # the POI reaches 0.4 m, where C < 0: omega_s > 9118 is infeasible


def quiet(_: str) -> None:
    """A report that prints nothing."""


def one_by_one(assignments: Sequence[str]) -> dict[str, float] | str:
    """What `ltvff run --set ...` measures for these overrides (or its error)."""
    spec = load_scenario(None, [*SHORT, *assignments])
    try:
        outcome = measure(spec, study_settings(spec))
    except BuildError as exc:
        return str(exc)
    return outcome.metrics if outcome.metrics is not None else str(outcome.error)


def assignments(row: dict[str, Any], keys: Sequence[str]) -> list[str]:
    return [f"{key}={row[key]!r}" for key in keys]


@pytest.fixture(scope="module")
def base_spec():
    return load_scenario(None, SHORT)


def test_rows_equal_the_same_runs_done_one_by_one(base_spec, tmp_path: Path) -> None:
    plan = make_plan(
        [parse_grid("blocks.ff.omega_s=1800,2600"), parse_grid("blocks.fb.crossover_hz=80,120")]
    )
    result = run_sweep(base_spec, plan, tmp_path, Processes(2), report=quiet)
    assert [row["run"] for row in result.rows] == [0, 1, 2, 3]
    assert len({row["worker"] for row in result.rows}) == 2  # both processes ran
    for row in result.rows:
        assert row["status"] == "ok", row["error"]
        expected = one_by_one(assignments(row, plan.keys))
        assert isinstance(expected, dict)
        assert {key: row[key] for key in METRIC_KEYS} == expected  # bit for bit
        assert row["loop_reused"] is True  # new numbers, same compiled loop
        assert row["samples"] == 1500
    metric = result.column("scan_max_abs_e")
    assert len(set(metric)) == 4  # the swept values do change the runs


def test_spawned_workers_as_on_macos_and_windows(base_spec, tmp_path, monkeypatch) -> None:
    """Without fork each worker loads the loop from the disk cache once, then reuses it."""
    import multiprocessing

    from ltvff.sweep import executors

    monkeypatch.setattr(executors, "_context", lambda: multiprocessing.get_context("spawn"))
    plan = make_plan([parse_grid("blocks.ff.omega_s=1800,2200,2600,3000")])
    result = run_sweep(base_spec, plan, tmp_path, Processes(2), report=quiet)
    assert result.counts() == {"ok": 4}
    loaded = [row["worker"] for row in result.rows if not row["loop_reused"]]
    assert sorted(loaded) == sorted({row["worker"] for row in result.rows})  # once per worker
    for row in result.rows:
        expected = one_by_one(assignments(row, plan.keys))
        assert {key: row[key] for key in METRIC_KEYS} == expected


def test_each_structure_is_compiled_once_before_the_workers_start(base_spec, tmp_path) -> None:
    """n_modes changes the loop: both loops are built here, the forked workers reuse them."""
    plan = make_plan(
        [parse_grid("blocks.plant.n_modes=3,4"), parse_grid("blocks.ff.zeta_s=0.1,0.2")]
    )
    result = run_sweep(base_spec, plan, tmp_path, Processes(2), report=quiet)
    assert result.counts() == {"ok": 4}
    assert all(row["loop_reused"] is True for row in result.rows)


SHAPES = """
connect = ["r.y -> err.u"]

[sim]
name = "shapes"
Ts = 1e-3
t_end = 0.2
log = ["err.y", "c.y"]

[study]
error = "err.y"
scan_interval = [0.05, 0.15]

[blocks.r]
type = "ramp"

[blocks.err]
type = "gain"

[blocks.c]
type = "constant"
"""


def test_a_number_of_a_new_shape_gets_its_own_loop_before_the_runs(tmp_path: Path) -> None:
    """A constant's value is a number, not structural, yet a 2-vector makes its output wider:
    each shape's loop is built before the runs, and no run fails."""
    (tmp_path / "shapes.toml").write_text(SHAPES)
    spec = load_scenario(tmp_path / "shapes.toml")
    plan = make_plan([grid_axis("blocks.c.value", [1.0, [1.0, 2.0], 3.0], "grid")])
    result = run_sweep(spec, plan, tmp_path / "out", InProcess(), report=quiet)
    assert result.counts() == {"ok": 3}
    assert all(row["loop_reused"] is True for row in result.rows)


def test_structural_parameters_are_not_numeric_keys(base_spec) -> None:
    """Param.structural decides, not the kind: the beam's sensors are numbers that size an
    output, its E a number that sizes nothing."""
    assert numeric_key(base_spec, "blocks.plant.E")
    assert numeric_key(base_spec, "blocks.fb.crossover_hz")
    assert numeric_key(base_spec, "sim.Ts") and numeric_key(base_spec, "study.T_w")
    for key in (
        "blocks.plant.sensors",
        "blocks.plant.n_modes",
        "blocks.ff.type",
        "blocks.ff.k1_form",
    ):
        assert not numeric_key(base_spec, key), key


def test_saved_results_are_the_runs_signals(base_spec, tmp_path: Path) -> None:
    plan = make_plan([parse_grid("blocks.ff.omega_s=1800,2600")])
    result = run_sweep(base_spec, plan, tmp_path, Processes(2), report=quiet, save_results=True)
    for row in result.rows:
        saved = Results.load(tmp_path / row["results"])
        spec = load_scenario(None, [*SHORT, *assignments(row, plan.keys)])
        alone = spec.build().run(samples=1500, progress=False)
        np.testing.assert_array_equal(saved["err.y"], alone["err.y"])
        assert saved.metadata["spec"] == spec.data


def test_failures_are_recorded_and_the_sweep_goes_on(tmp_path: Path) -> None:
    spec = load_scenario(None, [*SHORT, *FAR])
    plan = make_plan(
        [parse_grid("blocks.ff.omega_s=2000,12000"), parse_grid("blocks.fb.crossover_hz=100,5000")]
    )
    result = run_sweep(spec, plan, tmp_path, Processes(2), report=quiet)
    by_values = {(r["blocks.ff.omega_s"], r["blocks.fb.crossover_hz"]): r for r in result.rows}
    assert by_values[(2000, 100)]["status"] == "ok"
    for crossover in (100, 5000):
        row = by_values[(12000, crossover)]
        assert row["status"] == "failed"
        assert row["error"].startswith("blocks.ff.omega_s: resonant feedforward infeasible")
        assert all(math.isnan(row[key]) for key in METRIC_KEYS)
    unstable = by_values[(2000, 5000)]
    assert unstable["status"] == "diverged" and "non-finite" in unstable["error"]
    assert "feedback loop around plant is unstable" in unstable["warnings"]  # said at build
    assert by_values[(2000, 100)]["warnings"] == ""
    assert result.counts() == {"ok": 1, "failed": 2, "diverged": 1}
    assert sweep_figure(result) is not None  # the heat map shows the failed cells grey


def killer_sweep(killer_block: str) -> tuple[Spec, SweepPlan]:
    """Six runs, three of which end the worker process building them."""
    data = load_scenario(None, SHORT).data
    data["blocks"]["killer"] = {"type": killer_block}
    spec = Spec(data, "killer.toml", SECTIONS)
    plan = make_plan(
        [
            grid_axis("blocks.killer.die", [False, True], "grid"),
            parse_grid("blocks.ff.omega_s=1800,2200,2600"),
        ]
    )
    return spec, plan


def test_a_lost_worker_costs_its_run_only(killer_block: str, tmp_path: Path) -> None:
    spec, plan = killer_sweep(killer_block)
    result = run_sweep(spec, plan, tmp_path, Processes(2), report=quiet)
    for row in result.rows:
        expected = "lost" if row["blocks.killer.die"] else "ok"
        assert row["status"] == expected, row
    assert "worker lost" in result.rows[-1]["error"]


class StopAfter:
    """An in-process executor interrupted (as by Ctrl-C) after `n` rows; counts what it ran."""

    workers = 1

    def __init__(self, n: int | None = None) -> None:
        self.n = n
        self.ran: list[str] = []

    def run(self, base: SweepBase, runs: Sequence[PlannedRun]) -> Iterator[dict[str, Any]]:
        for row in InProcess().run(base, runs):
            if self.n is not None and len(self.ran) == self.n:
                raise KeyboardInterrupt
            self.ran.append(row["key"])
            yield row


def _csv_rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def test_an_interrupted_sweep_resumes_where_it_stopped(base_spec, tmp_path: Path) -> None:
    plan = make_plan([parse_grid("blocks.ff.omega_s=1600,2000,2400,2800,3200")])
    first = StopAfter(2)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(base_spec, plan, tmp_path / "sweep", first, report=quiet)
    written = _csv_rows(tmp_path / "sweep" / "runs.csv")  # what finished is on disk
    assert [row["key"] for row in written] == first.ran
    # a sweep killed while writing leaves a torn last line: that run is simply done again
    with (tmp_path / "sweep" / "runs.jsonl").open("a") as journal:
        journal.write('{"run": 2, "key": "')
    second = StopAfter()
    reports: list[str] = []
    resumed = run_sweep(base_spec, plan, tmp_path / "sweep", second, report=reports.append)
    assert resumed.resumed == 2 and "2 of 5 runs already finished" in reports[0]
    assert second.ran == [run.key for run in plan.runs[2:]]
    fresh = run_sweep(base_spec, plan, tmp_path / "fresh", InProcess(), report=quiet)
    metrics = [{k: row[k] for k in METRIC_KEYS} for row in resumed.rows]
    assert metrics == [{k: row[k] for k in METRIC_KEYS} for row in fresh.rows]
    assert len(_csv_rows(tmp_path / "sweep" / "runs.csv")) == 5
    third = StopAfter()
    run_sweep(base_spec, plan, tmp_path / "sweep", third, report=quiet)
    assert third.ran == []  # nothing left to do


def test_a_changed_plan_in_the_same_folder_runs_only_its_new_runs(base_spec, tmp_path) -> None:
    """A grid grown by one value runs one run; the tables show the plan of the latest sweep."""
    run_sweep(
        base_spec,
        make_plan([parse_grid("blocks.ff.omega_s=1600,2400")]),
        tmp_path,
        InProcess(),
        report=quiet,
    )
    grown = StopAfter()
    plan = make_plan([parse_grid("blocks.ff.omega_s=1600,2000,2400")])
    result = run_sweep(base_spec, plan, tmp_path, grown, report=quiet)
    assert grown.ran == [plan.runs[1].key] and result.resumed == 2
    written = _csv_rows(tmp_path / "runs.csv")
    assert [(row["run"], row["blocks.ff.omega_s"]) for row in written] == [
        ("0", "1600"),
        ("1", "2000"),
        ("2", "2400"),
    ]
    run_sweep(
        base_spec, make_plan([parse_grid("blocks.ff.omega_s=2400")]), tmp_path, grown, report=quiet
    )
    assert [row["blocks.ff.omega_s"] for row in _csv_rows(tmp_path / "runs.csv")] == ["2400"]
    assert grown.ran == [plan.runs[1].key]  # nothing new ran


def test_lost_runs_are_run_again_on_restart(base_spec, tmp_path: Path) -> None:
    plan = make_plan([parse_grid("blocks.ff.omega_s=1600,2000")])
    run_sweep(base_spec, plan, tmp_path, InProcess(), report=quiet)
    journal = tmp_path / "runs.jsonl"
    rows = [json.loads(line) for line in journal.read_text().splitlines()]
    rows[1]["status"] = "lost"
    journal.write_text("".join(json.dumps(row) + "\n" for row in rows))
    again = StopAfter()
    run_sweep(base_spec, plan, tmp_path, again, report=quiet)
    assert again.ran == [plan.runs[1].key]


def test_another_spec_in_the_same_folder_is_refused(base_spec, tmp_path: Path) -> None:
    plan = make_plan([parse_grid("blocks.ff.omega_s=1600,2000")])
    run_sweep(base_spec, plan, tmp_path, InProcess(), report=quiet)
    other = base_spec.with_overrides(["blocks.fb.crossover_hz=90"])
    with pytest.raises(BuildError, match="another spec") as error:
        run_sweep(other, plan, tmp_path, InProcess(), report=quiet)
    assert error.value.key == "--out"


def test_tables_read_back_as_the_rows(base_spec, tmp_path: Path) -> None:
    pyarrow_parquet = pytest.importorskip("pyarrow.parquet")
    plan = make_plan([parse_grid("blocks.ff.k1_form=corrected,printed")])
    result = run_sweep(base_spec, plan, tmp_path, InProcess(), report=quiet)
    header = columns(plan)
    assert header[:3] == ["run", "key", "blocks.ff.k1_form"]
    table = pyarrow_parquet.read_table(tmp_path / "runs.parquet")
    assert table.column_names == header
    assert table.to_pylist() == [{k: row[k] for k in header} for row in result.rows]
    written = _csv_rows(tmp_path / "runs.csv")
    assert list(written[0]) == header
    for text, row in zip(written, result.rows, strict=True):
        assert text["blocks.ff.k1_form"] == row["blocks.ff.k1_form"]
        assert [float(text[k]) for k in METRIC_KEYS] == [row[k] for k in METRIC_KEYS]
    printed, corrected = (row["scan_max_abs_e"] for row in reversed(result.rows))
    assert printed > 10 * corrected  # the misprinted k1 is much worse


def test_figures_for_one_and_two_axes_and_random_draws(base_spec, tmp_path: Path) -> None:
    from ltvff.sweep import parse_random

    one = make_plan([parse_grid("blocks.ff.zeta_s=0.1,0.3")], variants=["snap_ltv", "resonant_ltv"])
    result = run_sweep(base_spec, one, tmp_path / "one", InProcess(), report=quiet)
    figure = sweep_figure(result)
    assert figure is not None and len(figure.axes[0].get_lines()) == 2  # a line per variant
    assert (tmp_path / "one" / "sweep.png").stat().st_size > 0
    two = make_plan(
        [parse_grid("blocks.ff.zeta_s=0.1,0.3"), parse_grid("blocks.fb.crossover_hz=90,110")]
    )
    figure = sweep_figure(run_sweep(base_spec, two, tmp_path / "two", InProcess(), report=quiet))
    assert figure is not None and len(figure.axes) == 2  # heat map and colour bar
    draws = make_plan([], [parse_random("blocks.plant.E=1.9e10:2.1e10")], samples=3)
    figure = sweep_figure(
        run_sweep(base_spec, draws, tmp_path / "draws", InProcess(), report=quiet)
    )
    assert figure is not None and len(figure.axes[0].get_lines()[0].get_xdata()) == 3


def test_a_variant_without_a_swept_key_runs_once_as_the_reference(tmp_path: Path) -> None:
    """acc declares neither omega_s nor zeta_s: one run, without them; --set zeta_s reaches the
    resonant variant (its rows are the runs of `ltvff run --set` of the same values)."""
    spec = load_scenario(None, [*SHORT, "blocks.ff.zeta_s=0.1"])
    plan = make_plan([parse_grid("blocks.ff.omega_s=1800,2600")], variants=["acc", "resonant_ltv"])
    reports: list[str] = []
    result = run_sweep(spec, plan, tmp_path, InProcess(), report=reports.append)
    assert [(r["variant"], r["blocks.ff.omega_s"], r["status"]) for r in result.rows] == [
        ("acc", None, "ok"),
        ("resonant_ltv", 1800, "ok"),
        ("resonant_ltv", 2600, "ok"),
    ]
    assert reports[0] == (
        "- --set blocks.ff.zeta_s=0.1 not applied to: acc (a ff_acceleration block has no "
        "parameter 'zeta_s')"
    )
    for row in result.rows[1:]:
        expected = one_by_one(["blocks.ff.zeta_s=0.1", *assignments(row, plan.keys)])
        assert {key: row[key] for key in METRIC_KEYS} == expected
    assert _csv_rows(tmp_path / "runs.csv")[0]["blocks.ff.omega_s"] == ""
    manifest = json.loads((tmp_path / "sweep.json").read_text())
    assert manifest["plan"]["untaken"] == {"acc": ["blocks.ff.omega_s"]}
    refused = manifest["overrides"][-1]["not_applied"]
    assert list(refused) == ["acc"] and refused["acc"].endswith(
        "'zeta_s'; parameters: L, A, rho, mass, advance"
    )


def test_a_set_key_that_no_swept_variant_takes_is_refused(base_spec, tmp_path) -> None:
    spec = base_spec.with_overrides(["blocks.ff.zeta_s=0.1"])
    plan = make_plan([parse_grid("blocks.fb.crossover_hz=90,110")], variants=["acc", "snap_lti"])
    with pytest.raises(BuildError, match="no variant takes it: acc: a ff_acceleration") as error:
        run_sweep(spec, plan, tmp_path, InProcess(), report=quiet)
    assert error.value.key == "--set blocks.ff.zeta_s"
    assert not (tmp_path / "runs.jsonl").exists()


def test_a_signal_the_study_reads_left_out_of_the_log_stops_the_sweep_first(tmp_path) -> None:
    spec = load_scenario(None, [*SHORT, 'sim.log=["ff.u", "setpoint.ref", "poi.r_p"]'])
    plan = make_plan([parse_grid("blocks.ff.zeta_s=0.1,0.2")])
    with pytest.raises(BuildError, match=r"study\.error reads 'err\.y', which is not logged") as e:
        run_sweep(spec, plan, tmp_path, InProcess(), report=quiet)
    assert e.value.key == "sim.log"
    assert not (tmp_path / "runs.jsonl").exists()


README_SWEEP = re.search(r"```toml\n(\[sweep\]\n.*?)```", README, flags=re.S)


def test_the_readme_sweep_plans_a_reference_and_runs_without_a_failure(tmp_path) -> None:
    """grid omega_s (3) x draws of E (20) x snap_lti, resonant_ltv: snap_lti declares no
    omega_s, so it runs once per draw: 60 + 20 runs, not 120; with 2 draws, 6 + 2, all ok."""
    assert README_SWEEP is not None
    path = tmp_path / "readme.toml"
    path.write_text(f'extends = "{packaged_scenario()}"\n{README_SWEEP.group(1)}')
    spec = load_scenario(path, SHORT)
    assert len(fitted_plan(SweepBase(spec, "python"), sweep_plan(spec)).runs) == 80
    result = run_sweep(
        spec, sweep_plan(spec, samples=2), tmp_path / "out", InProcess(), report=quiet
    )
    assert result.counts() == {"ok": 8}
    snap = [row for row in result.rows if row["variant"] == "snap_lti"]
    resonant = [row for row in result.rows if row["variant"] == "resonant_ltv"]
    assert len(snap) == 2 and all(row["blocks.ff.omega_s"] is None for row in snap)
    assert [row["blocks.plant.E"] for row in snap] == [
        row["blocks.plant.E"] for row in resonant[:2]
    ]
    figure = sweep_figure(result)
    assert figure is not None
    reference = next(l for l in figure.axes[0].get_lines() if "reference" in str(l.get_label()))
    assert reference.get_label() == "snap_lti (reference)"
    assert len(set(reference.get_ydata())) == 1  # flat: the same runs at every omega_s


@pytest.mark.parametrize(
    ("axis", "message"),
    [
        ("blocks.ff.omegas=1,2", "no parameter 'omegas'; parameters: L, A"),
        ("blocks.nothing.gain=1,2", "no 'nothing'"),
        ("sim.dt=1,2", "sim has no key 'dt'"),
        ("study.window=1,2", "study has no key 'window'"),
        ("blocks.ff.omega_s=2000,abc", "'abc' is refused: must be a number"),
        ("blocks.ff.omega_s=2000,-5", "-5 is refused: must be > 0"),
        ("blocks.plant.n_modes=5,2.5", "2.5 is refused"),
    ],
)
def test_keys_that_cannot_be_swept_are_refused_by_name(base_spec, tmp_path, axis, message) -> None:
    plan = make_plan([parse_grid(axis)])
    with pytest.raises(BuildError, match=message) as error:
        run_sweep(base_spec, plan, tmp_path, InProcess(), report=quiet)
    assert error.value.key == axis.split("=")[0]
    assert not (tmp_path / "runs.jsonl").exists()  # refused before anything ran


def test_unknown_variants_and_plain_diagrams_are_refused(base_spec, tmp_path) -> None:
    with pytest.raises(BuildError, match="no variant 'fast'") as error:
        run_sweep(base_spec, make_plan([], variants=["fast"]), tmp_path, InProcess(), report=quiet)
    assert error.value.key == "--variant"
    plain = Spec({k: v for k, v in base_spec.data.items() if k != "study"})
    with pytest.raises(BuildError, match=r"\[study\]") as error:
        run_sweep(
            plain, make_plan([parse_grid("blocks.ff.zeta_s=0.1,0.2")]), tmp_path, report=quiet
        )
    assert error.value.key == "study"


def test_tasks_and_rows_larger_than_a_pipe_holds_get_through(monkeypatch) -> None:
    """A worker sends the rows of one task while its parent hands it the next: neither waits
    for the other to read, however much more than a pipe holds both are."""
    from ltvff.sweep import executors

    payload = "x" * 2**20  # a MiB in every run and every row: far beyond a pipe's buffer

    def large_row(base: SweepBase, run: PlannedRun) -> dict[str, Any]:
        return {"run": run.index, "total_s": 1e-3, "payload": payload}

    monkeypatch.setattr(executors, "run_one", large_row)  # forked workers run it too
    runs = [PlannedRun(i, None, {"blocks.ff.omega_s": payload}) for i in range(12)]
    rows: list[dict[str, Any]] = []
    base = SweepBase(load_scenario(None, SHORT))
    sweep = threading.Thread(target=lambda: rows.extend(Processes(2).run(base, runs)), daemon=True)
    sweep.start()
    sweep.join(60)
    assert not sweep.is_alive(), "the parent and a worker wait for each other"
    assert sorted(row["run"] for row in rows) == list(range(12))
