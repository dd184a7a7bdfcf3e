"""The plan of a sweep from a spec's [sweep] table and what the caller gives on top of it:
axes given replace the spec's axes; samples, seed, variants and metric given replace its."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from blocks import BuildError, Spec
from ltvff.variants import variants as declared_variants

from .plan import DEFAULT_METRIC, GridAxis, RandomAxis, SweepPlan, declared_sweep, make_plan


def sweep_plan(
    spec: Spec,
    grid: Sequence[GridAxis] = (),
    random: Sequence[RandomAxis] = (),
    samples: int | None = None,
    seed: int | None = None,
    variants: bool | Sequence[str] = (),
    metric: str | None = None,
) -> SweepPlan:
    """What `ltvff sweep` runs: variants=True means every variant the spec declares."""
    declared = declared_sweep(spec.data["sweep"]) if "sweep" in spec.data else {}
    if not (grid or random):
        grid, random = declared.get("grid", []), declared.get("random", [])
    if samples is not None and not random:
        raise BuildError("draws need random axes: give --random KEY=LO:HI", "--samples")
    chosen: Any = variants or declared.get("variants", False)
    if chosen is True:
        chosen = list(declared_variants(spec))
    names = [] if chosen is False else chosen
    if not isinstance(names, list | tuple) or not all(isinstance(v, str) for v in names):
        raise BuildError(
            f"must be true or a list of variant names, got {chosen!r}", "sweep.variants"
        )
    return make_plan(
        grid,
        random,
        samples=samples if samples is not None else declared.get("samples"),
        seed=seed if seed is not None else declared.get("seed"),
        variants=list(names),
        metric=metric or declared.get("metric", DEFAULT_METRIC),
    )
