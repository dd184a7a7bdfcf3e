"""Bind a flat diagram's blocks and lay their numbers out in the loop's flat buffers.

Binding hands each block its Wiring (drivers, Ts, t_end) and keeps what `bind()` returns. The
layout gives every output port a slice of one signal vector, every state a slice of one state
vector and every kernel array a slot. The compiled loop holds that structure, so a parameter
change during a run goes through `rebind`, which binds again and refuses a new structure.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from .block import Block, refused_as_build_error
from .errors import BuildError, LtvffError
from .kernels import inlined
from .memory import FLOAT_BYTES, require
from .wiring import FlatDiagram, Port, Wiring

MAX_VALUES = 2**27  # per state vector or port: 1 GiB of float64


@dataclass(frozen=True)
class BlockLayout:
    """Where one leaf block's numbers live in the flat buffers of the loop."""

    path: str
    rate: int
    param_names: tuple[str, ...]
    param_slots: tuple[int, ...]
    inputs: tuple[tuple[str, int, int], ...]  # (port, start, stop) in sig
    outputs: tuple[tuple[str, int, int], ...]
    state: tuple[int, int]
    output_kernel: Callable[..., None]
    update_kernel: Callable[..., None] | None
    optional_outputs: frozenset[str] = frozenset()  # computed only when read (Block doc)
    memo_slots: frozenset[int] = frozenset()  # slots of its memo_params (Block doc): shared


@dataclass(frozen=True, eq=False)
class Layout:
    """A flat diagram bound and laid out at sample time Ts: what its loop and its runs read."""

    flat: FlatDiagram  # the blocks as declared, before binding
    Ts: float
    t_end: float | None
    blocks: Mapping[str, Block]  # as bound
    block_layouts: tuple[BlockLayout, ...]
    kernel_arrays: tuple[np.ndarray, ...]  # by slot
    x0: np.ndarray
    signals: Mapping[str, slice]  # every output, and every exported output, in the signals
    states: Mapping[str, slice]  # every block with state, in the state vector
    n_signals: int

    @property
    def memo_slots(self) -> frozenset[int]:
        """The slots of every block's memo arrays, which the runs share (Block.memo_params)."""
        return frozenset().union(*(b.memo_slots for b in self.block_layouts))

    def leaf_outputs(self) -> list[str]:
        """Every leaf output 'block.port', in the order of the signal vector."""
        return [f"{b.path}.{port}" for b in self.block_layouts for port, _, _ in b.outputs]


def lay_out(flat: FlatDiagram, Ts: float, t_end: float | None) -> Layout:
    """Bind every block of `flat` for a run at Ts (up to t_end when known) and lay it out;
    a BuildError names the block that cannot be bound or prepared, or that is too large."""
    blocks = {path: bind_block(flat, path, Ts, t_end) for path in flat.blocks}
    _require_memory(blocks)
    offsets = _output_offsets(blocks)
    block_layouts: list[BlockLayout] = []
    arrays: list[np.ndarray] = []
    states: list[np.ndarray] = []
    for path, block in blocks.items():
        prepared, (output_kernel, update_kernel), x0 = prepare_block(path, block, Ts)
        start = block_layouts[-1].state[1] if block_layouts else 0
        slots = tuple(range(len(arrays), len(arrays) + len(prepared)))
        block_layouts.append(
            BlockLayout(
                path=path,
                rate=block.rate,
                param_names=tuple(prepared),
                param_slots=slots,
                inputs=tuple((p, *offsets[flat.sources[(path, p)]]) for p in block.input_widths()),
                outputs=tuple((p, *offsets[(path, p)]) for p in block.output_widths()),
                state=(start, start + x0.shape[0]),
                output_kernel=output_kernel,
                update_kernel=update_kernel,
                optional_outputs=frozenset(block.optional_outputs),
                memo_slots=frozenset(
                    slot
                    for slot, name in zip(slots, prepared, strict=True)
                    if name in block.memo_params
                ),
            )
        )
        arrays += prepared.values()
        states.append(x0)
    return Layout(
        flat=flat,
        Ts=Ts,
        t_end=t_end,
        blocks=MappingProxyType(blocks),
        block_layouts=tuple(block_layouts),
        kernel_arrays=tuple(arrays),
        x0=np.concatenate(states) if states else np.zeros(0),
        signals=MappingProxyType(_signal_slices(block_layouts, flat.aliases)),
        states=MappingProxyType(
            {b.path: slice(*b.state) for b in block_layouts if b.state[1] > b.state[0]}
        ),
        n_signals=max((stop for _, stop in offsets.values()), default=0),
    )


def rebind(
    layout: Layout, blocks: Mapping[str, Block], changed_path: str, key: str
) -> list[tuple[int, np.ndarray]]:
    """The (slot, array) updates of the kernel arrays once `blocks` (as declared, the one at
    `changed_path` changed) replace those of `layout`: that block and every block that looks
    at its drivers are bound again. A BuildError keyed `key` when the structure would change."""
    wired = dataclasses.replace(layout.flat, blocks=dict(blocks))
    updates: list[tuple[int, np.ndarray]] = []
    for block_layout in layout.block_layouts:
        path = block_layout.path
        if path != changed_path and type(blocks[path]).bind is Block.bind:
            continue  # its kernel arrays depend on its own parameters only
        bound = bind_block(wired, path, layout.Ts, layout.t_end)
        with _preparing(path, f"its arrays at dt = {bound.rate * layout.Ts:g} s"):
            arrays = bound.kernel_params(bound.rate * layout.Ts)
        check_same_structure(layout, block_layout, bound, arrays, key)
        updates += zip(block_layout.param_slots, arrays.values(), strict=True)
    return updates


@contextmanager
def _preparing(path: str, what: str) -> Iterator[None]:
    """Errors of block `path`'s own code while it prepares `what`, as errors keyed by it."""
    try:
        with refused_as_build_error(what):
            yield
    except LtvffError as exc:
        raise exc.at(path) from None


def bind_block(flat: FlatDiagram, path: str, Ts: float, t_end: float | None) -> Block:
    """Block `path` of `flat` as it runs in that diagram (see Block.bind)."""
    block = flat.blocks[path]
    with _preparing(path, "its inputs and the run"):
        bound = block.bind(Wiring(flat, path, Ts, t_end))
    if not isinstance(bound, type(block)):
        raise BuildError(f"bind() must return a {type(block).__name__}, got {bound!r}", path)
    return bound


def _require_memory(blocks: Mapping[str, Block]) -> None:
    """Refuse, naming the largest block, signals and states beyond the memory limit (a
    simulator holds three copies of each: its own, the start of a chunk, the initial one)."""
    sizes = {
        path: block.n_states() + sum(block.output_widths().values())
        for path, block in blocks.items()
    }
    total = 3 * FLOAT_BYTES * sum(sizes.values())
    largest = max(sizes, key=sizes.__getitem__, default="")
    require(total, largest, f"the signals and states of {len(sizes)} blocks")


def _output_offsets(blocks: Mapping[str, Block]) -> dict[Port, tuple[int, int]]:
    """(start, stop) of every output port in the signal vector, block after block."""
    offsets: dict[Port, tuple[int, int]] = {}
    position = 0
    for path, block in blocks.items():
        for port, width in block.output_widths().items():
            offsets[(path, port)] = (position, position + width)
            position += width
    return offsets


def prepare_block(
    path: str, block: Block, Ts: float
) -> tuple[
    dict[str, np.ndarray], tuple[Callable[..., None], Callable[..., None] | None], np.ndarray
]:
    """The bound block's kernel arrays at its own sample time, kernels and initial state."""
    sizes = {"state": block.n_states(), **block.output_widths(), **block.input_widths()}
    for what, size in sizes.items():
        if size > MAX_VALUES:
            raise BuildError(
                f"{what} of {size} values is beyond the engine's limit of {MAX_VALUES}", path
            )
    with _preparing(path, f"its arrays at dt = {block.rate * Ts:g} s"):
        arrays = block.kernel_params(block.rate * Ts)
        output, update = block.kernels()
        kernels = inlined(output), None if update is None else inlined(update)
        x0 = np.asarray(block.initial_state(), dtype=np.float64).ravel()
    if x0.shape[0] != block.n_states():
        raise BuildError(
            f"initial state has {x0.shape[0]} entries, the block declares {block.n_states()}",
            path,
        )
    return arrays, kernels, x0


def _signal_slices(
    block_layouts: list[BlockLayout], aliases: Mapping[str, Port]
) -> dict[str, slice]:
    """The slice of the signal vector of every leaf output, then of every exported output."""
    found = {f"{b.path}.{port}": slice(a, c) for b in block_layouts for port, a, c in b.outputs}
    for alias, (path, port) in aliases.items():
        found.setdefault(alias, found[f"{path}.{port}"])
    return found


def check_same_structure(
    layout: Layout,
    block_layout: BlockLayout,
    bound: Block,
    arrays: Mapping[str, np.ndarray],
    key: str,
) -> None:
    """A BuildError keyed `key` unless the rebound block has the ports, state and kernel
    arrays (names, shapes, dtypes) it was laid out with."""
    built = layout.blocks[block_layout.path]
    if (bound.input_widths(), bound.output_widths(), bound.n_states()) != (
        built.input_widths(),
        built.output_widths(),
        built.n_states(),
    ) or tuple(arrays) != block_layout.param_names:
        raise BuildError("this change alters the block's structure: rebuild the diagram", key)
    for slot, new in zip(block_layout.param_slots, arrays.values(), strict=True):
        old = layout.kernel_arrays[slot]
        shaped = new.ndim == old.ndim if slot in block_layout.memo_slots else new.shape == old.shape
        if not shaped or new.dtype != old.dtype:
            raise BuildError(
                f"this change alters the shape of kernel array {slot} of {block_layout.path}: "
                "rebuild the diagram",
                key,
            )
