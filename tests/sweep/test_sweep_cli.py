"""`ltvff sweep`: output, a sweep declared in the spec, errors by name, interrupt and resume."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ltvff.cli import EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_OK, main
from ltvff.metrics import METRIC_KEYS
from ltvff.scenario import packaged_scenario
from tests.sweep.test_sweep import SHORT

SET = [arg for assignment in SHORT for arg in ("--set", assignment)]


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def test_sweep_prints_the_best_runs_and_writes_its_files(tmp_path, capsys) -> None:
    grid = ["--grid", "blocks.ff.omega_s=1800,2600", "--grid", "blocks.ff.zeta_s=0.1,0.3"]
    code = main(["sweep", *SET, *grid, "--workers", "2", "--out", str(tmp_path), "--save-results"])
    assert code == EXIT_OK
    printed = capsys.readouterr().out
    assert "4 runs (4 ok); 4 ran in" in printed and "on 2 workers" in printed
    assert "best 4 by scan_max_abs_e:" in printed
    best = next(line for line in printed.splitlines() if line.startswith("  1. "))
    rows = _rows(tmp_path / "runs.csv")
    smallest = min(rows, key=lambda row: float(row["scan_max_abs_e"]))
    assert all((tmp_path / row["results"]).stat().st_size > 0 for row in rows)
    assert f"run {smallest['run']}:" in best
    for name in ("sweep.json", "runs.jsonl", "runs.csv", "runs.parquet", "sweep.png", "best.toml"):
        assert (tmp_path / name).stat().st_size > 0, name
    # best.toml is the best run's spec: `ltvff run` of it measures what the sweep measured
    assert f"ltvff run {tmp_path / 'best.toml'}" in printed
    again = tmp_path / "again"
    assert main(["run", str(tmp_path / "best.toml"), "--no-rerun", "--out", str(again)]) == 0
    metrics = json.loads((again / "metrics.json").read_text())["metrics"]
    assert metrics == {key: float(smallest[key]) for key in METRIC_KEYS}


def test_the_parquet_table_is_written_by_a_process_that_refuses_pandas(tmp_path) -> None:
    """runs.parquet is written by a process forked for it, which refuses pandas (pyarrow
    imports it only to ask whether the data is pandas'): the command's process never imports
    it, and the table reads back as the journal's rows."""
    pyarrow_parquet = pytest.importorskip("pyarrow.parquet")
    args = ["sweep", *SET, "--grid", "blocks.ff.omega_s=1800,2600", "--out", str(tmp_path)]
    script = f"import sys\nfrom ltvff.cli import main\nprint(main({args}), 'pandas' in sys.modules)"
    forks = {**os.environ, "LTVFF_FORK_WORKERS": ""}  # allowed, whatever the caller's setting
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=forks)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split()[-2:] == ["0", "False"]
    journal = [json.loads(line) for line in (tmp_path / "runs.jsonl").read_text().splitlines()]
    table = pyarrow_parquet.read_table(tmp_path / "runs.parquet").to_pylist()
    assert [row["key"] for row in table] == [row["key"] for row in journal]
    for written, row in zip(table, journal, strict=True):
        assert {key: written[key] for key in METRIC_KEYS} == {key: row[key] for key in METRIC_KEYS}


def _sweep_spec(folder: Path, sweep: str) -> Path:
    """A spec extending the shipped scenario with the [sweep] table `sweep`."""
    spec = folder / "tuning.toml"
    spec.write_text(f'extends = "{packaged_scenario()}"\n[sweep]\n{sweep}')
    return spec


def test_a_sweep_declared_in_the_spec(tmp_path, capsys) -> None:
    spec = _sweep_spec(
        tmp_path,
        'grid = { "blocks.fb.crossover_hz" = [90.0, 110.0] }\n'
        'variants = ["snap_ltv", "resonant_ltv"]\n'
        'metric = "scan_rms_e"\n',
    )
    assert main(["check", str(spec)]) == EXIT_OK  # [sweep] is a known section
    code = main(["sweep", str(spec), *SET, "--workers", "0", "--out", str(tmp_path / "out")])
    assert code == EXIT_OK
    rows = _rows(tmp_path / "out" / "runs.csv")
    assert [(r["variant"], r["blocks.fb.crossover_hz"], r["status"]) for r in rows] == [
        ("snap_ltv", "90.0", "ok"),
        ("snap_ltv", "110.0", "ok"),
        ("resonant_ltv", "90.0", "ok"),
        ("resonant_ltv", "110.0", "ok"),
    ]
    assert "best 4 by scan_rms_e:" in capsys.readouterr().out
    # the command line's axes replace the spec's
    code = main(
        [
            "sweep",
            str(spec),
            *SET,
            "--workers",
            "0",
            "--grid",
            "blocks.poi.omega=30,40",
            "--out",
            str(tmp_path / "cli"),
        ]
    )
    assert code == EXIT_OK
    header = _rows(tmp_path / "cli" / "runs.csv")[0]
    assert "blocks.poi.omega" in header and "blocks.fb.crossover_hz" not in header


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (["--grid", "blocks.ff.omegas=1,2"], "ltvff: error: blocks.ff.omegas: a ff_resonant_ltv"),
        (["--grid", "blocks.ff.omega_s"], "ltvff: error: --grid: must read KEY=VALUES"),
        (["--random", "blocks.ff.zeta_s=0.1:0.3"], "ltvff: error: --samples: random axes need"),
        (["--samples", "5", "--grid", "a.b=1"], "ltvff: error: --samples: draws need random"),
        (["--variant", "fast"], "ltvff: error: --variant: no variant 'fast'; declared: none, acc"),
        (["--dask", "tcp://127.0.0.1:9", "--workers", "2", "--grid", "a.b=1"], "--workers: a Dask"),
        (["--workers", "-1", "--grid", "blocks.ff.zeta_s=0.1"], "--workers: must be a positive"),
        ([], "ltvff: error: sweep: nothing to sweep"),
    ],
)
def test_bad_sweeps_exit_2_naming_the_culprit(tmp_path, capsys, arguments, message) -> None:
    assert main(["sweep", *SET, *arguments, "--out", str(tmp_path)]) == EXIT_BAD_INPUT
    error = capsys.readouterr().err
    assert message in error and "Traceback" not in error


@pytest.mark.parametrize("value", ["abc", "-1", "[0.1, 0.2]"])
def test_a_set_value_its_block_refuses_stops_the_sweep_before_any_run(
    tmp_path, capsys, value
) -> None:
    """A --set value that its block refuses would fail every run: the sweep refuses it as
    `ltvff run` does (the same one line, exit 2) before any run, and makes no folder; a
    --set of a key every run sets would never be used: refused too, whatever its value."""
    assignment = ["--set", f"blocks.ff.zeta_s={value}"]
    run = ["run", *SET, *assignment, "--no-rerun", "--out", str(tmp_path / "run")]
    assert main(run) == EXIT_BAD_INPUT
    refusal = capsys.readouterr().err
    assert refusal.startswith("ltvff: error: blocks.ff.zeta_s: ") and refusal.count("\n") == 1
    out, grid = tmp_path / "sweep", ["--grid", "blocks.ff.omega_s=1000:2000:3"]
    assert main(["sweep", *SET, *assignment, *grid, "--out", str(out)]) == EXIT_BAD_INPUT
    assert capsys.readouterr().err == refusal
    assert not out.exists()
    swept = [*grid, "--grid", "blocks.ff.zeta_s=0.2", "--workers", "0"]
    for shadowed in (assignment, ["--set", "blocks.ff.zeta_s=0.3"]):
        assert main(["sweep", *SET, *shadowed, *swept, "--out", str(out)]) == EXIT_BAD_INPUT
        error = capsys.readouterr().err
        assert error.startswith("ltvff: error: blocks.ff.zeta_s: every run of the sweep sets it")
        assert not out.exists()
    assert main(["sweep", *SET, *swept, "--out", str(out)]) == EXIT_OK
    assert [row["status"] for row in _rows(out / "runs.csv")] == ["ok"] * 3


def _start(out: Path) -> subprocess.Popen[str]:
    command = [
        sys.executable,
        "-m",
        "ltvff.cli",
        "sweep",
        "--grid",
        "blocks.ff.omega_s=1500:3500:150",
    ]
    return subprocess.Popen(
        [*command, "--workers", "2", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=_default_interrupt,
    )


def _default_interrupt() -> None:
    """Ctrl-C as a terminal gives it, in the child: a test run in the background (nohup, `&`)
    starts with SIGINT ignored, which the child would inherit and keep."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _wait_for_rows(out: Path, process: subprocess.Popen[str], n: int) -> None:
    deadline = time.monotonic() + 120
    journal = out / "runs.jsonl"
    while time.monotonic() < deadline and process.poll() is None:
        if journal.exists() and journal.read_text().count("\n") >= n:
            return
        time.sleep(0.01)
    raise AssertionError(f"no {n} rows in time; the sweep printed {process.communicate()}")


def test_interrupted_and_killed_sweeps_resume(tmp_path) -> None:
    """Ctrl-C (SIGINT to the process group) exits 130 keeping its rows; kill -9 too; the same
    command then runs only what is missing."""
    out = tmp_path / "sweep"
    first = _start(out)
    _wait_for_rows(out, first, 10)
    os.killpg(first.pid, signal.SIGINT)
    _, err = first.communicate(timeout=60)
    assert first.returncode == EXIT_INTERRUPTED
    assert "sweep interrupted; finished runs are in" in err and "Traceback" not in err
    after_interrupt = len(_rows(out / "runs.csv"))
    assert 10 <= after_interrupt < 150
    second = _start(out)
    _wait_for_rows(out, second, after_interrupt + 10)
    os.killpg(second.pid, signal.SIGKILL)
    second.communicate(timeout=60)
    journal = (out / "runs.jsonl").read_text()
    done = journal.count("\n")
    last = _start(out)
    printed, err = last.communicate(timeout=120)
    assert last.returncode == EXIT_OK, err
    skipped = int(printed.split(" of 150 runs already finished")[0].split()[-1])
    assert after_interrupt + 10 <= skipped <= done  # a row being written at the kill is redone
    rows = _rows(out / "runs.csv")
    assert [int(row["run"]) for row in rows] == list(range(150))
    assert all(row["status"] == "ok" for row in rows)


def test_check_does_the_checks_of_the_sweep(tmp_path, capsys) -> None:
    spec = _sweep_spec(
        tmp_path,
        'grid = { "blocks.ff.omega_s" = [2500.0, 3000.0] }\n'
        'variants = ["snap_lti", "resonant_ltv"]\n',
    )
    assert main(["check", str(spec)]) == EXIT_OK
    assert capsys.readouterr().out.endswith(
        "  sweep: 3 runs checked; snap_lti is the reference over blocks.ff.omega_s (not declared "
        "by its blocks)\n"
    )
    for override, message in [
        ('sweep.variants=["snap_lti", "acc"]', "blocks.ff.omega_s: no variant takes it: snap_lti"),
        (
            'sweep.grid={"blocks.ff.omega_s" = [-1.0]}',
            "blocks.ff.omega_s: -1.0 is refused by variant resonant_ltv: must be > 0",
        ),
        ('sim.log=["err.y"]', "sim.log: study.feedforward reads 'ff.u', which is not logged"),
    ]:
        assert main(["check", str(spec), "--set", override]) == EXIT_BAD_INPUT
        assert capsys.readouterr().err.startswith(f"ltvff: error: {message}")
