"""A scenario's [study] table: what to measure in its runs, every key optional.

[study]
error = "err.y"          # the signal the metrics are computed on
feedforward = "ff.u"     # the feedforward force (Fig. 8a)
setpoint = "setpoint"    # block whose constant-velocity phase is the scanning interval
scan_interval = [t0, t1] # or given directly
T_w = 0.01               # MA/MSD window [s]
plant = "plant"          # beam plant block: Bode plot, beam view
exaggeration = 2e5       # of the deflection in the recording
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from blocks import BuildError, Spec
from ltvff.table_values import positive, text

STUDY_KEYS = ("error", "feedforward", "setpoint", "scan_interval", "T_w", "plant", "exaggeration")


@dataclass(frozen=True)
class StudySettings:
    """What to measure in a scenario's runs, checked against the spec. declared: whether the
    spec has a [study] table (a plain diagram has none: its runs are not measured)."""

    error: str
    feedforward: str | None
    setpoint: str | None
    scan_interval: tuple[float, float] | None
    T_w: float
    plant: str | None
    exaggeration: float
    declared: bool = True


def _scan_interval(table: Mapping[str, Any]) -> tuple[float, float] | None:
    """study.scan_interval as (t0, t1), t0 < t1, or None when not given."""
    scan = table.get("scan_interval")
    if scan is None:
        return None
    if not (
        isinstance(scan, list)
        and len(scan) == 2
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in scan)
        and scan[0] < scan[1]
    ):
        raise BuildError(f"must be [t0, t1] with t0 < t1, got {scan!r}", "study.scan_interval")
    return float(scan[0]), float(scan[1])


def study_settings(spec: Spec) -> StudySettings:
    """The [study] table of a spec (every key optional), with errors naming study.KEY."""
    table = spec.data.get("study", {})
    if not isinstance(table, dict):
        raise BuildError("must be a table", "study")
    for key in table:
        if key not in STUDY_KEYS:
            raise BuildError(f"unknown key; valid: {', '.join(STUDY_KEYS)}", f"study.{key}")
    scan = _scan_interval(table)
    return StudySettings(
        error=text(table, "study", "error", "err.y") or "err.y",
        feedforward=text(table, "study", "feedforward", None),
        setpoint=text(table, "study", "setpoint", None),
        scan_interval=scan,
        T_w=positive(table, "study", "T_w", 0.01),
        plant=text(table, "study", "plant", None),
        exaggeration=positive(table, "study", "exaggeration", 1.0),
        declared="study" in spec.data,
    )


def paper_study(settings: StudySettings) -> bool:
    """Whether the study has the paper's pieces (plant, setpoint, feedforward): only then are
    its figures named and titled for the paper's (fig6_*, fig7_*, fig8a_*, fig8b_*)."""
    return None not in (settings.plant, settings.setpoint, settings.feedforward)
