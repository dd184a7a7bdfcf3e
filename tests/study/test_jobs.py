"""End to end on a shortened paper scenario: `ltvff run` and `ltvff compare` and their files."""

from __future__ import annotations

import json
import tomllib

import pytest

from blocks import Results
from ltvff.cli import EXIT_BAD_INPUT, EXIT_OK, main
from ltvff.metrics import METRIC_KEYS

SHORT = ["--set", "blocks.setpoint.distance=0.01", "--set", "sim.t_end=0.15"]
HEADER = {"scenario", "samples", "Ts", "scan_interval", "timing"}
PROVENANCE = {"overrides", "variant", "versions", "units"}
TIMING = {"build_s", "compile_s", "run_s"}


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    out = tmp_path_factory.mktemp("compare")
    assert main(["compare", *SHORT, "--out", str(out)]) == EXIT_OK
    return out, json.loads((out / "comparison.json").read_text())


def test_run_writes_every_file_with_the_schema(tmp_path):
    assert main(["run", *SHORT, "--out", str(tmp_path)]) == EXIT_OK
    for name in (
        "spec.toml",
        "results.npz",
        "metrics.json",
        "recording.rrd",
        "fig6_compliance.png",
        "fig7_setpoint.png",
        "error.png",
        "bode.png",
    ):
        assert (tmp_path / name).stat().st_size > 0, name
    document = json.loads((tmp_path / "metrics.json").read_text())
    assert set(document) == HEADER | PROVENANCE | {"metrics"}
    assert document["scenario"] == "paper" and document["samples"] == 1500
    assert set(document["timing"]) == TIMING and set(document["metrics"]) == set(METRIC_KEYS)
    t0, t1 = document["scan_interval"]
    assert 0.05 <= t0 < t1 < 0.15
    assert Results.load(tmp_path / "results.npz").samples == 1500


def test_compare_writes_the_table_and_the_figures(compared):
    out, document = compared
    assert set(document) == HEADER | PROVENANCE | {"variants", "peak_feedforward_N"}
    assert document["variant"] is None  # every variant ran
    assert tomllib.loads((out / "spec.toml").read_text())["sim"]["t_end"] == 0.15
    assert document["overrides"] == [
        {"set": "blocks.setpoint.distance=0.01", "not_applied": {}},
        {"set": "sim.t_end=0.15", "not_applied": {}},
    ]
    assert list(document["variants"]) == [
        "none",
        "acc",
        "snap_lti",
        "snap_ltv",
        "compliance_ltv",
        "resonant_ltv",
        "resonant_ltv_printed",
        "optimal",
    ]
    for metrics in document["variants"].values():
        assert set(metrics) == set(METRIC_KEYS)
    peaks = document["peak_feedforward_N"]
    assert list(peaks) == list(document["variants"]) and peaks["none"] == 0.0
    rigid_body = 7750.0 * 1e-4 * 0.6 * 5.0  # rho A L a_max of Table I and the setpoint [N]
    assert peaks["acc"] == pytest.approx(rigid_body, rel=0.01)
    table = (out / "comparison.md").read_text()
    assert table.count("\n| ") == 9  # heading and eight variants
    assert "| peak ff force [N] |" in table
    for name in ("fig8a_feedforward.png", "fig8b_error.png", "error_all.png"):
        assert (out / name).stat().st_size > 0


def test_variants_rank_as_the_paper_says(compared):
    """With feedforward advanced by Ts/2: resonant_ltv < snap_lti < acc < none in the scan."""
    scan = {name: m["scan_max_abs_e"] for name, m in compared[1]["variants"].items()}
    assert scan["resonant_ltv"] < scan["snap_lti"] < scan["acc"] < scan["none"]
    assert scan["resonant_ltv_printed"] > scan["resonant_ltv"]


def test_run_variant_measures_what_compare_measures_of_it(compared, tmp_path):
    """`ltvff run --variant NAME` runs the variant compare runs: the same numbers."""
    assert main(["run", *SHORT, "--variant", "snap_lti", "--no-rerun", "--out", str(tmp_path)]) == 0
    document = json.loads((tmp_path / "metrics.json").read_text())
    assert document["variant"] == "snap_lti"
    assert document["metrics"] == compared[1]["variants"]["snap_lti"]


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (["run", "--set", "study.T_w=-1"], "study.T_w"),
        (["run", "--set", "study.error=nope.y"], "study.error"),
        (
            ["run", "--set", "blocks.ff.omega_s=1e9", "--set", "blocks.poi.r0=0.25"],
            "blocks.ff.omega_s",
        ),
        (["compare", "--set", "variants.acc.blocks.ff.type=nope"], "type"),
        (["run", "--set", "blocks.fb.crossover_hz=abc"], "blocks.fb.crossover_hz"),
    ],
)
def test_bad_specs_exit_non_zero_naming_the_key(args, named, capsys, tmp_path):
    quiet = ["--no-rerun"] if args[0] == "run" else []
    assert main([*args, *SHORT, "--out", str(tmp_path), *quiet]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert named in err and "Traceback" not in err
