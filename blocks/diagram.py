"""Diagrams: blocks by name, wires between ports, exported ports; a diagram is a block too.

    d = Diagram()
    d.add("src", "step", amplitude=1.0)
    d.add("k", "gain", gain=2.0)
    d.connect("src.y", "k.u")
    system = d.build(Ts=1e-3)

A diagram with exported inputs and outputs can be added to another diagram like a block;
building flattens it, keeping names as `outer.inner.port`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from .block import Block
from .errors import BuildError, LtvffError
from .registry import block_type
from .spec_writer import diagram_data
from .system import System

if TYPE_CHECKING:
    from .spec import Spec


@dataclass(frozen=True)
class PortRef:
    """A port of a block (or subsystem) in a diagram, written 'block.port'."""

    block: str
    port: str

    def __str__(self) -> str:
        return f"{self.block}.{self.port}"


def parse_port(ref: str | PortRef, role: str) -> PortRef:
    """'block.port' (or a PortRef) as a PortRef; the last dot separates the port."""
    if isinstance(ref, PortRef):
        return ref
    if not isinstance(ref, str) or "." not in ref.strip(".") or " " in ref:
        raise BuildError(f"{role} must be written 'block.port', got {ref!r}")
    block, port = ref.rsplit(".", 1)
    return PortRef(block, port)


class BlockHandle:
    """What Diagram.add returns: `handle.port` gives a PortRef for connect()."""

    def __init__(self, name: str, element: Block | Diagram) -> None:
        self._name = name
        self._element = element

    def __getattr__(self, port: str) -> PortRef:
        if port.startswith("_"):
            raise AttributeError(port)
        ports = {**_input_widths(self._element), **_output_widths(self._element)}
        if port not in ports:
            raise BuildError(
                f"has no port {port!r}; ports: {', '.join(ports) or 'none'}", self._name
            )
        return PortRef(self._name, port)

    def __repr__(self) -> str:
        return f"<{self._name}: {self._element!r}>"


def _input_widths(element: Block | Diagram) -> Mapping[str, Any]:
    return element.exported_inputs if isinstance(element, Diagram) else element.input_widths()


def _output_widths(element: Block | Diagram) -> Mapping[str, Any]:
    return element.exported_outputs if isinstance(element, Diagram) else element.output_widths()


class Diagram:
    """A mutable builder of blocks and wires; `build` turns it into an immutable System."""

    def __init__(self, name: str = "diagram") -> None:
        self.name = name
        self.elements: dict[str, Block | Diagram] = {}
        self.wires: list[tuple[PortRef, PortRef]] = []
        self.exported_inputs: dict[str, tuple[PortRef, ...]] = {}
        self.exported_outputs: dict[str, PortRef] = {}
        self.logged: list[str] | None = None

    def add(self, name: str, element: str | Block | Diagram, **params: Any) -> BlockHandle:
        """Add a block (by registered type name with parameters, or an object) under `name`."""
        if not isinstance(name, str) or not name.isidentifier():
            raise BuildError(f"block name must be an identifier without dots, got {name!r}")
        if name in self.elements:
            raise BuildError("a block of this name is already in the diagram", name)
        if isinstance(element, str):
            try:
                element = block_type(element)(**params)
            except BuildError as exc:
                raise exc.at(name) from None
        elif params:
            raise BuildError("parameters go with a type name, not with a block object", name)
        if not isinstance(element, Block | Diagram):
            raise BuildError(f"expected a block type name, Block or Diagram, got {element!r}", name)
        self.elements[name] = element
        return BlockHandle(name, element)

    def __getitem__(self, name: str) -> BlockHandle:
        if name not in self.elements:
            raise BuildError(f"no block {name!r}; blocks: {', '.join(self.elements) or 'none'}")
        return BlockHandle(name, self.elements[name])

    def connect(self, source: str | PortRef, destination: str | PortRef) -> None:
        """Wire an output port to an input port (checked when the diagram is built)."""
        self.wires.append((parse_port(source, "source"), parse_port(destination, "destination")))

    def export_input(self, name: str, *targets: str | PortRef) -> None:
        """Expose internal input ports as one input `name` of this diagram used as a block."""
        if not targets:
            raise BuildError("export_input needs at least one internal input port", name)
        self.exported_inputs[name] = tuple(parse_port(t, "exported input") for t in targets)

    def export_output(self, name: str, source: str | PortRef) -> None:
        """Expose an internal output port as output `name` of this diagram used as a block."""
        self.exported_outputs[name] = parse_port(source, "exported output")

    def log(self, *signals: str) -> None:
        """Record these signals ('block.port', or 'block' for all its outputs) in the results."""
        self.logged = [*(self.logged or []), *signals]

    def build(
        self,
        Ts: float,
        mode: str = "compiled",
        log: Iterable[str] | None = None,
        t_end: float | None = None,
    ) -> System:
        """Validate, schedule and compile; `mode` 'python' runs the same kernels uncompiled.

        `t_end`, when known, lets blocks check their inputs over the whole run (feasibility).
        """
        chosen = self.logged if log is None else list(log)
        spec = self._metadata_spec(Ts, chosen)
        return System(self, Ts, mode=mode, log=chosen, spec=spec, t_end=t_end)

    def _metadata_spec(self, Ts: float, log: list[str] | None) -> dict[str, Any] | None:
        """The spec data of this diagram for the results' metadata; None when it has no
        spec-file form (an unregistered block type, a parameter TOML cannot hold)."""
        try:
            return diagram_data(self, Ts, log=log)
        except LtvffError:
            return None

    def to_spec(self, Ts: float, t_end: float | None = None) -> Spec:
        """The spec that reads back into this diagram (see blocks.spec)."""
        from .spec import diagram_to_spec  # the one import upward: a Spec reads into a Diagram

        return diagram_to_spec(self, Ts, t_end)

    def __repr__(self) -> str:
        return f"Diagram({self.name!r}, {len(self.elements)} blocks, {len(self.wires)} wires)"
