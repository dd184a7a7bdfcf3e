"""What an output folder holds (spec.toml, the provenance in metrics.json and sweep.json) and
when a command may write into it: new or empty, or its own results of the same spec (replaced,
with a notice); anything else refused naming --out, unless --force."""

from __future__ import annotations

import importlib.metadata
import json
import re
import tomllib

import numpy as np
import pytest

from blocks import Results
from ltvff.cli import EXIT_BAD_INPUT, EXIT_OK, main
from ltvff.metrics import METRIC_KEYS
from ltvff.scenario import packaged_scenario

SHORT = ["--set", "blocks.setpoint.distance=0.01", "--set", "sim.t_end=0.15", "--no-rerun"]
DEMO = [str(packaged_scenario("stage_demo.toml")), "--set", "sim.t_end=0.05", "--no-rerun"]
REFUSED = "give another --out, or --force to replace them"


@pytest.fixture(scope="module")
def here(tmp_path_factory):
    """A working folder of its own (the default output folders are out/... under it)."""
    folder = tmp_path_factory.mktemp("outputs")
    with pytest.MonkeyPatch.context() as patch:
        patch.chdir(folder)
        yield folder


def _run(args: list[str], capfd) -> tuple[int, str, str]:
    code = main(args)
    captured = capfd.readouterr()
    return code, captured.out, captured.err


def _metrics(folder) -> dict:
    return json.loads((folder / "metrics.json").read_text())


def _spec(folder) -> dict:
    return tomllib.loads((folder / "spec.toml").read_text())


def test_a_run_folder_holds_the_spec_that_repeats_it_bit_identically(here, capfd):
    code, printed, _ = _run(["run", *SHORT], capfd)
    assert code == EXIT_OK
    folder = here / "out" / "paper"
    first, results = _metrics(folder), Results.load(folder / "results.npz")
    spec = _spec(folder)  # the spec after --set, named for its folder
    assert spec["blocks"]["setpoint"]["distance"] == 0.01 and spec["sim"]["t_end"] == 0.15
    assert spec["sim"]["name"] == "paper" and "variants" in spec
    assert (folder / "spec.toml").read_text().startswith("# ltvff run ")
    # every printed metric in nanometres, saying so; stored in metres
    for key in METRIC_KEYS:
        shown = re.search(rf"^  {key} = (\S+) nm$", printed, flags=re.M)
        assert shown is not None, key
        assert float(shown.group(1)) == pytest.approx(first["metrics"][key] * 1e9, rel=1e-3)
    code, _, err = _run(["run", str(folder / "spec.toml"), "--no-rerun"], capfd)
    assert code == EXIT_OK
    assert err == f"ltvff: replacing the results in {folder.relative_to(here)}\n"
    assert _metrics(folder)["metrics"] == first["metrics"]  # exactly: the same numbers
    again = Results.load(folder / "results.npz")
    for name in results:
        np.testing.assert_array_equal(again[name], results[name])


def test_a_spec_named_by_its_file_keeps_its_folder_in_spec_toml(here, capfd):
    """A spec without sim.name is named by its file: spec.toml gets the name, or a run of
    spec.toml would write to out/spec."""
    text = packaged_scenario("stage_demo.toml").read_text()
    (here / "my_loop.toml").write_text(text.replace('name = "stage_demo"\n', ""))
    assert _run(["run", "my_loop.toml", *DEMO[1:]], capfd)[0] == EXIT_OK
    folder = here / "out" / "my_loop"
    assert _spec(folder)["sim"]["name"] == "my_loop"
    code, _, err = _run(["run", str(folder / "spec.toml"), "--no-rerun"], capfd)
    assert code == EXIT_OK and err == "ltvff: replacing the results in out/my_loop\n"
    assert not (here / "out" / "spec").exists()


def test_the_provenance_of_a_study_run(here, capfd):
    folder = here / "provenance"
    assert _run(["run", *SHORT, "--out", str(folder)], capfd)[0] == EXIT_OK
    document = _metrics(folder)
    assert document["overrides"] == [
        {"set": "blocks.setpoint.distance=0.01", "not_applied": {}},
        {"set": "sim.t_end=0.15", "not_applied": {}},
    ]
    assert document["variant"] is None
    versions = document["versions"]
    assert versions["numpy"] == np.__version__
    for package in ("ltvff", "numba", "scipy"):
        assert versions[package] == importlib.metadata.version(package)
    assert {document["units"][key] for key in METRIC_KEYS} == {"m"}
    assert document["units"]["Ts"] == "s"


def test_another_spec_is_refused_before_running_and_force_replaces(tmp_path, capfd):
    assert _run(["run", *DEMO, "--out", str(tmp_path)], capfd)[0] == EXIT_OK
    before = (tmp_path / "results.npz").read_bytes()
    code, printed, err = _run(
        ["run", *DEMO, "--set", "sim.t_end=0.04", "--out", str(tmp_path)], capfd
    )
    assert code == EXIT_BAD_INPUT and printed == ""
    assert err == f"ltvff: error: --out: {tmp_path} holds the results of another spec; {REFUSED}\n"
    assert (tmp_path / "results.npz").read_bytes() == before  # nothing ran, nothing written
    forced = ["run", *DEMO, "--set", "sim.t_end=0.04", "--out", str(tmp_path), "--force"]
    code, _, err = _run(forced, capfd)
    assert code == EXIT_OK and err == f"ltvff: replacing the results in {tmp_path}\n"
    assert Results.load(tmp_path / "results.npz").samples == 400  # 0.04 s at Ts = 0.1 ms
    assert _spec(tmp_path)["sim"]["t_end"] == 0.04


def test_a_folder_of_other_files_is_refused_and_force_keeps_them(tmp_path, capfd):
    (tmp_path / "notes.txt").write_text("mine")
    code, _, err = _run(["run", *DEMO, "--out", str(tmp_path)], capfd)
    assert code == EXIT_BAD_INPUT
    assert err.startswith(f"ltvff: error: --out: {tmp_path} holds other files") and REFUSED in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]
    assert _run(["run", *DEMO, "--out", str(tmp_path), "--force"], capfd)[0] == EXIT_OK
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_another_commands_folder_is_refused_before_running(tmp_path, capfd):
    assert _run(["run", *SHORT, "--out", str(tmp_path)], capfd)[0] == EXIT_OK
    code, printed, err = _run(["compare", *SHORT[:4], "--out", str(tmp_path)], capfd)
    assert code == EXIT_BAD_INPUT and "running" not in printed
    assert err == f"ltvff: error: --out: {tmp_path} holds the results of ltvff run; {REFUSED}\n"
    grid = ["--grid", "blocks.ff.zeta_s=0.1", "--workers", "0"]
    code, printed, err = _run(["sweep", *SHORT[:4], *grid, "--out", str(tmp_path)], capfd)
    assert code == EXIT_BAD_INPUT and "holds the results of ltvff run" in err
    assert not (tmp_path / "runs.jsonl").exists()


def test_compare_writes_to_its_own_default_folder(here, capfd):
    """compare's default folder is out/<scenario>_compare, apart from run's out/<scenario>."""
    taken = here / "out" / "paper_compare"
    taken.mkdir(parents=True)
    (taken / "notes.txt").write_text("mine")
    code, _, err = _run(["compare", *SHORT[:4]], capfd)
    assert code == EXIT_BAD_INPUT and "--out: out/paper_compare holds other files" in err


def test_run_variant_runs_one_variant_into_its_own_folder(here, capfd):
    code, _, _ = _run(["run", *SHORT, "--variant", "acc"], capfd)
    assert code == EXIT_OK
    folder = here / "out" / "paper_acc"
    document = _metrics(folder)
    assert document["variant"] == "acc" and document["scenario"] == "paper"
    spec = _spec(folder)
    assert spec["blocks"]["ff"]["type"] == "ff_acceleration" and "variants" not in spec
    assert spec["sim"]["name"] == "paper_acc"  # its spec.toml runs into the same folder
    # the acceleration feedforward leaves tens of nanometres in the scan (README's table: 18.6)
    assert 5e-9 < document["metrics"]["scan_max_abs_e"] < 60e-9


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--variant", "nope"], "--variant: no variant 'nope'; declared: none, acc, snap_lti,"),
        (
            ["--variant", "acc", "--set", "blocks.ff.omega_s=2000"],
            "--set blocks.ff.omega_s: no variant takes it: acc: a ff_acceleration block has no",
        ),
    ],
)
def test_run_variant_refusals(args, message, tmp_path, capfd):
    code, _, err = _run(["run", *SHORT, *args, "--out", str(tmp_path)], capfd)
    assert code == EXIT_BAD_INPUT and err.startswith(f"ltvff: error: {message}")
    assert list(tmp_path.iterdir()) == []


def test_run_variant_of_a_spec_without_variants_is_refused(tmp_path, capfd):
    code, _, err = _run(["run", *DEMO, "--variant", "fast", "--out", str(tmp_path)], capfd)
    assert code == EXIT_BAD_INPUT
    assert err.startswith("ltvff: error: --variant: the spec declares no variants")


def test_version(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out == f"ltvff {importlib.metadata.version('ltvff')}\n"


def test_a_sweep_folder_holds_the_spec_that_repeats_it(tmp_path, capfd):
    out = tmp_path / "sweep"
    grid = ["--grid", "blocks.ff.zeta_s=0.1,0.3", "--workers", "0"]
    assert _run(["sweep", *SHORT[:4], *grid, "--out", str(out)], capfd)[0] == EXIT_OK
    spec = _spec(out)
    assert spec["sweep"]["grid"] == {"blocks.ff.zeta_s": [0.1, 0.3]}
    assert spec["sim"]["t_end"] == 0.15 and spec["sim"]["name"] == "paper"
    manifest = json.loads((out / "sweep.json").read_text())
    assert {manifest["units"][key] for key in METRIC_KEYS} == {"m"}
    assert manifest["units"]["run_s"] == "s" and manifest["versions"]["ltvff"]
    # best.toml runs into out/paper_best, not over out/paper
    assert tomllib.loads((out / "best.toml").read_text())["sim"]["name"] == "paper_best"
    rows = (out / "runs.csv").read_text()
    again = ["sweep", str(out / "spec.toml"), "--workers", "0", "--out", str(out)]
    code, printed, err = _run(again, capfd)
    assert code == EXIT_OK and err == f"ltvff: replacing the results in {out}\n"
    assert "2 of 2 runs already finished" in printed  # the same sweep: nothing ran again
    assert (out / "runs.csv").read_text() == rows


def test_a_sweep_of_another_spec_is_refused_and_force_starts_afresh(tmp_path, capfd):
    grid = ["--grid", "blocks.ff.zeta_s=0.1", "--workers", "0", "--out", str(tmp_path)]
    assert _run(["sweep", *SHORT[:4], *grid], capfd)[0] == EXIT_OK
    other = [*SHORT[:4], "--set", "blocks.fb.crossover_hz=90", *grid]
    code, _, err = _run(["sweep", *other], capfd)
    assert code == EXIT_BAD_INPUT
    assert err == f"ltvff: error: --out: {tmp_path} holds the results of another spec; {REFUSED}\n"
    code, printed, err = _run(["sweep", *other, "--force"], capfd)
    assert code == EXIT_OK and "already finished" not in printed  # its run ran anew
    journal = (tmp_path / "runs.jsonl").read_text().splitlines()
    assert len(journal) == 1  # the other spec's row is gone
    assert _spec(tmp_path)["blocks"]["fb"]["crossover_hz"] == 90
