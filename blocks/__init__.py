"""ltvff's engine: discrete-time block diagrams compiled into one numba loop.

from blocks import Diagram
d = Diagram()
d.add("src", "step")
d.add("plant", "lti", num=[1.0], den=[1.0, 1.0])
d.connect("src.y", "plant.u")
results = d.build(Ts=1e-3).run(t_end=5.0)
results["plant.y"]
"""

from . import library  # noqa: F401  (registers the built-in block types)
from .block import Block, kernel
from .diagram import BlockHandle, Diagram, PortRef
from .errors import BuildError, LtvffError, SimulationError
from .loggers import Logger, ProgressBar
from .params import REQUIRED, Param
from .registry import block_type, block_types, register
from .results import Results
from .spec import Spec, diagram_to_spec, load_spec, parse_spec
from .system import Simulator, System
from .wiring import FlatDiagram, Wiring

__all__ = [
    "REQUIRED",
    "Block",
    "BlockHandle",
    "BuildError",
    "Diagram",
    "FlatDiagram",
    "Logger",
    "LtvffError",
    "Param",
    "PortRef",
    "ProgressBar",
    "Results",
    "SimulationError",
    "Simulator",
    "Spec",
    "System",
    "Wiring",
    "block_type",
    "block_types",
    "diagram_to_spec",
    "kernel",
    "load_spec",
    "parse_spec",
    "register",
]
