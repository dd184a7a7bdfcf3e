"""The loop calls its blocks' kernels compiled with forceinline (blocks.kernels.inlined), so that
LLVM inlines them; the block's own dispatcher is left as it is."""

from __future__ import annotations

import numpy as np

from blocks import Diagram
from blocks.kernels import inlined
from blocks.library.arithmetic import Gain

from .helpers import assert_same_results, build_both


def test_the_loop_runs_inlined_copies_of_the_kernels() -> None:
    d = Diagram("inlined")
    d.add("one", "constant", value=2.0)
    d.add("twice", "gain", gain=3.0)
    d.connect("one.y", "twice.u")
    compiled, python = build_both(d, 0.5)
    kernels = {b.path: b.output_kernel for b in compiled.layout.block_layouts}
    assert all(k.targetoptions["forceinline"] for k in kernels.values())
    assert kernels["twice"] is inlined(Gain.output) is inlined(kernels["twice"])
    assert not Gain.output.targetoptions.get("forceinline")
    results = compiled.run(samples=3, progress=False)
    np.testing.assert_array_equal(results["twice.y"], [6.0, 6.0, 6.0])
    assert_same_results(results, python.run(samples=3, progress=False))
