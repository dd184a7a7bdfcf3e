"""The study resolved once against the built system: what the job, its metrics, figures and
recording read; the modules a scenario's parts moved to, and their old names."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from ltvff import jobs
from ltvff.jobs import measure, run_job
from ltvff.scenario import load_scenario
from ltvff.settings import study_settings
from ltvff.study import ResolvedStudy, resolve_study

ROOT = Path(__file__).resolve().parents[2]
SHORT = ["--set", "blocks.setpoint.distance=0.01", "--set", "sim.t_end=0.15"]


def test_the_paper_study_resolves_its_plant_signals_and_interval() -> None:
    spec = load_scenario()
    study = resolve_study(study_settings(spec), spec.build(mode="python"))
    assert study.scan == pytest.approx((0.05, 0.25), rel=1e-12)
    assert (study.error, study.feedforward, study.setpoint) == ("err.y", "ff.u", "setpoint.ref")
    assert study.window == 0.01 and study.paper and (study.name, study.Ts) == ("paper", 1e-4)
    assert study.plant is not None
    assert (study.plant.path, study.plant.poi) == ("plant", "poi.r_p")
    assert study.plant.forces == ("force.y", "ff.u", "fb.u")
    assert study.plant.block.type_name == "modal_beam"
    assert dict(study.reads) == {
        "err.y": "study.error",
        "ff.u": "study.feedforward",
        "setpoint.ref": "study.setpoint",
        "poi.r_p": "study.plant",
    }
    assert study.titles["poi.r_p"] == "POI position on the beam r_p [m]"
    assert study.titles["fb.u"] == "force fb.u [N]"
    assert set(study.titles) <= set(study.logged)


def test_a_plain_diagram_resolves_to_no_interval_and_its_titles() -> None:
    spec = load_scenario("stage_demo")
    study = resolve_study(study_settings(spec), spec.build(mode="python"))
    assert study.scan is None and study.plant is None and study.setpoint is None
    assert dict(study.titles) == {"err.y": "tracking error e [m]"}


def test_a_run_resolves_its_study_once_after_the_build(tmp_path, monkeypatch) -> None:
    """The check before the run resolves the check build's study, the run its own; the
    metrics, figures and recording read that one object."""
    resolved: list[ResolvedStudy] = []

    def counted(settings, system):
        resolved.append(resolve_study(settings, system))
        return resolved[-1]

    monkeypatch.setattr(jobs, "resolve_study", counted)
    spec = load_scenario(None, [value for value in SHORT if value != "--set"])
    outcome = run_job(spec, tmp_path, rerun=False)
    assert len(resolved) == 1 and outcome.study is resolved[0]
    assert outcome.scan == resolved[0].scan
    assert {path.name for path in outcome.files} >= {
        "error.png",
        "fig6_compliance.png",
        "fig7_setpoint.png",
        "bode.png",
    }


def test_measure_hands_the_resolved_study_to_the_loggers() -> None:
    spec = load_scenario("stage_demo", ["sim.t_end=0.01"])
    seen: list[ResolvedStudy] = []
    outcome = measure(spec, study_settings(spec), "python", lambda study: seen.append(study) or [])
    assert seen == [outcome.study] and outcome.metrics is None


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    found = {
        alias.name
        for node in ast.walk(tree)
        if isinstance(node, ast.Import)
        for alias in node.names
    }
    return found | {
        node.module or "" for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)
    }


def test_the_figures_draw_without_the_plant_models() -> None:
    """ltvff.figures draws arrays and asks a plant block for its response: no plants import."""
    assert not {
        name for name in _imports(ROOT / "ltvff" / "figures.py") if name.startswith("plants")
    }


@pytest.mark.parametrize(
    ("module", "name", "new"),
    [
        ("ltvff.jobs", "paper_study", "ltvff.settings"),
        ("ltvff.jobs", "BODE_POSITIONS", "ltvff.job_figures"),
        ("ltvff.cli", "command_run", "ltvff.commands.run"),
        ("ltvff.cli", "block_summary", "ltvff.commands.blocks"),
    ],
)
def test_names_that_moved_still_import_with_a_warning(module: str, name: str, new: str) -> None:
    import importlib

    with pytest.warns(DeprecationWarning, match=new):
        found = getattr(importlib.import_module(module), name)
    target = "run" if name.startswith("command_") else name
    assert found is getattr(importlib.import_module(new), target)


STUDY_NAMES = [
    "DEFAULT_SCENARIO",
    "ON_GRID",
    "SECTIONS",
    "STUDY_KEYS",
    "StudySettings",
    "Variant",
    "assignment_text",
    "base_variant",
    "block_params",
    "check_logged",
    "check_run",
    "check_scenario",
    "check_study",
    "key_problem",
    "load_scenario",
    "logged",
    "override_lines",
    "override_notes",
    "packaged_scenario",
    "plant_block",
    "refusals_text",
    "refuse_untaken",
    "scan_interval",
    "scenario_path",
    "shipped_scenarios",
    "study_settings",
    "study_signals",
    "variants",
]


def test_the_study_module_keeps_every_name_it_had() -> None:
    import ltvff.study

    missing = [name for name in STUDY_NAMES if not hasattr(ltvff.study, name)]
    assert not missing
    assert set(STUDY_NAMES) <= set(ltvff.study.__all__)
