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
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from blocks import Block, BuildError, LtvffError, Results, Spec, System, load_spec
from blocks.spec import overlay

SECTIONS = ("study", "variants", "sweep")
DEFAULT_SCENARIO = "paper.toml"
STUDY_KEYS = ("error", "feedforward", "setpoint", "scan_interval", "T_w", "plant", "exaggeration")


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


def load_scenario(
    path: str | os.PathLike[str] | None = None, overrides: Iterable[str] = ()
) -> Spec:
    """A scenario spec (default: the paper's, shipped in the package) with its study sections,
    and 'dotted.key=value' overrides applied: what `ltvff run [SPEC] --set ...` runs."""
    return load_spec(path or packaged_scenario(), extra_sections=SECTIONS).with_overrides(overrides)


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


def variants(spec: Spec) -> dict[str, Spec]:
    """Each declared variant as a full spec: the base with the variant's tables replacing its."""
    declared = spec.data.get("variants", {})
    if not isinstance(declared, dict) or not declared:
        raise BuildError("the spec declares no variants ([variants.NAME] tables)", "variants")
    found = {}
    for name, changes in declared.items():
        if not isinstance(changes, dict):
            raise BuildError("must be a table of spec tables to replace", f"variants.{name}")
        base = {k: v for k, v in spec.data.items() if k != "variants"}
        for section in changes:
            if section not in base:
                raise BuildError(
                    f"a variant replaces tables of existing sections "
                    f"({', '.join(base)}), got {section!r}",
                    f"variants.{name}.{section}",
                )
        data = overlay(base, changes, f"variants.{name}")
        found[name] = Spec(data, spec.source, spec.extra_sections)
    return found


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
