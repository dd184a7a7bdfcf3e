"""What a sweep's figure shows, decided without matplotlib (so that the sweep's process never
imports it; ltvff.drawing draws the figure in its worker): the figure's shape for the plan, the
units of the swept keys, and the FigureTask of sweep.png."""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING

from blocks import Spec
from ltvff.drawing import FigureTask
from ltvff.overrides import block_params

if TYPE_CHECKING:
    from .job import SweepResult

FIGURE = "sweep.png"
FIXED_UNITS = {"sim.Ts": "s", "sim.t_end": "s", "study.T_w": "s"}
# A parameter's unit is the first bracket of its doc that ends a clause ("model resonance
# [rad/s]; empty: ...", "area [m^4]: Table I's", "on [0, L] [m]"); "[0, L]" is no unit.
DOC_UNIT = re.compile(r"\[([^\],]+)\](?=\s*(?:$|[;:(]))")


def doc_unit(doc: str) -> str | None:
    """The unit a parameter's doc states (DOC_UNIT), or None when it states none."""
    match = DOC_UNIT.search(doc)
    return match.group(1) if match else None


def key_unit(specs: Iterable[Spec], key: str) -> str | None:
    """The unit of a swept key: sim and study times in s, a block parameter's from the doc of
    the first of `specs` (the swept variants) that declares it; None when unknown."""
    if key in FIXED_UNITS:
        return FIXED_UNITS[key]
    for spec in specs:
        _, declared = block_params(spec, key)
        param = (declared or {}).get(key.split(".")[-1])
        if param is not None:
            return doc_unit(param.doc)
    return None


def axis_units(specs: Iterable[Spec], keys: Iterable[str]) -> dict[str, str]:
    """The known unit of each of `keys` (key_unit); unknown keys are left out."""
    specs = list(specs)
    return {key: unit for key in keys if (unit := key_unit(specs, key)) is not None}


def figure_shape(result: SweepResult) -> str | None:
    """The figure that suits the sweep's shape: "line" (1 grid axis), "heat_map" (2),
    "scatter" (random draws only), "bars" (variants only); None for 3+ grid axes, 2 with
    random draws, or no finished run."""
    plan = result.plan
    if not any(row["status"] == "ok" for row in result.rows):
        return None
    if not plan.grid:
        return "scatter" if plan.random else "bars"
    if len(plan.grid) == 1:
        return "line"
    return "heat_map" if len(plan.grid) == 2 and not plan.random else None


def sweep_figure_task(result: SweepResult, units: Mapping[str, str]) -> FigureTask | None:
    """sweep.png in the sweep's folder (ltvff.sweep.figures draws it), when it has one."""
    if figure_shape(result) is None:
        return None
    arguments = (result, dict(units))
    return FigureTask("sweep_figure", arguments, result.out / FIGURE, "ltvff.sweep.figures")
