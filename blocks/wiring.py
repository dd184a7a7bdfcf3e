"""What a block sees of the diagram it is built into: the flattened wiring and the run.

A block's `bind(wiring)` reads `wiring.source(port)` (the block and output driving an input),
`wiring.Ts` and `wiring.t_end` to check itself against the rest of the diagram and to derive
the arrays its kernels need.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .block import Block

Port = tuple[str, str]  # (leaf block path, port name)


@dataclass(frozen=True)
class FlatDiagram:
    """Leaf blocks by dotted path, each input's source, names of exported outputs, and the
    diagram's name."""

    blocks: dict[str, Block]
    sources: dict[Port, Port]
    aliases: dict[str, Port]
    name: str = ""


@dataclass(frozen=True)
class Wiring:
    """What a block may look at when the diagram is built: who drives its inputs, the run."""

    flat: FlatDiagram
    path: str
    Ts: float
    t_end: float | None

    def source(self, port: str) -> tuple[Block, str]:
        """The leaf block and output port that drive input `port` of this block."""
        path, out = self.flat.sources[(self.path, port)]
        return self.flat.blocks[path], out

    @property
    def blocks(self) -> dict[str, Block]:
        """Every leaf block of the diagram by dotted path."""
        return self.flat.blocks
