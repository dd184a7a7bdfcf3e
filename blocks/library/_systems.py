"""The forms an LTI block's system comes in: matrices A, B, C, D; num, den; or a system object of
scipy.signal or python-control, continuous or discrete (its time base says which)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..block import Block
from ..errors import BuildError

Timebase = float | bool  # 0: continuous; > 0: the sample time [s]; True: discrete, any


def system_matrices(system: Any) -> tuple[tuple[np.ndarray, ...], Timebase]:
    """(A, B, C, D) and the time base of a scipy.signal or python-control system object."""
    import scipy.signal  # here, not at import: it costs ~0.8 s of every process's start

    if isinstance(system, scipy.signal.lti | scipy.signal.dlti):
        ss = system.to_ss()
        timebase = 0.0 if isinstance(system, scipy.signal.lti) else system.dt
        return (ss.A, ss.B, ss.C, ss.D), timebase
    module = type(system).__module__ or ""
    if module.startswith("control"):
        import control  # optional; the object proves it is installed

        ss = control.ss(system)
        timebase = 0.0 if control.isctime(system) else system.dt
        return tuple(np.asarray(M) for M in (ss.A, ss.B, ss.C, ss.D)), timebase
    raise BuildError(
        f"must be a scipy.signal or python-control system, got {type(system).__name__}", "system"
    )


def given_matrices(block: Block) -> list[str]:
    """The names among A, B, C, D the block was given (D = 0, its default, means none)."""
    values = block.parameters
    given = [name for name in "ABC" if values[name].size > 0]
    return given + (["D"] if np.any(values["D"] != 0) else [])


def check_one_form(block: Block, others: dict[str, bool]) -> None:
    """BuildError unless the system comes in exactly one form, the matrices or one of `others`
    ({form: given}), naming a value another form would leave unused or a matrix missing."""
    matrices = given_matrices(block)
    chosen = [form for form, given in others.items() if given]
    if matrices and chosen:
        raise BuildError(
            f"cannot be combined with {chosen[0]}: that form defines the whole system, "
            f"D included (drop {', '.join(matrices)})",
            matrices[0],
        )
    if len(chosen) + bool(matrices) != 1:
        raise BuildError(
            f"give exactly one of: A, B, C, D; {'; '.join(others)} "
            f"(given: {', '.join(chosen) or 'none'})",
            "system",
        )
    missing = [name for name in "ABC" if matrices and block.parameters[name].size == 0]
    if missing:
        param = block.declared_params()[missing[0]]
        raise BuildError(f"missing parameter {missing[0]!r} ({param.describe()})", missing[0])


def matrices_for_spec(values: dict[str, Any], matrices: tuple[np.ndarray, ...]) -> dict[str, Any]:
    """Spec values with the system object replaced by its matrices: a spec holds no objects."""
    values.pop("system", None)
    return {**values, **dict(zip("ABCD", (M.tolist() for M in matrices), strict=True))}
