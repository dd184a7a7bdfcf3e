"""A diagram written back as spec data: the tables a TOML spec file holds (see blocks.spec).

Leaves are Blocks (by registered type name and plain parameter values); any other element is a
subsystem, written once as a [subsystems.NAME] table and named by it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .block import Block
from .errors import BuildError
from .registry import block_type

if TYPE_CHECKING:
    from .diagram import Diagram


def diagram_data(
    diagram: Diagram, Ts: float, t_end: float | None = None, log: list[str] | None = None
) -> dict[str, Any]:
    """The spec data that reads back into this diagram (subsystems become [subsystems.NAME]);
    a BuildError names the block that has no spec-file form."""
    subsystems: dict[str, Any] = {}
    data: dict[str, Any] = _diagram_data(diagram, subsystems)
    sim: dict[str, Any] = {"name": diagram.name, "Ts": Ts}
    if t_end is not None:
        sim["t_end"] = t_end
    chosen = log if log is not None else diagram.logged
    if chosen is not None:
        sim["log"] = list(chosen)
    ordered = {"connect": data.pop("connect"), "sim": sim, **data}
    if subsystems:
        ordered["subsystems"] = subsystems
    return ordered


def _diagram_data(diagram: Diagram, subsystems: dict[str, Any]) -> dict[str, Any]:
    blocks: dict[str, Any] = {}
    for name, element in diagram.elements.items():
        if isinstance(element, Block):
            blocks[name] = _block_entry(name, element)
        else:
            blocks[name] = {"type": _subsystem_entry(element, subsystems)}
    return {"connect": [f"{s} -> {d}" for s, d in diagram.wires], "blocks": blocks}


def _subsystem_entry(diagram: Diagram, subsystems: dict[str, Any]) -> str:
    entry = _diagram_data(diagram, subsystems)
    entry["inputs"] = {k: [str(t) for t in v] for k, v in diagram.exported_inputs.items()}
    entry["outputs"] = {k: str(v) for k, v in diagram.exported_outputs.items()}
    name, n = diagram.name, 1
    while name in subsystems and subsystems[name] != entry:
        n += 1
        name = f"{diagram.name}_{n}"
    subsystems[name] = entry
    return name


def _is_plain(value: Any) -> bool:
    """Whether TOML can hold the value: numbers, strings, booleans, lists of those."""
    if isinstance(value, list):
        return all(_is_plain(item) for item in value)
    return isinstance(value, bool | int | float | str)


def _block_entry(name: str, block: Block) -> dict[str, Any]:
    try:
        registered = block_type(block.type_name) if block.type_name else None
    except BuildError:
        registered = None
    if registered is not type(block):
        raise BuildError(
            f"block type {type(block).__name__} is not registered by name, so a "
            "spec cannot refer to it; decorate it with @blocks.register",
            name,
        )
    values = block.spec_values()
    for param, value in values.items():
        if not _is_plain(value):
            raise BuildError(f"parameter {param!r} has no spec-file form ({value!r})", name)
    return {"type": block.type_name, **values}
