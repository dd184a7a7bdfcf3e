"""What a swept spec key is (one settable at all: ltvff.overrides.key_problem): numeric (a
new value reuses the compiled loop, as long as its shape stays) or structural (it may need
another loop), and which of its values its block refuses."""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import numpy as np

from blocks import Diagram, LtvffError, Spec
from ltvff.overrides import block_params

NUMERIC_SIM_KEYS = ("Ts", "t_end")


def numeric_key(spec: Spec, key: str) -> bool:
    """Whether new values of `key` (settable in `spec`) only change numbers: a parameter of a
    block that its type declares not structural (Param.structural: a number, integer or bool
    that sizes nothing), sim.Ts or sim.t_end, or a study setting. Anything else (a structural
    parameter, a block's type or rate) may change the loop."""
    parts = key.split(".")
    if parts[0] == "study" or (parts[0] == "sim" and parts[-1] in NUMERIC_SIM_KEYS):
        return True
    _, declared = block_params(spec, key)
    param = (declared or {}).get(parts[-1])
    return param is not None and not param.structural


def _shape(value: Any) -> tuple[int, ...] | str:
    """The array shape of a number value (its text when it makes no array)."""
    if isinstance(value, int | float):
        return ()
    try:
        return np.shape(value)
    except ValueError:
        return json.dumps(value)


def loop_signature(values: Mapping[str, Any], numeric: Mapping[str, bool]) -> tuple[Any, ...]:
    """What decides the compiled loop of a run among its swept `values`: each structural key's
    value, and each numeric key's shape (a number of a new shape, such as a gain given as a
    matrix, may need another loop; a new number of the same shape never does). `numeric`:
    numeric_key of every key of `values`."""
    return tuple(
        _shape(value) if numeric[key] else json.dumps(value) for key, value in values.items()
    )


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
