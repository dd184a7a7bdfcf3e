"""Which figures a run and a comparison write, named and titled from the resolved study: the
paper's figure names and "Fig. N" titles only for the paper's study. Each is a FigureTask, its
data computed here, for ltvff.drawing to draw (this module imports no matplotlib)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from blocks import Results
from ltvff.bode import bode_response
from ltvff.drawing import FigureTask
from ltvff.settings import StudySettings, paper_study
from ltvff.study import ResolvedStudy, StudyPlant, logged
from plants.compliance import static_compliance

BODE_POSITIONS = (0.0, 0.1, 0.2, 0.3)
SETPOINT_COLUMNS = 5  # a 4th-order setpoint's reference: position and four derivatives
PAPER_VARIANTS = ("snap_lti", "resonant_ltv")  # Fig. 8b's
REFERENCE_VARIANT = "acc"  # Fig. 8a draws the forces beyond its


def paper_figure(paper: bool, number: int, stem: str, title: str) -> tuple[str, str]:
    """Title and file name of a figure the paper has: 'Fig. N: ...' in figN_STEM.png for the
    paper's study, else the plain title in STEM.png."""
    if paper:
        return f"Fig. {number}: {title}", f"fig{number}_{stem}.png"
    return title, f"{stem}.png"


def _setpoint_figure(study: ResolvedStudy, results: Results, out: Path) -> list[FigureTask]:
    """The setpoint and its derivatives (Fig. 7), when the study's setpoint logs all five."""
    reference = None if study.setpoint is None else results.get(study.setpoint)
    if reference is None or reference.shape[1:] != (SETPOINT_COLUMNS,):
        return []
    assert study.scan is not None
    title, name = paper_figure(
        study.paper, 7, "setpoint", f"setpoint and its derivatives ({study.setpoint})"
    )
    return [FigureTask("setpoint", (results.t, reference, study.scan, title), out / name)]


def _plant_figures(
    study: ResolvedStudy, plant: StudyPlant, results: Results, out: Path
) -> list[FigureTask]:
    """The compliance along the POI trajectory (Fig. 6, when r_p is logged) and bode.png."""
    tasks = []
    if plant.poi in results:
        r_p = results[plant.poi]
        beam, _ = plant.block.frozen_model()
        title, name = paper_figure(
            study.paper, 6, "compliance", "compliance at the moving point of interest"
        )
        compliance = static_compliance(beam, r_p)
        arguments = (results.t, r_p, compliance, title)
        tasks.append(FigureTask("compliance_over_trajectory", arguments, out / name))
    bode = bode_response(plant.block, BODE_POSITIONS, study.Ts)
    tasks.append(FigureTask("bode", (bode, plant.path), out / "bode.png"))
    return tasks


def run_figures(study: ResolvedStudy, results: Results, out: Path) -> list[FigureTask]:
    """error.png, the setpoint and compliance figures and bode.png of a study's run (paper
    names and titles only for the paper's study)."""
    assert study.scan is not None
    error = logged(results, study.error, "study.error")
    title = f"Tracking error {study.error} of {study.name}"
    arguments = (results.t, {study.name: error}, study.scan, title, study.error)
    tasks = [FigureTask("tracking_error", arguments, out / "error.png")]
    tasks += _setpoint_figure(study, results, out)
    if study.plant is not None:
        tasks += _plant_figures(study, study.plant, results, out)
    return tasks


def signal_figures(name: str, results: Results, out: Path) -> list[FigureTask]:
    """signals.png: every logged signal of a run without a [study] (none when nothing is
    logged)."""
    if not len(results):
        return []
    plain = Results(results.t, results.signals)  # the signals, without the metadata
    return [FigureTask("logged_signals", (plain, f"Logged signals of {name}"), out / "signals.png")]


def compare_figures(
    settings: StudySettings,
    runs: Mapping[str, Results],
    scan: tuple[float, float],
    out: Path,
) -> list[FigureTask]:
    """error_all.png of every variant's run; for the paper's study fig8b_error.png (snap_lti
    and resonant_ltv) and fig8a_feedforward.png (their forces beyond acc)."""
    t = next(iter(runs.values())).t
    errors = {name: logged(r, settings.error, "study.error") for name, r in runs.items()}
    tasks = [FigureTask("error_all", (t, errors, scan, settings.error), out / "error_all.png")]
    paper = [name for name in PAPER_VARIANTS if name in runs]
    if not (paper and paper_study(settings)):
        return tasks
    title = f"Fig. 8b: tracking error {settings.error} of {' and '.join(paper)}"
    shown = {n: errors[n] for n in paper}
    arguments = (t, shown, scan, title, settings.error)
    tasks.append(FigureTask("tracking_error", arguments, out / "fig8b_error.png"))
    if REFERENCE_VARIANT not in runs:
        return tasks

    def force(name: str) -> np.ndarray:
        return logged(runs[name], settings.feedforward or "", "study.feedforward")

    arguments = (t, {n: force(n) for n in paper}, force(REFERENCE_VARIANT), scan)
    tasks.append(FigureTask("feedforward_difference", arguments, out / "fig8a_feedforward.png"))
    return tasks
