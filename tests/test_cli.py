"""The `ltvff` command: exit codes, files written, one-line errors without tracebacks."""

from __future__ import annotations

import numpy as np
import pytest

from blocks import Results
from ltvff.cli import EXIT_BAD_INPUT, EXIT_NUMERICAL, EXIT_OK, main
from ltvff.scenario import packaged_scenario

SHORT = ["--set", "blocks.setpoint.distance=0.01", "--set", "sim.t_end=0.15", "--no-rerun"]
DEMO = [str(packaged_scenario("stage_demo.toml")), "--set", "sim.t_end=0.05", "--no-rerun"]


def test_run_writes_results_of_the_shipped_scenario(tmp_path, capsys):
    assert main(["run", *SHORT, "--out", str(tmp_path)]) == EXIT_OK
    results = Results.load(tmp_path / "results.npz")
    assert results.samples == 1500
    assert results.metadata["spec"]["sim"]["t_end"] == 0.15
    assert "ns/sample" in capsys.readouterr().out


def test_python_mode_gives_the_same_results(tmp_path):
    assert main(["run", *DEMO, "--out", str(tmp_path / "c")]) == EXIT_OK
    assert main(["run", *DEMO, "--python", "--out", str(tmp_path / "p")]) == EXIT_OK
    compiled, python = (Results.load(tmp_path / m / "results.npz") for m in "cp")
    for name in compiled:
        np.testing.assert_array_equal(compiled[name], python[name])


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (["run", "--set", "blocks.fb.crossover=3"], "blocks.fb.crossover"),
        (["run", "--set", "blocks.nope.x=3"], "blocks.nope.x"),
        (["run", "--set", "sim.Ts=-1"], "sim.Ts"),
        (["run", "--set", "sim.t_end"], "KEY=VALUE"),
        (["check", "no/such/spec.toml"], "no/such/spec.toml"),
        (["blocks", "nosuchtype"], "nosuchtype"),
    ],
)
def test_bad_input_exits_non_zero_naming_the_key(args, named, capsys):
    assert main(args) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert named in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_numerical_failure_keeps_partial_results(tmp_path, capsys):
    spec = tmp_path / "bad.toml"
    spec.write_text(
        'connect = ["one.y -> div.u1", "t.y -> div.u2"]\n'
        "[sim]\nTs = 1e-3\nt_end = 0.2\n"
        '[blocks.one]\ntype = "constant"\n'
        '[blocks.t]\ntype = "ramp"\ninitial = -0.1\n'
        '[blocks.div]\ntype = "product"\nops = "*/"\n'
    )
    assert main(["run", str(spec), "--no-rerun", "--out", str(tmp_path / "out")]) == EXIT_NUMERICAL
    err = capsys.readouterr().err
    assert "div.y" in err and "sample 100" in err and "Traceback" not in err
    assert Results.load(tmp_path / "out" / "results.npz").samples == 100


def test_check_and_blocks(capsys):
    assert main(["check", str(packaged_scenario())]) == EXIT_OK
    assert "ok, 8 blocks" in capsys.readouterr().out
    assert main(["blocks", "sum"]) == EXIT_OK
    out = capsys.readouterr().out
    assert "signs: text, default '++'" in out and "inputs: u1[1], u2[1]" in out


def test_help_exits_zero(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    assert "run" in capsys.readouterr().out


@pytest.mark.parametrize("command", ["run", "compare", "sweep"])
def test_an_output_folder_that_cannot_be_made_is_refused_before_running(command, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")  # a file where the folder's parent should be
    extra = ["--grid", "blocks.ff.zeta_s=0.1,0.2"] if command == "sweep" else []
    assert main([command, *extra, "--out", str(blocker / "out")]) == EXIT_BAD_INPUT
    error = capsys.readouterr().err
    assert error.startswith("ltvff: error: --out: cannot create the output folder")
    assert "Traceback" not in error


@pytest.mark.parametrize("command", ["run", "compare", "sweep", "learn", "bode"])
def test_a_command_refused_before_running_makes_no_output_folder(command, tmp_path, capsys):
    """A value the checks refuse stops the command before it touches --out (nor its parents)."""
    extra = {"sweep": ["--grid", "blocks.ff.omega_s=2000,3000"], "bode": ["--loop", "err.y"]}
    extra = extra.get(command, [])
    out = tmp_path / "new" / "out"
    args = [command, *extra, "--set", "blocks.ff.zeta_s=abc", "--out", str(out)]
    assert main(args) == EXIT_BAD_INPUT
    assert "blocks.ff.zeta_s" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_an_existing_file_is_no_output_folder(tmp_path, capsys):
    taken = tmp_path / "file"
    taken.write_text("")
    assert main(["run", "--out", str(taken)]) == EXIT_BAD_INPUT
    error = capsys.readouterr().err
    assert error.startswith(f"ltvff: error: --out: cannot create the output folder {taken}: File")


def test_check_names_what_it_checked_and_takes_shipped_names(capsys):
    assert main(["check"]) == EXIT_OK
    out = capsys.readouterr().out.splitlines()
    assert out[0].endswith("ok, 8 blocks, 12 signals (9 logged), Ts = 0.0001 s, t_end = 0.34 s")
    assert out[1].startswith("  study: scanning interval [0.05, 0.25] s, T_w = 0.01 s; reads err.y")
    assert out[2].startswith("  variants: none, acc, snap_lti,")
    assert out[3] == "  output folder: out/paper (without --out)" and len(out) == 4
    assert main(["check", "stage_demo"]) == EXIT_OK
    assert "stage_demo.toml: ok, 4 blocks" in capsys.readouterr().out
    assert main(["check", "--set", "blocks.ff.omega_s=2500"]) == EXIT_OK
    assert "--set blocks.ff.omega_s=2500 not applied to: none (" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("override", "named"),
    [
        ("study.T_w=-1", "study.T_w: must be a positive number"),
        ("study.T_w=0.5", "study.T_w: the window T_w = 0.5 s is longer than the run"),
        ("study.T_w=0.3", "study.T_w: the window T_w = 0.3 s is longer than the scanning"),
        ("study.T_w=1.5e-4", "study.T_w: must be a positive multiple of Ts"),
        ("study.scan_interval=[0.1, 0.5]", "study.scan_interval: the scanning interval [0.1, 0.5]"),
        ("sim.t_end=0.2", "sim.t_end: the scanning interval [0.05, 0.25] s does not lie inside"),
        ("study.error=nope.y", "study.error: no signal 'nope.y'"),
        ('sim.log=["err.y", "setpoint.ref", "poi.r_p"]', "sim.log: study.feedforward reads 'ff.u'"),
        ("variants.acc.blocks.ff.type=nope", "variants.acc.blocks.ff.type: unknown block type"),
        ("blocks.ff.omega_sx=1", "blocks.ff.omega_sx: unknown parameter 'omega_sx'"),
    ],
)
def test_check_refuses_what_run_compare_or_sweep_would(override, named, capsys):
    assert main(["check", "--set", override]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.startswith(f"ltvff: error: {named}") and "Traceback" not in err


def test_check_refuses_a_run_without_a_length_as_run_does(tmp_path, capsys):
    spec = tmp_path / "no_end.toml"
    spec.write_text('[sim]\nTs = 1e-3\n[blocks.r]\ntype = "ramp"\n')
    for command in (["check", str(spec)], ["run", str(spec), "--out", str(tmp_path / "o")]):
        assert main(command) == EXIT_BAD_INPUT
        assert "ltvff: error: sim.t_end: missing: the run length" in capsys.readouterr().err


def test_check_shipped_names_unknown(capsys):
    assert main(["check", "papr"]) == EXIT_BAD_INPUT
    assert "ltvff: error: papr: no such spec file, nor a shipped scenario of that name; " in (
        capsys.readouterr().err
    )


def test_compare_keys_a_variants_mistake_under_it_before_running(tmp_path, capsys):
    args = ["compare", "--set", "variants.snap_ltv.blocks.ff.type=nope", "--out", str(tmp_path)]
    assert main(args) == EXIT_BAD_INPUT
    captured = capsys.readouterr()
    assert captured.err.startswith("ltvff: error: variants.snap_ltv.blocks.ff.type: unknown")
    assert "running" not in captured.out  # no variant ran: the check comes first


def test_run_refuses_a_study_signal_left_out_of_the_log_before_running(tmp_path, capsys):
    logged = 'sim.log=["ff.u", "setpoint.ref", "poi.r_p"]'
    assert main(["run", *SHORT, "--set", logged, "--out", str(tmp_path)]) == EXIT_BAD_INPUT
    assert capsys.readouterr().err.startswith("ltvff: error: sim.log: study.error reads 'err.y'")
    assert not (tmp_path / "results.npz").exists()
