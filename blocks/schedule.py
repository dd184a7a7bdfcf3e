"""Order the output kernels of a flat diagram so that each sample reads only values computed.

Algebraic loops are found per port: output y of block b depends on output o of another block
only through an input of b that y feeds through from. A block whose outputs have different
feedthrough may be called more than once per sample, each call completing the outputs whose
inputs are ready (kernels are pure, so a repeated call gives the same values).
"""

from __future__ import annotations

from .deprecation import moved
from .errors import BuildError
from .wiring import FlatDiagram, Port

__getattr__ = moved(__name__, "blocks.flatten")  # deprecated here: flatten() and its checks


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
