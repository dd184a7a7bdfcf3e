"""The two jobs of the command line: run one scenario into files, compare its variants.

`run` writes results.npz, metrics.json, recording.rrd and the figures into its folder;
`compare` writes comparison.json, comparison.md and overlay figures; each writes spec.toml,
the resolved spec that repeats them, into a folder it may write to (ltvff.outputs). Files are
written atomically; a run that stops numerically still writes what it computed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from blocks import BuildError, Logger, LtvffError, Results, SimulationError, Spec, System
from blocks.files import write_text_atomic
from blocks.sampling import spec_samples
from ltvff import figures
from ltvff.metrics import comparison_document, error_metrics, metrics_document, write_json
from ltvff.outputs import claim_folder, named, write_spec
from ltvff.study import (
    StudySettings,
    Variant,
    check_run,
    check_study,
    logged,
    override_lines,
    override_notes,
    plant_block,
    refuse_untaken,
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
    """The loggers of `ltvff run`: a rerun recording to `path`, the study's signals titled with
    their units, with the beam view when there is a plant, kept in `made` so that it can be
    shown to a viewer once every file is written."""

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
        made.append(RerunRecording(path, titles=_titles(settings, system), beam=beam))
        return made[-1:]

    return make


def _titles(settings: StudySettings, system: System) -> dict[str, str]:
    """The logged signals the study knows, named for what they are with their units: the
    error, the setpoint, a beam plant's outputs and r_p, and the forces driving it [N]."""
    titles = {settings.error: "tracking error e [m]"}
    if settings.setpoint is not None:
        titles[f"{settings.setpoint}.ref"] = "setpoint"
    plant = plant_block(settings, system)
    if plant is not None and "r_p" in plant.input_widths():
        name = str(settings.plant)
        titles |= {
            system.source_of(name, "r_p"): "POI position on the beam r_p [m]",
            f"{name}.y": "displacement at the POI y [m]",
            f"{name}.y_rb": "rigid-body position y_rb [m]",
            f"{name}.y_sensors": "displacement at the sensors y_sensors [m]",
            f"{name}.shape": "beam deflection without rigid motion [m]",
        }
        titles |= {force: f"force {force} [N]" for force in _forces(system, name)}
    if settings.feedforward is not None:
        titles[settings.feedforward] = "feedforward force u_ff [N]"
    return {signal: title for signal, title in titles.items() if signal in system.logged}


def _forces(system: System, plant: str) -> list[str]:
    """The signal driving the plant's force input and, when a sum block makes it, its terms."""
    force = system.source_of(plant, "force")
    path = force.rpartition(".")[0]
    block = system.blocks[path]
    terms = block.input_widths() if block.type_name == "sum" else {}
    return [force, *(system.source_of(path, port) for port in terms)]


def run_variant(spec: Spec, name: str | None = None) -> Variant:
    """What `ltvff run` runs: the spec itself, or its variant `name` (ltvff.study.variants:
    --set on top; an override it does not take is refused), named for its default folder:
    sim.name = <scenario>, or <scenario>_<name>."""
    if name is None:
        return Variant(None, named(spec, spec.name, "sim.name"))
    if not spec.data.get("variants"):
        raise BuildError("the spec declares no variants ([variants.NAME] tables)", "--variant")
    found = variants(spec)
    if name not in found:
        raise BuildError(f"no variant {name!r}; declared: {', '.join(found)}", "--variant")
    refuse_untaken(spec.overrides, {name: found[name]})
    return replace(found[name], spec=named(found[name].spec, f"{spec.name}_{name}", "--variant"))


def run_job(
    spec: Spec,
    out: Path,
    mode: str = "compiled",
    rerun: bool = True,
    spawn: bool = False,
    connect: str | None = None,
    variant: str | None = None,
    force: bool = False,
) -> Outcome:
    """`ltvff run` of the spec or its `variant` (run_variant): spec.toml, results.npz,
    recording.rrd, and for a spec with a [study] metrics.json and the figures, in `out`, which
    is checked first (claim_folder); then the recording sent to a viewer, spawned or the one
    at `connect`, when asked: every file is written before a viewer is contacted."""
    chosen = run_variant(spec, variant)
    settings = study_settings(chosen.spec)
    viewer = spawn or connect is not None
    if viewer:
        _check_viewer(rerun, spawn, connect)
    check_run(chosen)
    claim_folder(out, chosen.spec, "run", force)
    made: list[RerunRecording] = []
    loggers = _recording(settings, out / "recording.rrd", made) if rerun else None
    outcome = measure(chosen.spec, settings, mode, loggers)
    results = outcome.results
    assert results is not None and outcome.system is not None
    outcome.files.append(results.save(out / "results.npz"))
    outcome.files.append(write_spec(out, chosen.spec, "run"))
    outcome.files += [recording.path for recording in made if recording.path is not None]
    if outcome.error is not None:
        raise SimulationError(outcome.error, results=results)
    if outcome.metrics is not None and outcome.scan is not None:
        notes = override_notes(spec.overrides, {chosen.name: chosen})
        document = _metrics(spec.name, outcome, notes, variant)
        outcome.files.append(write_json(out / "metrics.json", document))
        outcome.files += _run_figures(settings, outcome, out)
    else:
        outcome.files += _signal_figures(spec.name, results, out)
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


def _metrics(
    scenario: str, outcome: Outcome, overrides: list[dict[str, Any]], variant: str | None
) -> dict[str, Any]:
    """The metrics.json document of a study's run, with the overrides and the variant."""
    results = outcome.results
    assert results is not None and outcome.system is not None and outcome.metrics is not None
    assert outcome.scan is not None
    return metrics_document(
        scenario,
        results.samples,
        outcome.system.Ts,
        outcome.scan,
        results.metadata["timing"],
        outcome.metrics,
        overrides,
        variant,
    )


def paper_study(settings: StudySettings) -> bool:
    """Whether the study has the paper's pieces (plant, setpoint, feedforward): only then are
    its figures named and titled for the paper's (fig6_*, fig7_*, fig8a_*, fig8b_*)."""
    return None not in (settings.plant, settings.setpoint, settings.feedforward)


def _run_figures(settings: StudySettings, outcome: Outcome, out: Path) -> list[Path]:
    """error.png, the setpoint and compliance figures and bode.png of a study's run (paper
    names and titles only for the paper's study)."""
    system, results, scan = outcome.system, outcome.results, outcome.scan
    assert system is not None and results is not None and scan is not None
    t, paper = results.t, paper_study(settings)
    error = logged(results, settings.error, "study.error")
    title = f"Tracking error {settings.error} of {system.name}"
    figure = figures.tracking_error(t, {system.name: error}, scan, title, settings.error)
    written = [figures.save(figure, out / "error.png")]
    reference = results.get(f"{settings.setpoint}.ref")
    if settings.setpoint is not None and reference is not None and reference.shape[1:] == (5,):
        title, name = _paper_figure(
            paper, 7, "setpoint", f"setpoint and its derivatives ({settings.setpoint}.ref)"
        )
        written.append(figures.save(figures.setpoint(t, reference, scan, title), out / name))
    plant = plant_block(settings, system)
    if plant is not None:
        n_modes = int(plant.parameters.get("n_modes", 5))
        beam = plant.beam_parameters(n_modes)
        r_p = system.source_of(str(settings.plant), "r_p")
        if r_p in results:
            title, name = _paper_figure(
                paper, 6, "compliance", "compliance at the moving point of interest"
            )
            figure = figures.compliance_over_trajectory(beam, t, results[r_p], title)
            written.append(figures.save(figure, out / name))
        figure = figures.plant_bode(beam, n_modes, BODE_POSITIONS, system.Ts, str(settings.plant))
        written.append(figures.save(figure, out / "bode.png"))
    return written


def _paper_figure(paper: bool, number: int, stem: str, title: str) -> tuple[str, str]:
    """Title and file name of a figure the paper has: 'Fig. N: ...' in figN_STEM.png for the
    paper's study, else the plain title in STEM.png."""
    if paper:
        return f"Fig. {number}: {title}", f"fig{number}_{stem}.png"
    return title, f"{stem}.png"


def _signal_figures(name: str, results: Results, out: Path) -> list[Path]:
    """signals.png: every logged signal of a run without a [study] (none when nothing is
    logged)."""
    if not len(results):
        return []
    figure = figures.logged_signals(results, f"Logged signals of {name}")
    return [figures.save(figure, out / "signals.png")]


def compare_job(
    spec: Spec,
    out: Path,
    mode: str = "compiled",
    report: Callable[[str], None] = print,
    force: bool = False,
) -> dict[str, Any]:
    """`ltvff compare`: every variant checked first (check_run), then `out` (claim_folder),
    then each run and measured; spec.toml, comparison.json, .md and figures, with what each
    override was applied to."""
    found = variants(spec)
    for variant in found.values():
        check_run(variant)
    resolved = named(spec, spec.name, "sim.name")
    claim_folder(out, resolved, "compare", force)
    write_spec(out, resolved, "compare")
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
        override_notes(spec.overrides, found),
    )
    failed = {name: o.error for name, o in outcomes.items() if o.metrics is None}
    if failed:
        document["failed"] = failed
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
    """error_all.png of every variant; for the paper's study fig8b_error.png (snap_lti and
    resonant_ltv) and fig8a_feedforward.png (their forces beyond acc)."""
    first = next(iter(done.values()))
    assert first.results is not None and first.scan is not None
    t, scan = first.results.t, first.scan
    errors = {
        name: logged(o.results, settings.error, "study.error")
        for name, o in done.items()
        if o.results is not None
    }
    figures.save(figures.error_all(t, errors, scan, settings.error), out / "error_all.png")
    paper = [name for name in ("snap_lti", "resonant_ltv") if name in done]
    if not (paper and paper_study(settings)):
        return
    title = f"Fig. 8b: tracking error {settings.error} of {' and '.join(paper)}"
    figure = figures.tracking_error(t, {n: errors[n] for n in paper}, scan, title, settings.error)
    figures.save(figure, out / "fig8b_error.png")
    if "acc" in done:

        def force(name: str) -> np.ndarray:
            results = done[name].results
            assert results is not None
            return logged(results, settings.feedforward or "", "study.feedforward")

        figure = figures.feedforward_difference(t, {n: force(n) for n in paper}, force("acc"), scan)
        figures.save(figure, out / "fig8a_feedforward.png")
