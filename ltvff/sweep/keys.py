"""What a swept spec key is: settable at all (its tables exist, its block declares it), and
numeric (a new value reuses the compiled loop) or structural (it may need another loop)."""

from __future__ import annotations

import copy
from typing import Any

from blocks import BuildError, Diagram, LtvffError, Param, Spec, block_type
from blocks.spec import SIM_KEYS, set_dotted
from ltvff.study import STUDY_KEYS

NUMERIC_SIM_KEYS = ("Ts", "t_end")


def _leaf_table(spec: Spec, key: str) -> Any:
    node: Any = spec.data
    for part in key.split(".")[:-1]:
        node = node[part]
    return node


def _declared(spec: Spec, key: str) -> tuple[str | None, dict[str, Param] | None]:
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
    kind, declared = _declared(spec, key)
    if declared is None or leaf in ("type", "rate") or leaf in declared:
        return None
    return f"a {kind} block has no parameter {leaf!r}; parameters: {', '.join(declared)}"


def numeric_key(spec: Spec, key: str) -> bool:
    """Whether new values of `key` only change numbers: a `number` parameter of a block,
    sim.Ts or sim.t_end, or a study setting. Anything else may change the loop."""
    parts = key.split(".")
    if key_problem(spec, key) is not None:
        return True  # not settable here: runs with it fail, none needs a loop of its own
    if parts[0] == "study" or (parts[0] == "sim" and parts[-1] in NUMERIC_SIM_KEYS):
        return True
    _, declared = _declared(spec, key)
    param = (declared or {}).get(parts[-1])
    return param is not None and param.kind == "number"


def value_problem(spec: Spec, key: str, value: Any) -> str | None:
    """Why the block holding `key` (blocks.NAME.PARAM) refuses `value` (kind, shape, bounds),
    or None; other keys and cross-checks with other values are left to the run. Only that
    block is made: every grid value is tried before a sweep starts."""
    parts = key.split(".")
    table = spec.data.get("blocks", {}).get(parts[1]) if len(parts) == 3 else None
    kind, declared = _declared(spec, key) if parts[0] == "blocks" else (None, None)
    if not isinstance(table, dict) or declared is None:
        return None
    params = {k: v for k, v in table.items() if k != "type"} | {parts[2]: value}
    try:
        Diagram().add(parts[1], kind, **params)
    except LtvffError as exc:
        return exc.message if exc.key == f"{parts[1]}.{parts[2]}" else None
    return None
