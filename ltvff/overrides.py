"""Overrides (`--set KEY=VALUE`): whether a spec can take a key, and the notes saying what
each override was applied to (comparison.json, sweep.json and the lines below the tables)."""

from __future__ import annotations

import copy
import json
from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any

from blocks import BuildError, LtvffError, Param, Spec, block_type
from blocks.spec import SIM_KEYS, set_dotted
from ltvff.settings import STUDY_KEYS

if TYPE_CHECKING:
    from ltvff.variants import Variant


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
