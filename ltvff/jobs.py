"""The two jobs of the command line: run one scenario into files, compare its variants.

`run` writes results.npz, metrics.json, recording.rrd and the figures into its folder;
`compare` writes comparison.json, comparison.md and overlay figures. Files are written
atomically; a run that stops numerically still writes what it computed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from blocks import Logger, LtvffError, Results, SimulationError, Spec, System
from blocks.files import write_text_atomic
from blocks.sampling import spec_samples
from ltvff import figures
from ltvff.metrics import comparison_document, error_metrics, metrics_document, write_json
from ltvff.study import (
    StudySettings,
    check_run,
    check_study,
    logged,
    override_lines,
    override_notes,
    plant_block,
    study_settings,
    variants,
)

if TYPE_CHECKING:
    from ltvff.recording import RerunRecording

BODE_POSITIONS = (0.0, 0.1, 0.2, 0.3)
METRIC_HEADINGS = (
    ("scan_max_abs_e", "scan max abs e [nm]"),
    ("scan_rms_e", "scan RMS e [nm]"),
    ("scan_max_abs_ma", "scan max abs MA [nm]"),
    ("scan_max_msd", "scan max MSD [nm]"),
    ("max_abs_e", "max abs e [nm]"),
)


@dataclass
class Outcome:
    """One variant's run: its results (possibly partial), metrics, or why it failed."""

    system: System | None = None
    results: Results | None = None
    metrics: dict[str, float] | None = None
    scan: tuple[float, float] | None = None
    error: str | None = None
    files: list[Path] = field(default_factory=list)


def measure(
    spec: Spec,
    settings: StudySettings,
    mode: str = "compiled",
    loggers: Callable[[System], list[Logger]] | None = None,
) -> Outcome:
    """Build, run and measure one spec for its sim.t_end (refused before the build when it is
    missing or too many samples); a numerical stop is an outcome, not an exception."""
    samples = spec_samples(spec.sim())
    system = spec.build(mode=mode)
    studied = "study" in spec.data  # a plain diagram has no error signal to measure
    outcome = Outcome(system=system, scan=check_study(settings, system) if studied else None)
    try:
        outcome.results = system.run(samples=samples, loggers=loggers(system) if loggers else [])
    except SimulationError as exc:
        outcome.results, outcome.error = exc.results, str(exc)
        return outcome
    if not studied:
        return outcome
    error = logged(outcome.results, settings.error, "study.error")
    outcome.metrics = error_metrics(outcome.results.t, error, outcome.scan, settings.T_w)
    return outcome


def _recording(
    settings: StudySettings, path: Path, made: list[RerunRecording]
) -> Callable[[System], list[Logger]]:
    """The loggers of `ltvff run`: a rerun recording to `path` with the beam view when there is
    a plant, kept in `made` so that it can be shown to a viewer once every file is written."""

    def make(system: System) -> list[Logger]:
        from ltvff.recording import BeamPoints, BeamView, RerunRecording

        plant = plant_block(settings, system)
        beam = None
        if plant is not None and f"{settings.plant}.shape" in system.logged:
            name = settings.plant
            r_p = system.source_of(name, "r_p")
            beam = BeamView(
                shape=f"{name}.shape",
                positions=plant.display_positions(),
                exaggeration=settings.exaggeration,
                rigid=f"{name}.y_rb",
                points=(
                    BeamPoints(f"{name}.y", r_p, "POI"),
                    BeamPoints(f"{name}.y_sensors", plant.sensors, "sensors"),
                ),
            )
        made.append(RerunRecording(path, beam=beam))
        return made[-1:]

    return make


def run_job(
    spec: Spec,
    out: Path,
    mode: str = "compiled",
    rerun: bool = True,
    spawn: bool = False,
    connect: str | None = None,
) -> Outcome:
    """`ltvff run`: results.npz, recording.rrd, and for a spec with a [study] metrics.json and
    the figures, in `out`; then the recording sent to a viewer, spawned or the one at
    `connect`, when asked: every file is written before a viewer is contacted."""
    settings = study_settings(spec)
    viewer = spawn or connect is not None
    if viewer:
        _check_viewer(rerun, spawn, connect)
    made: list[RerunRecording] = []
    loggers = _recording(settings, out / "recording.rrd", made) if rerun else None
    outcome = measure(spec, settings, mode, loggers)
    results = outcome.results
    assert results is not None and outcome.system is not None
    outcome.files.append(results.save(out / "results.npz"))
    outcome.files += [recording.path for recording in made if recording.path is not None]
    if outcome.error is not None:
        raise SimulationError(outcome.error, results=results)
    if outcome.metrics is not None and outcome.scan is not None:
        _write_study(spec, settings, outcome, out)
    if viewer:
        _show(made[0], spawn, connect, out)
    return outcome


def _check_viewer(rerun: bool, spawn: bool, connect: str | None) -> None:
    """Refuse, before the run, a viewer that cannot be had: no recording to send it, no display
    to spawn it on, a URL rerun does not accept."""
    from ltvff.recording import check_display, viewer_url

    if not rerun:
        raise LtvffError(
            "a viewer is sent the run's recording, which --no-rerun leaves out: drop one",
            "--no-rerun",
        )
    try:
        viewer_url(spawn, connect)
        if spawn:
            check_display()
    except LtvffError as exc:
        raise LtvffError(exc.message, f"--{exc.key}") from None


def _show(recording: RerunRecording, spawn: bool, connect: str | None, out: Path) -> None:
    """Send the written recording to the viewer; a viewer not reached is an error that says
    where the files are."""
    try:
        recording.show(spawn=spawn, connect=connect)
    except LtvffError as exc:
        raise LtvffError(f"{exc.message}; the results are in {out}", f"--{exc.key}") from None


def _write_study(spec: Spec, settings: StudySettings, outcome: Outcome, out: Path) -> None:
    """metrics.json and the figures of a study's run."""
    results = outcome.results
    assert results is not None and outcome.system is not None and outcome.metrics is not None
    assert outcome.scan is not None
    document = metrics_document(
        spec.name,
        results.samples,
        outcome.system.Ts,
        outcome.scan,
        results.metadata["timing"],
        outcome.metrics,
    )
    outcome.files.append(write_json(out / "metrics.json", document))
    outcome.files += _run_figures(settings, outcome, out)


def _run_figures(settings: StudySettings, outcome: Outcome, out: Path) -> list[Path]:
    system, results, scan = outcome.system, outcome.results, outcome.scan
    assert system is not None and results is not None and scan is not None
    t = results.t
    written = []
    error = logged(results, settings.error, "study.error")
    written.append(
        figures.save(figures.tracking_error(t, {system.name: error}, scan), out / "error.png")
    )
    if settings.setpoint is not None and f"{settings.setpoint}.ref" in results:
        figure = figures.setpoint(t, results[f"{settings.setpoint}.ref"], scan)
        written.append(figures.save(figure, out / "fig7_setpoint.png"))
    plant = plant_block(settings, system)
    if plant is not None:
        n_modes = int(plant.parameters.get("n_modes", 5))
        beam = plant.beam_parameters(n_modes)
        r_p = system.source_of(str(settings.plant), "r_p")
        if r_p in results:
            figure = figures.compliance_over_trajectory(beam, t, results[r_p])
            written.append(figures.save(figure, out / "fig6_compliance.png"))
        figure = figures.plant_bode(beam, n_modes, BODE_POSITIONS)
        written.append(figures.save(figure, out / "bode.png"))
    return written


def compare_job(
    spec: Spec, out: Path, mode: str = "compiled", report: Callable[[str], None] = print
) -> dict[str, Any]:
    """`ltvff compare`: every variant checked first (check_run), then run and measured;
    comparison.json, .md and figures, with what each override was applied to."""
    found = variants(spec)
    for variant in found.values():
        check_run(variant)
    outcomes: dict[str, Outcome] = {}
    for name, variant in found.items():
        report(f"{name}: running")
        outcomes[name] = measure(variant.spec, study_settings(variant.spec), mode)
    done = {name: o for name, o in outcomes.items() if o.metrics is not None}
    if not done:
        raise SimulationError(
            "every variant failed: "
            + "; ".join(f"{name}: {o.error}" for name, o in outcomes.items())
        )
    first = next(iter(done.values()))
    assert first.results is not None and first.system is not None and first.scan is not None
    timing = {
        key: sum(o.results.metadata["timing"][key] for o in done.values() if o.results)
        for key in ("build_s", "compile_s", "run_s")
    }
    document = comparison_document(
        spec.name,
        first.results.samples,
        first.system.Ts,
        first.scan,
        timing,
        {n: o.metrics for n, o in done.items()},
    )
    failed = {name: o.error for name, o in outcomes.items() if o.metrics is None}
    if failed:
        document["failed"] = failed
    if spec.overrides:
        document["overrides"] = override_notes(spec.overrides, found)
    write_json(out / "comparison.json", document)
    table = comparison_table(document)
    write_text_atomic(out / "comparison.md", table)
    report(table)
    _compare_figures(study_settings(spec), done, out)
    return document


def comparison_table(document: dict[str, Any]) -> str:
    """The comparison as a Markdown table in nanometres; after it the failures, and what each
    override was applied to."""
    head = "| variant | " + " | ".join(title for _, title in METRIC_HEADINGS) + " |"
    rule = "|---|" + "---:|" * len(METRIC_HEADINGS)
    rows = [
        f"| {name} | "
        + " | ".join(f"{metrics[key] * 1e9:.4g}" for key, _ in METRIC_HEADINGS)
        + " |"
        for name, metrics in document["variants"].items()
    ]
    scan = document["scan_interval"]
    lines = [
        f"Scenario {document['scenario']}: {document['samples']} samples at Ts = "
        f"{document['Ts']:g} s, scanning interval [{scan[0]:.4g}, {scan[1]:.4g}] s.",
        "",
        head,
        rule,
        *rows,
    ]
    notes = [f"- {name} failed: {error}" for name, error in document.get("failed", {}).items()]
    notes += override_lines(document.get("overrides", []))
    return "\n".join([*lines, *([""] if notes else []), *notes]) + "\n"


def _compare_figures(settings: StudySettings, done: dict[str, Outcome], out: Path) -> None:
    first = next(iter(done.values()))
    assert first.results is not None and first.scan is not None
    t, scan = first.results.t, first.scan
    errors = {
        name: logged(o.results, settings.error, "study.error")
        for name, o in done.items()
        if o.results is not None
    }
    figures.save(figures.tracking_error(t, errors, scan), out / "error_all.png")
    paper = [name for name in ("snap_lti", "resonant_ltv") if name in done]
    if paper:
        figures.save(
            figures.tracking_error(t, {n: errors[n] for n in paper}, scan), out / "fig8b_error.png"
        )
    if settings.feedforward and "acc" in done and paper:

        def force(name: str) -> np.ndarray:
            results = done[name].results
            assert results is not None
            return logged(results, settings.feedforward or "", "study.feedforward")

        figure = figures.feedforward_difference(t, {n: force(n) for n in paper}, force("acc"), scan)
        figures.save(figure, out / "fig8a_feedforward.png")
