"""The paper loop's kernels keep no reference counts: numba's incref/decref of their arrays are
two atomic operations per array and call (~200 ns a sample in the LTV feedforward), which a
call to another njit function or an `if` around array code leaves in place (blocks.kernels)."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from blocks import System, load_spec
from blocks.layout import BlockLayout
from blocks.records import record_type
from ltvff.study import SECTIONS, packaged_scenario

VARIANTS = ("resonant_ltv", "compliance_ltv", "snap_ltv", "acc", "none")


def built(variant: str) -> System:
    """The paper scenario with one feedforward variant, in Python mode (nothing compiled)."""
    spec = load_spec(packaged_scenario(), extra_sections=SECTIONS)
    variant_type = spec.data["variants"][variant]["blocks"]["ff"]["type"]
    return spec.with_overrides([f'blocks.ff.type="{variant_type}"']).build(mode="python")


def records(system: System, block: BlockLayout) -> tuple[object, ...]:
    """The kernel arguments (p, x, u, y) the loop hands block `block`."""
    layout = system.layout
    sig, state = np.zeros(layout.n_signals), layout.x0.copy()
    p = [layout.kernel_arrays[slot].copy() for slot in block.param_slots]
    ports = [
        record_type(tuple(name for name, _, _ in group))(*(sig[a:b] for _, a, b in group))
        if group
        else ()
        for group in (block.inputs, block.outputs)
    ]
    parameters = record_type(block.param_names)(*p) if p else ()
    return parameters, state[slice(*block.state)], *ports


def refcounts(kernel: object, arguments: tuple[object, ...]) -> int:
    """NRT_incref/decref calls in the body of `kernel` compiled afresh for these arguments."""
    fresh = numba.jit(**kernel.targetoptions)(kernel.py_func)
    fresh(0.0, *arguments)
    (result,) = fresh.overloads.values()
    name = result.fndesc.llvm_func_name
    ir = result.library.get_llvm_str()
    body = ir[ir.index(f'@"{name}"(') if f'@"{name}"(' in ir else ir.index(f"@{name}(") :]
    body = body[: body.index("\n}\n")]
    return body.count("@NRT_incref") + body.count("@NRT_decref")


@pytest.mark.parametrize("variant", VARIANTS)
def test_the_paper_kernels_keep_no_reference_counts(variant: str) -> None:
    system = built(variant)
    for block in system.layout.block_layouts:
        p, x, u, y = records(system, block)
        assert refcounts(block.output_kernel, (p, x, u, y)) == 0, f"{block.path} output"
        if block.update_kernel is not None:
            assert refcounts(block.update_kernel, (p, x, u)) == 0, f"{block.path} update"
