"""Flatten a diagram to leaf blocks, validate its wiring, and schedule the output kernels.

Algebraic loops are found per port: output y of block b depends on output o of another block
only through an input of b that y feeds through from. A block whose outputs have different
feedthrough may be called more than once per sample, each call completing the outputs whose
inputs are ready (kernels are pure, so a repeated call gives the same values).
"""

from __future__ import annotations

from collections.abc import Mapping

from .block import Block
from .diagram import Diagram, PortRef
from .errors import BuildError
from .wiring import FlatDiagram, Port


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
            if isinstance(element, Diagram):
                self.flatten(element, f"{prefix}{name}.")
            else:
                self.blocks[f"{prefix}{name}"] = element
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
        if isinstance(element, Diagram):
            _require(ref.port, element.exported_outputs, "output", path, where)
            inner = element.exported_outputs[ref.port]
            return self.output(element, inner, f"{path}.", where)
        _require(ref.port, element.output_widths(), "output", path, where, element)
        return path, ref.port

    def inputs(self, diagram: Diagram, ref: PortRef, prefix: str, where: str) -> list[Port]:
        element = self.element(diagram, ref, prefix, where)
        path = f"{prefix}{ref.block}"
        if isinstance(element, Diagram):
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
    flat = FlatDiagram(flattener.blocks, flattener.sources, flattener.aliases)
    _check_connected(flat)
    _check_widths(flat)
    return flat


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


def _dependencies(flat: FlatDiagram) -> dict[Port, list[tuple[Port, str]]]:
    """For each leaf output, the (source output, via input) pairs it reads at the same sample."""
    deps: dict[Port, list[tuple[Port, str]]] = {}
    for path, block in flat.blocks.items():
        for out, ins in block.direct_feedthrough().items():
            deps[(path, out)] = [(flat.sources[(path, u)], u) for u in ins]
    return deps


def _loop_message(path: list[tuple[Port, str]], closing_via: str) -> str:
    """The cycle of ports in signal-flow order, from the DFS path that closed on itself.

    path[k] was reached from path[k-1] through input path[k][1] of path[k-1]'s block;
    the last node reaches path[0] through input `closing_via` of its own block.
    """
    top = path[-1][0]
    hops = [".".join(top)]
    for k in range(len(path) - 1, 0, -1):
        reader = path[k - 1][0]
        hops += [f"{reader[0]}.{path[k][1]}", ".".join(reader)]
    hops += [f"{top[0]}.{closing_via}", ".".join(top)]
    return (
        "algebraic loop through ports " + " -> ".join(hops) + "; break it with a block whose "
        "output does not feed through (a delay, a discrete state-space with D = 0, an integrator)"
    )


def topological_outputs(flat: FlatDiagram) -> list[Port]:
    """Outputs in an order where each follows what it depends on; a loop raises with its cycle."""
    deps = _dependencies(flat)
    order: list[Port] = []
    state: dict[Port, int] = {}  # 1 on the current path, 2 finished
    for root in deps:
        if state.get(root) == 2:
            continue
        path: list[tuple[Port, str]] = [(root, "")]
        stack = [iter(deps[root])]
        state[root] = 1
        while stack:
            step = next(stack[-1], None)
            if step is None:
                stack.pop()
                finished, _ = path.pop()
                state[finished] = 2
                order.append(finished)
                continue
            nxt, via = step
            if state.get(nxt) == 1:
                start = next(i for i, (p, _) in enumerate(path) if p == nxt)
                raise BuildError(_loop_message(path[start:], via), f"{path[-1][0][0]}.{via}")
            if state.get(nxt) != 2:
                state[nxt] = 1
                path.append((nxt, via))
                stack.append(iter(deps[nxt]))
    return order


def _block_order(flat: FlatDiagram) -> list[str] | None:
    """Blocks in an order where each follows every block it reads directly, or None when
    that needs a block before itself (possible without a port-level loop)."""
    readers: dict[str, set[str]] = {path: set() for path in flat.blocks}
    needs = dict.fromkeys(flat.blocks, 0)
    for path, block in flat.blocks.items():
        for source in {
            flat.sources[(path, u)][0] for ins in block.direct_feedthrough().values() for u in ins
        }:
            if path not in readers[source]:
                readers[source].add(path)
                needs[path] += 1
    position = {path: i for i, path in enumerate(flat.blocks)}
    ready = [path for path in flat.blocks if needs[path] == 0]
    order: list[str] = []
    while ready:
        path = ready.pop(0)
        order.append(path)
        for reader in sorted(readers[path], key=position.__getitem__):
            needs[reader] -= 1
            if needs[reader] == 0:
                ready.append(reader)
    return order if len(order) == len(flat.blocks) else None


def output_calls(flat: FlatDiagram) -> list[str]:
    """Leaf blocks in the order their output kernels run each sample: once each when blocks
    can be ordered; else some twice, each call completing the outputs whose inputs are ready."""
    order = topological_outputs(flat)  # raises on an algebraic loop
    by_block = _block_order(flat)
    if by_block is not None:
        return [path for path in by_block if flat.blocks[path].output_widths()]
    feeds = {path: block.direct_feedthrough() for path, block in flat.blocks.items()}
    ready: set[Port] = set()
    calls: list[str] = []
    for port in order:
        if port in ready:
            continue
        path = port[0]
        calls.append(path)
        done = [
            o
            for o, ins in feeds[path].items()
            if all(flat.sources[(path, u)] in ready for u in ins)
        ]
        ready.update((path, out) for out in done)
    return calls
