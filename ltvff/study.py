"""A scenario's study resolved against its built system, once, and the checks before a run.

`resolve_study(settings, system)` reads the [study] settings (ltvff.settings) against the
built system into a ResolvedStudy: the scanning interval, the plant and the signals around it,
the signals the study reads and the titles of the logged ones; what the job, its metrics, its
figures and its recording read. `check_run` and `check_scenario` check a spec as `run`,
`compare` and `sweep` do before running.

The other parts of a scenario keep their names importable from here: the scenario files
(ltvff.scenario), the [study] table (ltvff.settings), overrides (ltvff.overrides) and
variants (ltvff.variants).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from blocks import Block, BuildError, LtvffError, Results, Spec, System
from blocks.sampling import spec_samples
from ltvff.metrics import window_samples
from ltvff.overrides import (
    assignment_text,
    block_params,
    key_problem,
    override_lines,
    override_notes,
    refusals_text,
)
from ltvff.scenario import (
    DEFAULT_SCENARIO,
    SECTIONS,
    load_scenario,
    packaged_scenario,
    scenario_path,
    shipped_scenarios,
)
from ltvff.settings import STUDY_KEYS, StudySettings, paper_study, study_settings
from ltvff.variants import Variant, base_variant, refuse_untaken, variants

__all__ = [
    "DEFAULT_SCENARIO",
    "ON_GRID",
    "SECTIONS",
    "STUDY_KEYS",
    "ResolvedStudy",
    "StudyPlant",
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
    "paper_study",
    "plant_block",
    "refusals_text",
    "refuse_untaken",
    "resolve_study",
    "scan_interval",
    "scenario_path",
    "shipped_scenarios",
    "study_settings",
    "study_signals",
    "variants",
]

ON_GRID = 1e-9  # of a sample: how far past the run's end a time may sit and count as inside


@dataclass(frozen=True)
class StudyPlant:
    """The beam plant a study names, as built: its block and path, the signal driving its r_p
    input (the POI), and the signal driving its force input with that signal's terms when a
    sum block makes it."""

    path: str
    block: Block
    poi: str
    forces: tuple[str, ...]


@dataclass(frozen=True)
class ResolvedStudy:
    """A scenario's study resolved against its built system: what every part of a job reads.

    scan: the scanning interval [s], None for a plain diagram (no [study]: nothing measured);
    setpoint: the setpoint's reference signal (NAME.ref); reads: the signals the study reads,
    each with the study key that asks for it; titles: the logged signals the study knows,
    named for what they are with their units; logged: the system's logged signals."""

    settings: StudySettings
    name: str
    Ts: float
    scan: tuple[float, float] | None
    setpoint: str | None
    plant: StudyPlant | None
    reads: Mapping[str, str]
    titles: Mapping[str, str]
    logged: tuple[str, ...]

    @property
    def error(self) -> str:
        """The signal the metrics are computed on."""
        return self.settings.error

    @property
    def feedforward(self) -> str | None:
        """The feedforward force signal (Fig. 8a), if the study names one."""
        return self.settings.feedforward

    @property
    def window(self) -> float:
        """The MA/MSD window T_w [s]."""
        return self.settings.T_w

    @property
    def paper(self) -> bool:
        """Whether it is the paper's study: figures named and titled for the paper's."""
        return paper_study(self.settings)


def _block(system: System, name: str | None, key: str) -> Block | None:
    if name is None:
        return None
    if name not in system.blocks:
        raise BuildError(f"no block {name!r}; blocks: {', '.join(system.blocks)}", key)
    return system.blocks[name]


def scan_interval(settings: StudySettings, system: System) -> tuple[float, float]:
    """The scanning interval: as given, or the setpoint block's constant-velocity phase."""
    if settings.scan_interval is not None:
        return settings.scan_interval
    setpoint = _block(system, settings.setpoint, "study.setpoint")
    if setpoint is None or not hasattr(setpoint, "scan_interval"):
        raise BuildError(
            "give study.scan_interval, or study.setpoint naming a setpoint block", "study.setpoint"
        )
    start, end = setpoint.scan_interval(system.Ts * setpoint.rate)
    return float(start), float(end)


def plant_block(settings: StudySettings, system: System) -> Block | None:
    """The beam plant named by study.plant, if any."""
    return _block(system, settings.plant, "study.plant")


def logged(results: Results, name: str, key: str) -> np.ndarray:
    """A logged signal, or an error naming the study key that asked for it."""
    if name not in results:
        raise LtvffError(f"signal {name!r} is not logged; logged: {', '.join(results)}", key)
    return results[name]


def _forces(system: System, plant: str, block: Block) -> tuple[str, ...]:
    """The signal driving the plant's force input and, when a sum block makes it, its terms."""
    if "force" not in block.input_widths():
        return ()
    force = system.source_of(plant, "force")
    path = force.rpartition(".")[0]
    driver = system.blocks[path]
    terms = driver.input_widths() if driver.type_name == "sum" else {}
    return (force, *(system.source_of(path, port) for port in terms))


def _study_plant(settings: StudySettings, system: System) -> StudyPlant | None:
    """The plant named by study.plant with the signals around it; a block without an r_p
    input is refused."""
    block = plant_block(settings, system)
    if block is None:
        return None
    path = str(settings.plant)
    try:
        poi = system.source_of(path, "r_p")
    except BuildError:
        raise BuildError(
            f"must name a beam plant block (one with an r_p input), got {settings.plant!r}",
            "study.plant",
        ) from None
    return StudyPlant(path, block, poi, _forces(system, path, block))


def _reads(settings: StudySettings, plant: StudyPlant | None) -> dict[str, str]:
    """The signals the study reads from a run, each with the study key that asks for it: the
    error, the feedforward force (Fig. 8a), the setpoint's reference (Fig. 7) and the signal
    driving the plant's r_p (Fig. 6)."""
    needed = {settings.error: "study.error"}
    if settings.feedforward is not None:
        needed[settings.feedforward] = "study.feedforward"
    if settings.setpoint is not None:
        needed[f"{settings.setpoint}.ref"] = "study.setpoint"
    if plant is not None:
        needed[plant.poi] = "study.plant"
    return needed


def study_signals(settings: StudySettings, system: System) -> dict[str, str]:
    """The signals the study reads from a run of `system`, each with the study key that asks
    for it (see _reads)."""
    return _reads(settings, _study_plant(settings, system))


def _check_logged(reads: Mapping[str, str], system: System) -> None:
    """Every signal the study reads is a signal of the system, and logged (sim.log)."""
    for signal, key in reads.items():
        if signal not in system.signals:
            raise BuildError(f"no signal {signal!r}; signals: {', '.join(system.signals)}", key)
        if signal not in system.logged:
            raise BuildError(
                f"{key} reads {signal!r}, which is not logged; add it (logged: "
                f"{', '.join(system.logged)})",
                "sim.log",
            )


def check_logged(settings: StudySettings, system: System) -> None:
    """Every signal the study reads is a signal of the system, and logged (sim.log)."""
    _check_logged(study_signals(settings, system), system)


def _check_window(settings: StudySettings, system: System, scan: tuple[float, float]) -> None:
    """The scanning interval inside the run, and the window T_w a whole number of samples
    that fits in the run and in the interval."""
    t_end = system.t_end if system.t_end is not None else system.Ts
    if settings.T_w > t_end:
        raise BuildError(
            f"the window T_w = {settings.T_w:g} s is longer than the run (t_end = {t_end:g} s)",
            "study.T_w",
        )
    if scan[0] < 0 or scan[1] > t_end + ON_GRID * system.Ts:
        raise BuildError(
            f"the scanning interval [{scan[0]:.4g}, {scan[1]:.4g}] s does not lie inside the "
            f"run [0, {t_end:g}] s",
            "study.scan_interval" if settings.scan_interval is not None else "sim.t_end",
        )
    try:
        window_samples(settings.T_w, system.Ts)
    except LtvffError as exc:
        raise BuildError(exc.message, "study.T_w") from None
    if settings.T_w > scan[1] - scan[0]:
        raise BuildError(
            f"the window T_w = {settings.T_w:g} s is longer than the scanning interval "
            f"[{scan[0]:.4g}, {scan[1]:.4g}] s",
            "study.T_w",
        )


def _titles(settings: StudySettings, plant: StudyPlant | None, system: System) -> dict[str, str]:
    """The logged signals the study knows, named for what they are with their units: the
    error, the setpoint, a beam plant's outputs and r_p, and the forces driving it [N]."""
    titles = {settings.error: "tracking error e [m]"}
    if settings.setpoint is not None:
        titles[f"{settings.setpoint}.ref"] = "setpoint"
    if plant is not None:
        name = plant.path
        titles |= {
            plant.poi: "POI position on the beam r_p [m]",
            f"{name}.y": "displacement at the POI y [m]",
            f"{name}.y_rb": "rigid-body position y_rb [m]",
            f"{name}.y_sensors": "displacement at the sensors y_sensors [m]",
            f"{name}.shape": "beam deflection without rigid motion [m]",
        }
        titles |= {force: f"force {force} [N]" for force in plant.forces}
    if settings.feedforward is not None:
        titles[settings.feedforward] = "feedforward force u_ff [N]"
    return {signal: title for signal, title in titles.items() if signal in system.logged}


def resolve_study(settings: StudySettings, system: System) -> ResolvedStudy:
    """The study of `settings` resolved against `system`, with everything its measure needs
    checked before the run (for a declared [study]): the scanning interval inside the run, the
    window a whole number of samples that fits in it, the plant a beam plant, and every signal
    the study reads logged."""
    scan = None
    if settings.declared:
        scan = scan_interval(settings, system)
        _check_window(settings, system, scan)
    plant = _study_plant(settings, system)
    reads = _reads(settings, plant)
    if settings.declared:
        _check_logged(reads, system)
    return ResolvedStudy(
        settings=settings,
        name=system.name,
        Ts=system.Ts,
        scan=scan,
        setpoint=None if settings.setpoint is None else f"{settings.setpoint}.ref",
        plant=plant,
        reads=reads,
        titles=_titles(settings, plant, system),
        logged=system.logged,
    )


def check_study(settings: StudySettings, system: System) -> tuple[float, float]:
    """The scanning interval of a run of `system`, with everything else the study's measure
    needs checked before the run (resolve_study)."""
    scan = resolve_study(replace(settings, declared=True), system).scan
    assert scan is not None
    return scan


def _checked(variant: Variant) -> tuple[System, ResolvedStudy]:
    """A variant built without compiling, its run length checked and its study resolved
    (resolve_study); mistakes keyed where they lie (Variant.error)."""
    try:
        system = variant.spec.build(mode="python")
        spec_samples(variant.spec.sim())
        study = resolve_study(study_settings(variant.spec), system)
    except LtvffError as exc:
        raise variant.error(exc) from None
    return system, study


def check_run(variant: Variant) -> System:
    """A variant built without compiling, its run length and its study checked (resolve_study):
    what its run needs, found before any run; mistakes keyed where they lie (Variant.error)."""
    return _checked(variant)[0]


def check_scenario(spec: Spec) -> list[str]:
    """What `ltvff check` checks outside [sweep], as `run` and `compare` do before running:
    [sim], the diagram and [study] (check_run), every variant and the overrides on them; a
    line for each part, saying what was checked."""
    system, study = _checked(Variant(None, spec))
    t_end = "" if system.t_end is None else f", t_end = {system.t_end:g} s"
    lines = [
        f"{len(system.blocks)} blocks, {len(system.signals)} signals ({len(system.logged)} "
        f"logged), Ts = {system.Ts:g} s{t_end}"
    ]
    if study.scan is not None:
        scan = study.scan
        lines.append(
            f"study: scanning interval [{scan[0]:.4g}, {scan[1]:.4g}] s, T_w = {study.window:g} "
            f"s; reads {', '.join(study.reads)}, all logged"
        )
    if "variants" in spec.data:
        found = variants(spec)
        for variant in found.values():
            check_run(variant)
        lines.append(f"variants: {', '.join(found)}: each built, its study checked")
        lines += override_lines(override_notes(spec.overrides, found))
    return lines
