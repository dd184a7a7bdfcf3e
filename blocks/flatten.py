"""Flatten a (nested) diagram to leaf blocks and check its wiring port by port.

A subsystem is a diagram added as an element; a leaf is a Block. Names keep their nesting
(`outer.inner.port`), each leaf input gets the one leaf output that drives it, and a missing
wire or a width mismatch is a BuildError naming the port.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

from .block import Block
from .errors import BuildError
from .wiring import FlatDiagram, Port

if TYPE_CHECKING:
    from .diagram import Diagram, PortRef


def _describe(block: Block) -> str:
    return f"({block.type_name or type(block).__name__})"


def _require(
    port: str,
    ports: Mapping[str, object],
    kind: str,
    path: str,
    where: str,
    block: Block | None = None,
) -> None:
    """Raise a BuildError naming the port and the valid ones unless `port` is in `ports`."""
    if port in ports:
        return
    owner = f"subsystem {path} exports" if block is None else f"block {path} {_describe(block)} has"
    raise BuildError(
        f"{where}: {owner} no {kind} port {port!r}; {kind}s: {', '.join(ports) or 'none'}",
        f"{path}.{port}",
    )


class _Flattener:
    """Walks nested diagrams, resolving exported ports to leaf ports."""

    def __init__(self) -> None:
        self.blocks: dict[str, Block] = {}
        self.sources: dict[Port, Port] = {}
        self.wired_from: dict[Port, str] = {}
        self.aliases: dict[str, Port] = {}

    def flatten(self, diagram: Diagram, prefix: str) -> None:
        for name, element in diagram.elements.items():
            if isinstance(element, Block):
                self.blocks[f"{prefix}{name}"] = element
            else:
                self.flatten(element, f"{prefix}{name}.")
        for source, destination in diagram.wires:
            wire = f"wire {prefix}{source} -> {prefix}{destination}"
            leaf_source = self.output(diagram, source, prefix, wire)
            for leaf_input in self.inputs(diagram, destination, prefix, wire):
                self.attach(leaf_input, leaf_source, f"{prefix}{source}")
        for name, ref in diagram.exported_outputs.items():
            where = f"exported output {prefix}{name}"
            self.aliases[f"{prefix.rstrip('.')}.{name}"] = self.output(diagram, ref, prefix, where)

    def element(self, diagram: Diagram, ref: PortRef, prefix: str, where: str) -> Block | Diagram:
        if ref.block not in diagram.elements:
            known = ", ".join(diagram.elements) or "none"
            raise BuildError(f"{where}: no block {prefix}{ref.block!s}; blocks: {known}")
        return diagram.elements[ref.block]

    def output(self, diagram: Diagram, ref: PortRef, prefix: str, where: str) -> Port:
        element = self.element(diagram, ref, prefix, where)
        path = f"{prefix}{ref.block}"
        if not isinstance(element, Block):
            _require(ref.port, element.exported_outputs, "output", path, where)
            inner = element.exported_outputs[ref.port]
            return self.output(element, inner, f"{path}.", where)
        _require(ref.port, element.output_widths(), "output", path, where, element)
        return path, ref.port

    def inputs(self, diagram: Diagram, ref: PortRef, prefix: str, where: str) -> list[Port]:
        element = self.element(diagram, ref, prefix, where)
        path = f"{prefix}{ref.block}"
        if not isinstance(element, Block):
            _require(ref.port, element.exported_inputs, "input", path, where)
            return [
                leaf
                for inner in element.exported_inputs[ref.port]
                for leaf in self.inputs(element, inner, f"{path}.", where)
            ]
        _require(ref.port, element.input_widths(), "input", path, where, element)
        return [(path, ref.port)]

    def attach(self, leaf_input: Port, leaf_source: Port, written: str) -> None:
        name = ".".join(leaf_input)
        if leaf_input in self.sources:
            raise BuildError(
                f"input {name} is connected twice: from {self.wired_from[leaf_input]} "
                f"and from {written}; an input takes one wire (use a sum block to add signals)",
                name,
            )
        self.sources[leaf_input] = leaf_source
        self.wired_from[leaf_input] = written


def flatten(diagram: Diagram) -> FlatDiagram:
    """The leaf blocks and leaf-to-leaf wiring of a (nested) diagram, checked port by port."""
    flattener = _Flattener()
    flattener.flatten(diagram, "")
    flat = FlatDiagram(flattener.blocks, flattener.sources, flattener.aliases, diagram.name)
    _check_connected(flat)
    _check_widths(flat)
    return flat


def with_blocks(flat: FlatDiagram, changes: Mapping[str, Block], name: str) -> FlatDiagram:
    """`flat` with the blocks at the paths of `changes` replaced (a model of the diagram, say):
    a wire from an output the new block lacks comes from its only output, a wire into an input
    it lacks is dropped; checked as any flattened diagram."""
    blocks = {**flat.blocks, **changes}

    def source(port: Port) -> Port:
        path, out = port
        outputs = list(blocks[path].output_widths())
        if out in outputs:
            return port
        if len(outputs) == 1:
            return path, outputs[0]
        raise BuildError(f"the block replacing {path} has no output {out!r}", path)

    sources = {
        (path, port): source(src)
        for (path, port), src in flat.sources.items()
        if port in blocks[path].input_widths()
    }
    aliases = {alias: source(port) for alias, port in flat.aliases.items()}
    changed = FlatDiagram(blocks, sources, aliases, name)
    _check_connected(changed)
    _check_widths(changed)
    return changed


def _check_connected(flat: FlatDiagram) -> None:
    outputs = [f"{path}.{port}" for path, b in flat.blocks.items() for port in b.output_widths()]
    for path, block in flat.blocks.items():
        for port in block.input_widths():
            if (path, port) not in flat.sources:
                hint = ", ".join(outputs[:12]) + (", ..." if len(outputs) > 12 else "")
                raise BuildError(
                    f"input {path}.{port} of {block.type_name or type(block).__name__} is not "
                    f"connected; connect it from an output such as: {hint or 'none'}",
                    f"{path}.{port}",
                )


def _check_widths(flat: FlatDiagram) -> None:
    for (path, port), (src_path, src_port) in flat.sources.items():
        want = flat.blocks[path].input_widths()[port]
        have = flat.blocks[src_path].output_widths()[src_port]
        if want != have:
            raise BuildError(
                f"width mismatch on wire {src_path}.{src_port} -> {path}.{port}: "
                f"the output has width {have}, the input expects {want}",
                f"{path}.{port}",
            )
