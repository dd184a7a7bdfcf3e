"""What a swept spec key is (one settable at all: ltvff.study.key_problem): numeric (a new
value reuses the compiled loop) or structural (it may need another loop), and which of its
values its block refuses."""

from __future__ import annotations

from typing import Any

from blocks import Diagram, LtvffError, Spec
from ltvff.study import block_params

NUMERIC_SIM_KEYS = ("Ts", "t_end")


def numeric_key(spec: Spec, key: str) -> bool:
    """Whether new values of `key` (settable in `spec`) only change numbers: a `number`
    parameter of a block, sim.Ts or sim.t_end, or a study setting. Anything else may change
    the loop."""
    parts = key.split(".")
    if parts[0] == "study" or (parts[0] == "sim" and parts[-1] in NUMERIC_SIM_KEYS):
        return True
    _, declared = block_params(spec, key)
    param = (declared or {}).get(parts[-1])
    return param is not None and param.kind == "number"


def value_problem(spec: Spec, key: str, value: Any) -> str | None:
    """Why the block holding `key` (blocks.NAME.PARAM) refuses `value` (kind, shape, bounds),
    or None; other keys and cross-checks with other values are left to the run. Only that
    block is made: every grid value is tried before a sweep starts."""
    parts = key.split(".")
    table = spec.data.get("blocks", {}).get(parts[1]) if len(parts) == 3 else None
    kind, declared = block_params(spec, key) if parts[0] == "blocks" else (None, None)
    if not isinstance(table, dict) or declared is None:
        return None
    params = {k: v for k, v in table.items() if k != "type"} | {parts[2]: value}
    try:
        Diagram().add(parts[1], kind, **params)
    except LtvffError as exc:
        return exc.message if exc.key == f"{parts[1]}.{parts[2]}" else None
    return None
