"""The two jobs of the command line: run one scenario into files, compare its variants.

`run` writes results.npz, metrics.json, recording.rrd and the figures into its folder;
`compare` writes comparison.json, comparison.md and overlay figures. Files are written
atomically; a run that stops numerically still writes what it computed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from blocks import Logger, Results, SimulationError, Spec, System
from blocks.files import write_text_atomic
from ltvff import figures
from ltvff.metrics import comparison_document, error_metrics, metrics_document, write_json
from ltvff.study import StudySettings, logged, plant_block, scan_interval, study_settings, variants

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
    """Build, run and measure one spec; a numerical stop is an outcome, not an exception."""
    system = spec.build(mode=mode)
    sim = spec.sim()
    studied = "study" in spec.data  # a plain diagram has no error signal to measure
    outcome = Outcome(system=system, scan=scan_interval(settings, system) if studied else None)
    try:
        outcome.results = system.run(
            t_end=sim.get("t_end", system.Ts), loggers=loggers(system) if loggers else []
        )
    except SimulationError as exc:
        outcome.results, outcome.error = exc.results, str(exc)
        return outcome
    if not studied:
        return outcome
    error = logged(outcome.results, settings.error, "study.error")
    outcome.metrics = error_metrics(outcome.results.t, error, outcome.scan, settings.T_w)
    return outcome


def _recording(
    settings: StudySettings, path: Path | None, spawn: bool, connect: str | None
) -> Callable[[System], list[Logger]]:
    """The loggers of `ltvff run`: a rerun recording with the beam view when there is a plant."""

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
        return [RerunRecording(path, beam=beam, spawn=spawn, connect=connect)]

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
    the figures, in `out`."""
    settings = study_settings(spec)
    recording = out / "recording.rrd" if rerun and not (spawn or connect) else None
    loggers = _recording(settings, recording, spawn, connect) if rerun or spawn or connect else None
    outcome = measure(spec, settings, mode, loggers)
    results = outcome.results
    assert results is not None and outcome.system is not None
    outcome.files.append(results.save(out / "results.npz"))
    if recording is not None:
        outcome.files.append(recording)
    if outcome.error is not None:
        raise SimulationError(outcome.error, results=results)
    if outcome.metrics is None or outcome.scan is None:
        return outcome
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
    return outcome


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
    """`ltvff compare`: every variant run and measured; comparison.json, .md and figures."""
    settings = study_settings(spec)
    outcomes: dict[str, Outcome] = {}
    for name, variant in variants(spec).items():
        report(f"{name}: running")
        outcomes[name] = measure(variant, settings, mode)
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
    write_json(out / "comparison.json", document)
    table = comparison_table(document)
    write_text_atomic(out / "comparison.md", table)
    report(table)
    _compare_figures(settings, done, out)
    return document


def comparison_table(document: dict[str, Any]) -> str:
    """The comparison as a Markdown table in nanometres, failures listed after it."""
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
    lines += [f"- {name} failed: {error}" for name, error in document.get("failed", {}).items()]
    return "\n".join(lines) + "\n"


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
