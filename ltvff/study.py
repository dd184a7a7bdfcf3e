"""A scenario's study: its [study] settings, its [variants], and running them into files.

[study]
error = "err.y"          # the signal the metrics are computed on
feedforward = "ff.u"     # the feedforward force (Fig. 8a)
setpoint = "setpoint"    # block whose constant-velocity phase is the scanning interval
scan_interval = [t0, t1] # or given directly
T_w = 0.01               # MA/MSD window [s]
plant = "plant"          # beam plant block: Bode plot, beam view
exaggeration = 2e5       # of the deflection in the recording

[variants.NAME.blocks.BLOCK]   # a variant replaces the block tables it names
type = "..."

Overrides (`--set KEY=VALUE`, `load_scenario(overrides=...)`) act on what runs: they are applied
again on top of every variant whose blocks declare the key (sim and study keys: every variant),
the variants that do not take one are noted, and a key that no variant takes is refused.
"""

from __future__ import annotations

import copy
import json
import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from blocks import (
    Block,
    BuildError,
    LtvffError,
    Param,
    Results,
    Spec,
    System,
    block_type,
    load_spec,
)
from blocks.sampling import spec_samples
from blocks.spec import SIM_KEYS, overlay, set_dotted
from ltvff.metrics import window_samples

SECTIONS = ("study", "variants", "sweep")
DEFAULT_SCENARIO = "paper.toml"
STUDY_KEYS = ("error", "feedforward", "setpoint", "scan_interval", "T_w", "plant", "exaggeration")
ON_GRID = 1e-9  # of a sample: how far past the run's end a time may sit and count as inside


@dataclass(frozen=True)
class StudySettings:
    """What to measure in a scenario's runs, checked against the spec."""

    error: str
    feedforward: str | None
    setpoint: str | None
    scan_interval: tuple[float, float] | None
    T_w: float
    plant: str | None
    exaggeration: float


def _string(table: Mapping[str, Any], key: str, default: str | None) -> str | None:
    value = table.get(key, default)
    if value is not None and not isinstance(value, str):
        raise BuildError(f"must be a string, got {value!r}", f"study.{key}")
    return value


def _positive(table: Mapping[str, Any], key: str, default: float) -> float:
    value = table.get(key, default)
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not (math.isfinite(value) and value > 0)
    ):
        raise BuildError(f"must be a positive number, got {value!r}", f"study.{key}")
    return float(value)


def packaged_scenario(name: str = DEFAULT_SCENARIO) -> Path:
    """Path of a scenario spec shipped inside the installed package."""
    return Path(str(resources.files("ltvff") / "scenarios" / name))


def shipped_scenarios() -> list[str]:
    """The names of the scenarios shipped in the package (paper, stage_demo)."""
    folder = resources.files("ltvff") / "scenarios"
    return sorted(f.name[: -len(".toml")] for f in folder.iterdir() if f.name.endswith(".toml"))


def scenario_path(path: str | os.PathLike[str] | None) -> Path:
    """The spec file `path`; a bare name that is no file here (`paper`, `stage_demo.toml`)
    names a shipped scenario; None the paper's."""
    if path is None:
        return packaged_scenario()
    given = Path(path)
    if given.exists() or given.name != str(path):  # a file, or a path with folders
        return given
    name = given.name.removesuffix(".toml")
    shipped = shipped_scenarios()
    if name not in shipped:
        message = "no such spec file, nor a shipped scenario of that name; shipped: "
        raise BuildError(message + ", ".join(shipped), str(path))
    return packaged_scenario(f"{name}.toml")


def load_scenario(
    path: str | os.PathLike[str] | None = None, overrides: Iterable[str] = ()
) -> Spec:
    """A scenario spec (default: the paper's; a bare name: a shipped one) with its study sections,
    and 'dotted.key=value' overrides applied and remembered: what `ltvff run [SPEC] --set ...`
    runs; `variants(spec)` applies them again on top of each variant."""
    spec = load_spec(scenario_path(path), extra_sections=SECTIONS)
    return spec.with_overrides(overrides)


def study_settings(spec: Spec) -> StudySettings:
    """The [study] table of a spec (every key optional), with errors naming study.KEY."""
    table = spec.data.get("study", {})
    if not isinstance(table, dict):
        raise BuildError("must be a table", "study")
    for key in table:
        if key not in STUDY_KEYS:
            raise BuildError(f"unknown key; valid: {', '.join(STUDY_KEYS)}", f"study.{key}")
    scan = table.get("scan_interval")
    if scan is not None and not (
        isinstance(scan, list)
        and len(scan) == 2
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in scan)
        and scan[0] < scan[1]
    ):
        raise BuildError(f"must be [t0, t1] with t0 < t1, got {scan!r}", "study.scan_interval")
    return StudySettings(
        error=_string(table, "error", "err.y") or "err.y",
        feedforward=_string(table, "feedforward", None),
        setpoint=_string(table, "setpoint", None),
        scan_interval=None if scan is None else (float(scan[0]), float(scan[1])),
        T_w=_positive(table, "T_w", 0.01),
        plant=_string(table, "plant", None),
        exaggeration=_positive(table, "exaggeration", 1.0),
    )


def _leaf_table(spec: Spec, key: str) -> Any:
    """The table (or value) that holds the last part of a settable dotted key."""
    node: Any = spec.data
    for part in key.split(".")[:-1]:
        node = node[part]
    return node


def block_params(spec: Spec, key: str) -> tuple[str | None, dict[str, Param] | None]:
    """The block type whose table holds `key` and its declared parameters (None, None when
    the key is not in a block table; (type, None) for a subsystem or an unknown type)."""
    parts = key.split(".")
    table = _leaf_table(spec, key)
    kind = table.get("type") if isinstance(table, dict) and "blocks" in parts[:-1] else None
    if not isinstance(kind, str):
        return None, None
    try:
        return kind, block_type(kind).declared_params()
    except LtvffError:
        return kind, None


def key_problem(spec: Spec, key: str) -> str | None:
    """Why `key` cannot be set in `spec` (a missing table, an undeclared parameter), or None."""
    parts = key.split(".")
    try:
        set_dotted(copy.deepcopy(spec.data), key, 0.0)
    except BuildError as exc:
        return exc.message
    leaf = parts[-1]
    if parts[0] == "sim" and len(parts) == 2 and leaf not in SIM_KEYS:
        return f"sim has no key {leaf!r}; valid: {', '.join(SIM_KEYS)}"
    if parts[0] == "study" and len(parts) == 2 and leaf not in STUDY_KEYS:
        return f"study has no key {leaf!r}; valid: {', '.join(STUDY_KEYS)}"
    kind, declared = block_params(spec, key)
    if declared is None or leaf in ("type", "rate") or leaf in declared:
        return None
    return f"a {kind} block has no parameter {leaf!r}; parameters: {', '.join(declared)}"


def refusals_text(refusals: Mapping[str | None, str]) -> str:
    """Why no variant takes a key: each distinct reason once, after the variants it stops
    (the reason alone for a spec without variants)."""
    names: dict[str, list[str]] = {}
    for name, why in refusals.items():
        names.setdefault(why, []).append(str(name))
    if list(refusals) == [None]:
        return next(iter(names))
    grouped = (f"{', '.join(stopped)}: {why}" for why, stopped in names.items())
    return "no variant takes it: " + " | ".join(grouped)


def _holds(changes: Mapping[str, Any], key: str) -> bool:
    """Whether a variant's tables give `key`: the key itself, or the block (or deeper) table
    holding it."""
    node: Any = changes
    for depth, part in enumerate(key.split(".")):
        if not isinstance(node, dict) or part not in node:
            return depth >= 2
        node = node[part]
    return True


@dataclass(frozen=True)
class Variant:
    """A variant of a study: its full spec (overrides applied), its own tables, and the
    overrides it does not take (key -> why), which it runs without. name None: the spec
    itself, for a study without variants."""

    name: str | None
    spec: Spec
    changes: Mapping[str, Any] = field(default_factory=dict)
    not_applied: Mapping[str, str] = field(default_factory=dict)

    def error(self, exc: LtvffError) -> LtvffError:
        """`exc` keyed where its mistake lies: under variants.NAME when the variant's own
        tables give the key (and no override set it)."""
        overridden = {key for key, _ in self.spec.overrides}
        key = exc.key
        if self.name is None or key is None or key in overridden or not _holds(self.changes, key):
            return exc
        return type(exc)(exc.message, f"variants.{self.name}.{key}")


def _declaration_key(key: str) -> bool:
    """Whether an override changes the variants' declarations (variants.NAME...): applied to
    the spec the variants come from, not again to each variant."""
    return key.split(".")[0] == "variants"


def base_variant(spec: Spec) -> Variant:
    """The spec itself as a variant: the overrides it cannot take noted like a variant's."""
    refused = {
        key: why
        for key, _ in spec.overrides
        if not _declaration_key(key) and (why := key_problem(spec, key)) is not None
    }
    return Variant(None, spec, {}, refused)


def _variant(spec: Spec, base: Mapping[str, Any], name: str, changes: Any) -> Variant:
    """Variant `name`: the base with its tables replacing the base's, then every override of
    the spec that it takes, in order (a changed type decides what the next keys may set)."""
    if not isinstance(changes, dict):
        raise BuildError("must be a table of spec tables to replace", f"variants.{name}")
    for section in changes:
        if section not in base:
            raise BuildError(
                f"a variant replaces tables of existing sections "
                f"({', '.join(base)}), got {section!r}",
                f"variants.{name}.{section}",
            )
    data = overlay(base, changes, f"variants.{name}")
    applied: list[tuple[str, Any]] = []
    refused: dict[str, str] = {}
    for key, value in spec.overrides:
        if _declaration_key(key):
            continue
        why = key_problem(Spec(data), key)
        if why is None:
            set_dotted(data, key, copy.deepcopy(value))
            applied.append((key, value))
        else:
            refused[key] = why
    full = Spec(data, spec.source, spec.extra_sections, tuple(applied))
    return Variant(name, full, changes, refused)


def refuse_untaken(
    overrides: Iterable[tuple[str, Any]], found: Mapping[str | None, Variant]
) -> None:
    """An override that none of `found` takes is an error naming it and why each refuses it."""
    for key, _ in overrides:
        if all(key in variant.not_applied for variant in found.values()):
            refusals = {name: variant.not_applied[key] for name, variant in found.items()}
            raise BuildError(refusals_text(refusals), f"--set {key}")


def variants(spec: Spec) -> dict[str, Variant]:
    """Each declared variant: the base with the variant's tables replacing its, and the spec's
    overrides on top wherever the variant takes them; an override no variant takes is refused."""
    declared = spec.data.get("variants", {})
    if not isinstance(declared, dict) or not declared:
        raise BuildError("the spec declares no variants ([variants.NAME] tables)", "variants")
    base = {k: v for k, v in spec.data.items() if k != "variants"}
    found = {name: _variant(spec, base, name, changes) for name, changes in declared.items()}
    refuse_untaken(spec.overrides, found)
    return found


def assignment_text(key: str, value: Any) -> str:
    """KEY=VALUE as given to --set (the value as a TOML literal)."""
    return f"{key}={json.dumps(value)}"


def override_notes(
    overrides: Iterable[tuple[str, Any]], found: Mapping[str | None, Variant]
) -> list[dict[str, Any]]:
    """Each override and the variants of `found` it was not applied to (name -> why), for
    comparison.json and sweep.json."""
    return [
        {
            "set": assignment_text(key, value),
            "not_applied": {
                str(name): v.not_applied[key] for name, v in found.items() if key in v.not_applied
            },
        }
        for key, value in overrides
    ]


def override_lines(notes: Iterable[Mapping[str, Any]]) -> list[str]:
    """The notes as the lines printed below a table: what each override was applied to."""
    lines = []
    for note in notes:
        refused = note["not_applied"]
        if refused:
            where = "not applied to: " + ", ".join(
                f"{name} ({why.split('; ')[0]})" for name, why in refused.items()
            )
        elif note["set"].startswith("variants."):
            where = f"applied to variant {note['set'].split('.')[1]}'s tables"
        else:
            where = "applied to every variant"
        lines.append(f"- --set {note['set']} {where}")
    return lines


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


def _poi_position(settings: StudySettings, system: System) -> str:
    """The signal driving the r_p input of the plant named by study.plant."""
    try:
        return system.source_of(str(settings.plant), "r_p")
    except BuildError:
        raise BuildError(
            f"must name a beam plant block (one with an r_p input), got {settings.plant!r}",
            "study.plant",
        ) from None


def study_signals(settings: StudySettings, system: System) -> dict[str, str]:
    """The signals the study reads from a run, each with the study key that asks for it: the
    error, the feedforward force (Fig. 8a), the setpoint's reference (Fig. 7) and the signal
    driving the plant's r_p (Fig. 6)."""
    needed = {settings.error: "study.error"}
    if settings.feedforward is not None:
        needed[settings.feedforward] = "study.feedforward"
    if settings.setpoint is not None:
        needed[f"{settings.setpoint}.ref"] = "study.setpoint"
    if plant_block(settings, system) is not None:
        needed[_poi_position(settings, system)] = "study.plant"
    return needed


def check_logged(settings: StudySettings, system: System) -> None:
    """Every signal the study reads is a signal of the system, and logged (sim.log)."""
    for signal, key in study_signals(settings, system).items():
        if signal not in system.signals:
            raise BuildError(f"no signal {signal!r}; signals: {', '.join(system.signals)}", key)
        if signal not in system.logged:
            raise BuildError(
                f"{key} reads {signal!r}, which is not logged; add it (logged: "
                f"{', '.join(system.logged)})",
                "sim.log",
            )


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


def check_study(settings: StudySettings, system: System) -> tuple[float, float]:
    """The scanning interval of a run of `system`, with everything else the study's measure
    needs checked before the run: the interval and the window (_check_window), and every
    signal the study reads logged."""
    scan = scan_interval(settings, system)
    _check_window(settings, system, scan)
    check_logged(settings, system)
    return scan


def check_run(variant: Variant) -> System:
    """A variant built without compiling, its run length and its study checked (check_study):
    what its run needs, found before any run; mistakes keyed where they lie (Variant.error)."""
    try:
        system = variant.spec.build(mode="python")
        spec_samples(variant.spec.sim())
        if "study" in variant.spec.data:
            check_study(study_settings(variant.spec), system)
    except LtvffError as exc:
        raise variant.error(exc) from None
    return system


def check_scenario(spec: Spec) -> list[str]:
    """What `ltvff check` checks outside [sweep], as `run` and `compare` do before running:
    [sim], the diagram and [study] (check_run), every variant and the overrides on them; a
    line for each part, saying what was checked."""
    system = check_run(Variant(None, spec))
    t_end = "" if system.t_end is None else f", t_end = {system.t_end:g} s"
    lines = [
        f"{len(system.blocks)} blocks, {len(system.signals)} signals ({len(system.logged)} "
        f"logged), Ts = {system.Ts:g} s{t_end}"
    ]
    if "study" in spec.data:
        settings = study_settings(spec)
        scan = scan_interval(settings, system)
        read = ", ".join(study_signals(settings, system))
        lines.append(
            f"study: scanning interval [{scan[0]:.4g}, {scan[1]:.4g}] s, T_w = {settings.T_w:g} "
            f"s; reads {read}, all logged"
        )
    if "variants" in spec.data:
        found = variants(spec)
        for variant in found.values():
            check_run(variant)
        lines.append(f"variants: {', '.join(found)}: each built, its study checked")
        lines += override_lines(override_notes(spec.overrides, found))
    return lines
