"""Deprecated: the parameters the controller blocks share moved. TABLE_I is in
plants.parameters, RigidBodyModel and BeamModel in controllers.feedforward_blocks; Param's own
`optional=True` and `positive=True` replace optional_param, optional_value and check_positive."""

from __future__ import annotations

import warnings

from blocks import Block, BuildError, Param
from blocks.deprecation import moved_names

__getattr__ = moved_names(
    __name__,
    {
        "TABLE_I": "plants.parameters",
        "RigidBodyModel": "controllers.feedforward_blocks",
        "BeamModel": "controllers.feedforward_blocks",
    },
)


def _deprecated(name: str, instead: str) -> None:
    warnings.warn(f"{__name__}.{name} is deprecated: {instead}", DeprecationWarning, stacklevel=3)


def optional_param(doc: str) -> Param:
    """Deprecated: Param(doc=doc, optional=True)."""
    _deprecated("optional_param", "declare Param(doc=..., optional=True)")
    return Param(doc=doc, optional=True)


def optional_value(block: Block, name: str) -> float | None:
    """Deprecated: the optional parameter's value as a float, None when left out."""
    _deprecated("optional_value", "read the parameter: None when left out")
    value = block.parameters[name]
    return None if value is None else float(value)


def check_positive(block: Block, *names: str) -> None:
    """Deprecated: BuildError naming the first of the scalar parameters that is not > 0."""
    _deprecated("check_positive", "declare Param(..., positive=True)")
    for name in names:
        value = float(block.parameters[name])
        if not value > 0.0:
            raise BuildError(f"must be > 0, got {value!r}", name)
