"""The two jobs of the command line: run one scenario into files, compare its variants.

`run` writes results.npz, metrics.json, recording.rrd and the figures into its folder;
`compare` writes comparison.json, comparison.md and overlay figures; each writes spec.toml,
the resolved spec that repeats them, into a folder it may write to (ltvff.outputs). Files are
written atomically; a run that stops numerically still writes what it computed. The figures
are drawn by workers that start with the job (ltvff.drawing).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from blocks import BuildError, Logger, LtvffError, Results, SimulationError, Spec, System
from blocks.deprecation import moved_names
from blocks.files import write_text_atomic
from blocks.sampling import spec_samples
from ltvff.drawing import Drawer
from ltvff.forked_logger import LoggerProcess
from ltvff.job_figures import compare_figures, run_figures, signal_figures
from ltvff.job_recording import recording_factory, warm_up
from ltvff.metrics import comparison_document, error_metrics, metrics_document, write_json
from ltvff.outputs import claim_folder, named, write_spec
from ltvff.overrides import override_lines, override_notes
from ltvff.settings import StudySettings, study_settings
from ltvff.study import ResolvedStudy, check_run, logged, resolve_study
from ltvff.variants import Variant, refuse_untaken, variants

if TYPE_CHECKING:
    from ltvff.recording import RerunRecording

__getattr__ = moved_names(
    __name__,
    {
        "BODE_POSITIONS": "ltvff.job_figures:BODE_POSITIONS",
        "paper_study": "ltvff.settings:paper_study",
    },
)

METRIC_HEADINGS = (
    ("scan_max_abs_e", "scan max abs e [nm]"),
    ("scan_rms_e", "scan RMS e [nm]"),
    ("scan_max_abs_ma", "scan max abs MA [nm]"),
    ("scan_max_msd", "scan max MSD [nm]"),
    ("max_abs_e", "max abs e [nm]"),
)


@dataclass
class Outcome:
    """One variant's run: its resolved study, its results (possibly partial), metrics, or why
    it failed."""

    system: System | None = None
    study: ResolvedStudy | None = None
    results: Results | None = None
    metrics: dict[str, float] | None = None
    error: str | None = None
    files: list[Path] = field(default_factory=list)

    @property
    def scan(self) -> tuple[float, float] | None:
        """The scanning interval of a measured run (None: a plain diagram, or not built)."""
        return None if self.study is None else self.study.scan


def measure(
    spec: Spec,
    settings: StudySettings,
    mode: str = "compiled",
    loggers: Callable[[ResolvedStudy], list[Logger]] | None = None,
    checked: System | None = None,
) -> Outcome:
    """Build, run and measure one spec for its sim.t_end (refused before the build when it is
    missing or too many samples), its study resolved once against the build (the loggers made
    from it); a numerical stop is an outcome, not an exception. `checked`: the spec's system
    as check_run built it, compiled here instead of building the spec again."""
    samples = spec_samples(spec.sim())
    if checked is None:
        system = spec.build(mode=mode)
    else:
        system = checked.compiled() if mode == "compiled" else checked
    study = resolve_study(settings, system)
    outcome = Outcome(system=system, study=study)
    try:
        outcome.results = system.run(samples=samples, loggers=loggers(study) if loggers else [])
    except SimulationError as exc:
        outcome.results, outcome.error = exc.results, str(exc)
        return outcome
    if study.scan is None:  # a plain diagram has no error signal to measure
        return outcome
    error = logged(outcome.results, study.error, "study.error")
    outcome.metrics = error_metrics(outcome.results.t, error, study.scan, study.window)
    return outcome


def _recording(
    path: Path, recorder: LoggerProcess, made: list[Logger]
) -> Callable[[ResolvedStudy], list[Logger]]:
    """The loggers of `ltvff run`: its recording to `path` (ltvff.job_recording), made by
    `recorder` (in this process for a run shown to a viewer), kept in `made`."""

    def make(study: ResolvedStudy) -> list[Logger]:
        made.append(recorder.logger(recording_factory(path, study)))
        return made[-1:]

    return make


def run_variant(spec: Spec, name: str | None = None) -> Variant:
    """What `ltvff run` runs: the spec itself, or its variant `name` (ltvff.variants.variants:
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
    viewer = spawn or connect is not None
    if viewer:
        _check_viewer(rerun, spawn, connect)
    aside = rerun and not viewer  # the recording made by a process of its own
    with Drawer() as drawer, LoggerProcess(warm_up if aside else None) as recorder:
        checked = check_run(chosen)  # while the drawer and the recorder warm up
        claim_folder(out, chosen.spec, "run", force)
        made: list[Logger] = []
        recording = out / "recording.rrd"
        loggers = _recording(recording, recorder, made) if rerun else None
        outcome = measure(chosen.spec, study_settings(chosen.spec), mode, loggers, checked)
        results, study = outcome.results, outcome.study
        assert results is not None and study is not None
        if outcome.metrics is not None:
            drawer.submit(run_figures(study, results, out))  # drawn while the files are written
        elif outcome.error is None:
            drawer.submit(signal_figures(spec.name, results, out))
        recorder.wait()  # a recording that failed stops the job before its other files
        outcome.files += [results.save(out / "results.npz"), write_spec(out, chosen.spec, "run")]
        outcome.files += [recording] if rerun else []
        if outcome.metrics is not None:
            notes = override_notes(spec.overrides, {chosen.name: chosen})
            document = _metrics(spec.name, outcome, notes, variant)
            outcome.files.append(write_json(out / "metrics.json", document))
        outcome.files += drawer.drawn()
    if outcome.error is not None:
        raise SimulationError(outcome.error, results=results)
    if viewer:
        _show(made[0], spawn, connect, out)  # a RerunRecording, made here for the viewer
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
    with Drawer() as drawer:  # its workers warm up while the variants are checked and run
        return _compare(spec, out, drawer, mode, report, force)


def _compare(
    spec: Spec,
    out: Path,
    drawer: Drawer,
    mode: str,
    report: Callable[[str], None],
    force: bool,
) -> dict[str, Any]:
    """compare_job's files and report, its figures drawn by `drawer`."""
    found = variants(spec)
    checked = {name: check_run(variant) for name, variant in found.items()}
    resolved = named(spec, spec.name, "sim.name")
    claim_folder(out, resolved, "compare", force)
    write_spec(out, resolved, "compare")
    outcomes: dict[str, Outcome] = {}
    for name, variant in found.items():
        report(f"{name}: running")
        settings = study_settings(variant.spec)
        outcomes[name] = measure(variant.spec, settings, mode, checked=checked[name])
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
    peaks = {n: peak for n, o in done.items() if (peak := feedforward_peak(o)) is not None}
    if peaks:
        document["peak_feedforward_N"] = peaks
    failed = {name: o.error for name, o in outcomes.items() if o.metrics is None}
    if failed:
        document["failed"] = failed
    write_json(out / "comparison.json", document)
    table = comparison_table(document)
    write_text_atomic(out / "comparison.md", table)
    report(table)
    runs = {name: o.results for name, o in done.items() if o.results is not None}
    drawer.draw(compare_figures(study_settings(spec), runs, first.scan, out))
    return document


def feedforward_peak(outcome: Outcome) -> float | None:
    """max |u_ff| [N] of a measured run whose study names its feedforward force, else None."""
    study, results = outcome.study, outcome.results
    if study is None or results is None or study.feedforward not in results.signals:
        return None
    return float(np.max(np.abs(results.signals[study.feedforward])))


def comparison_table(document: dict[str, Any]) -> str:
    """The comparison as a Markdown table in nanometres (and the feedforward's peak force in
    newtons, when known); after it the failures, and what each override was applied to."""
    peaks = document.get("peak_feedforward_N", {})
    titles = [title for _, title in METRIC_HEADINGS] + (["peak ff force [N]"] if peaks else [])
    head = "| variant | " + " | ".join(titles) + " |"
    rule = "|---|" + "---:|" * len(titles)
    rows = [
        f"| {name} | "
        + " | ".join(f"{metrics[key] * 1e9:.4g}" for key, _ in METRIC_HEADINGS)
        + (f" | {peaks[name]:.4g}" if name in peaks else " | " if peaks else "")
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
