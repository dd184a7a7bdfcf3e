"""Overrides act on what runs: on top of every variant whose blocks declare the key, the others
noted, a key no variant takes refused; variant mistakes keyed under the variant; shipped
scenarios by name."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from blocks import BuildError
from ltvff.jobs import compare_job
from ltvff.overrides import override_lines, override_notes
from ltvff.scenario import load_scenario, packaged_scenario
from ltvff.study import check_run
from ltvff.variants import variants

ROOT = Path(__file__).resolve().parents[2]
ADVANCE0 = ROOT / "benchmarks" / "scenarios" / "paper_advance0.toml"
RESONANT = ("resonant_ltv", "resonant_ltv_printed")  # the variants whose ff declares omega_s


def quiet(_: str) -> None:
    """A report that prints nothing."""


def test_overrides_apply_on_top_of_every_variant_that_declares_the_key() -> None:
    spec = load_scenario(None, ["blocks.ff.omega_s=2500", "sim.t_end=0.2", "study.T_w=0.005"])
    found = variants(spec)
    for name, variant in found.items():
        data = variant.spec.data
        assert data["sim"]["t_end"] == 0.2 and data["study"]["T_w"] == 0.005  # every variant
        if name in RESONANT:
            assert data["blocks"]["ff"]["omega_s"] == 2500 and not variant.not_applied
        else:
            assert "omega_s" not in data["blocks"]["ff"]
            why = variant.not_applied["blocks.ff.omega_s"]
            assert f"a {data['blocks']['ff']['type']} block has no parameter 'omega_s'" in why
    assert found["resonant_ltv_printed"].spec.data["blocks"]["ff"]["k1_form"] == "printed"
    lines = override_lines(override_notes(spec.overrides, found))
    assert lines[0] == (
        "- --set blocks.ff.omega_s=2500 not applied to: "
        + ", ".join(
            f"{name} (a {found[name].spec.data['blocks']['ff']['type']} block has no parameter "
            "'omega_s')"
            for name in found
            if name not in RESONANT
        )
    )
    assert lines[1:] == [
        "- --set sim.t_end=0.2 applied to every variant",
        "- --set study.T_w=0.005 applied to every variant",
    ]


def test_overrides_apply_in_order_so_a_new_type_decides_what_follows() -> None:
    spec = load_scenario(None, ["blocks.ff.type=ff_resonant_ltv", "blocks.ff.zeta_s=0.3"])
    for variant in variants(spec).values():
        assert variant.spec.data["blocks"]["ff"]["type"] == "ff_resonant_ltv"
        assert variant.spec.data["blocks"]["ff"]["zeta_s"] == 0.3 and not variant.not_applied


@pytest.mark.parametrize(
    ("overrides", "key", "message"),
    [
        (["blocks.ff.omega_sx=1"], "--set blocks.ff.omega_sx", "no variant takes it: none: a"),
        (["sim.dt=1"], "--set sim.dt", "sim has no key 'dt'"),
    ],
)
def test_an_override_that_no_variant_takes_is_refused(overrides, key, message) -> None:
    spec = load_scenario(None, overrides)
    with pytest.raises(BuildError, match=message) as error:
        variants(spec)
    assert error.value.key == key


@pytest.mark.parametrize(
    ("override", "variant", "key"),
    [
        ("variants.acc.blocks.ff.type=nope", "acc", "variants.acc.blocks.ff.type"),
        ("variants.snap_lti.blocks.ff.r_nominal=2.0", "snap_lti", "variants.snap_lti.blocks.ff"),
        ("blocks.ff.omega_s=-5", "resonant_ltv", "blocks.ff.omega_s"),  # the --set's own value
        ("blocks.fb.crossover_hz=abc", "acc", "blocks.fb.crossover_hz"),  # a table of the base
    ],
)
def test_a_variants_mistake_is_keyed_where_it_lies(override, variant, key) -> None:
    found = variants(load_scenario(None, [override]))
    with pytest.raises(BuildError) as error:
        check_run(found[variant])
    assert error.value.key is not None and error.value.key.startswith(key)


def test_shipped_scenarios_by_name(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # no such files here
    assert load_scenario("stage_demo").source == str(packaged_scenario("stage_demo.toml"))
    assert load_scenario("paper.toml").source == str(packaged_scenario())
    with pytest.raises(BuildError, match="shipped: paper, stage_demo") as error:
        load_scenario("papr")
    assert error.value.key == "papr"
    (tmp_path / "paper.toml").write_text(packaged_scenario("stage_demo.toml").read_text())
    assert load_scenario("paper.toml").source == "paper.toml"  # a file here comes first


def _three_variants(spec):
    """The spec with three of its variants: the shape of the check at a third of its cost."""
    spec.data["variants"] = {
        k: spec.data["variants"][k] for k in ("none", "snap_lti", *RESONANT[:1])
    }
    return spec


def test_compare_with_set_gives_the_scenario_that_declares_the_same(tmp_path) -> None:
    """`ltvff compare --set blocks.ff.advance=0` is the table of paper_advance0.toml: the
    override reaches every variant's feedforward (all land near 60 nm)."""
    overridden = _three_variants(load_scenario(None, ["blocks.ff.advance=0"]))
    declared = _three_variants(load_scenario(ADVANCE0))
    mine = compare_job(overridden, tmp_path / "set", report=quiet)
    theirs = compare_job(declared, tmp_path / "declared", report=quiet)
    assert mine["variants"] == theirs["variants"]
    for name in ("snap_lti", "resonant_ltv"):
        assert 55e-9 < mine["variants"][name]["scan_max_abs_e"] < 65e-9
    assert mine["overrides"] == [{"set": "blocks.ff.advance=0", "not_applied": {}}]
    written = json.loads((tmp_path / "set" / "comparison.json").read_text())
    assert written["overrides"] == mine["overrides"]
    table = (tmp_path / "set" / "comparison.md").read_text()
    assert table.endswith("\n\n- --set blocks.ff.advance=0 applied to every variant\n")
