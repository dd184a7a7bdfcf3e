"""The study resolved once against the built system: what the job, its metrics, figures and
recording read; the modules a scenario's parts moved to, and their old names."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from ltvff import jobs
from ltvff.drawing import Drawer
from ltvff.job_figures import bode_ahead, run_figures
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


def test_the_bode_figure_drawn_ahead_is_the_one_drawn_after_the_run(tmp_path) -> None:
    """bode.png needs no run: taken from the spec before the build, it is the figure the
    run's figures would hold (the plant's bind keeps the declared block)."""
    spec = load_scenario(None, [value for value in SHORT if value != "--set"])
    (ahead,) = bode_ahead(spec, tmp_path)
    outcome = measure(spec, study_settings(spec), "python")
    assert outcome.study is not None and outcome.results is not None
    (after,) = [
        t for t in run_figures(outcome.study, outcome.results, tmp_path) if t.drawing == "bode"
    ]
    assert (ahead.drawing, ahead.path, ahead.args[1]) == (after.drawing, after.path, after.args[1])
    for field in ("freqs_hz", "positions", "response"):
        assert np.array_equal(getattr(ahead.args[0], field), getattr(after.args[0], field))
    assert (ahead.args[0].nyquist_hz, ahead.args[0].modes) == (10**4 / 2, after.args[0].modes)
    without = run_figures(outcome.study, outcome.results, tmp_path, bode=False)
    assert [t.drawing for t in without] == [
        t.drawing
        for t in run_figures(outcome.study, outcome.results, tmp_path)
        if t.drawing != "bode"
    ]


@pytest.mark.parametrize(
    ("scenario", "overrides"),
    [
        ("stage_demo", []),  # no study plant
        (None, ["blocks.plant.n_modes=0.5"]),  # a plant its build refuses
        (None, ["study.plant='setpoint'"]),  # not a beam plant: resolve_study says so
        (None, ["sim.Ts=-1"]),  # a sample time the build refuses
    ],
)
def test_no_bode_figure_is_drawn_ahead_where_the_spec_cannot_say(scenario, overrides) -> None:
    assert bode_ahead(load_scenario(scenario, overrides), Path("unused")) == []


def test_a_run_submits_its_bode_figure_before_the_build(tmp_path, monkeypatch) -> None:
    batches: list[list[str]] = []
    built: list[int] = []
    submit, check = Drawer.submit, jobs.check_run

    def recorded(self, tasks):
        batches.append([task.drawing for task in tasks])
        submit(self, tasks)

    def checked(variant):
        built.append(len(batches))
        return check(variant)

    monkeypatch.setattr(Drawer, "submit", recorded)
    monkeypatch.setattr(jobs, "check_run", checked)
    spec = load_scenario(None, [value for value in SHORT if value != "--set"])
    outcome = run_job(spec, tmp_path, rerun=False)
    assert built == [1] and batches[0] == ["bode"] and "bode" not in batches[1]
    assert [path.name for path in outcome.files].count("bode.png") == 1
