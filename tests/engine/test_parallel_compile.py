"""The kernels compiled beside the loop in a fork, the call types predicted for them, the
helpers' disk cache keyed on all they reach, and a LoopOnly kernel called from Python."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numba
import numpy as np
import pytest

from blocks.forks import FORK_ENV
from blocks.kernels import inlined
from blocks.loop_cache import CACHE_ENV

ROOT = Path(__file__).resolve().parents[2]

BUILD = textwrap.dedent("""
    import json
    from blocks.codegen import loop_calls
    from tests.engine.test_semantics import closed_loop, Ts
    system = closed_loop(5.0).build(Ts)
    calls = loop_calls(system.layout.block_layouts, system.loop.signatures[0])
    blocks = system.layout.block_layouts
    kernels = [k for b in blocks for k in (b.output_kernel, b.update_kernel) if k]
    print(json.dumps({
        "hits": sum(sum(k.stats.cache_hits.values()) for k in kernels),
        "misses": sum(sum(k.stats.cache_misses.values()) for k in kernels),
        "kernels": len(kernels),
        "predicted": all([tuple(args)] == [tuple(s) for s in f.signatures] for f, args in calls),
        "y": system.run(samples=20)["plant.y"].tolist(),
    }))
""")


def built_in_a_new_process(cache: Path, fork: bool) -> dict:
    env = {
        **os.environ,
        "PYTHONPATH": str(ROOT),
        CACHE_ENV: str(cache),
        FORK_ENV: "1" if fork else "0",
    }
    done = subprocess.run(
        [sys.executable, "-c", BUILD], capture_output=True, text=True, cwd=ROOT, env=env
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


@pytest.mark.skipif(
    not sys.platform.startswith("linux") or len(os.sched_getaffinity(0)) < 2,
    reason="forks on Linux with 2 CPUs",
)
def test_a_fork_compiles_kernels_that_the_loop_then_loads_from_the_disk_cache(tmp_path):
    forked = built_in_a_new_process(tmp_path / "forked", fork=True)
    alone = built_in_a_new_process(tmp_path / "alone", fork=False)
    assert forked["hits"] > 0 and forked["hits"] + forked["misses"] == forked["kernels"]
    assert (alone["hits"], alone["misses"]) == (0, alone["kernels"])
    assert forked["y"] == alone["y"]


def test_the_predicted_call_types_are_those_the_loop_compiles_its_callees_for(tmp_path):
    """Each callee compiled once, for exactly the types loop_calls gives."""
    assert built_in_a_new_process(tmp_path, fork=False)["predicted"]


INNER = "import numba\n\n@numba.njit\ndef scale(x):\n    return VALUE * x\n\nVALUE = {value}\n"
OUTER = """
import inner
from blocks.loop_cache import kernel_helper


@kernel_helper
def scaled(v, i):
    return inner.scale(v[i])
"""
CALL = (
    "import numba, numpy as np, outer\nprint(numba.njit(lambda v: outer.scaled(v, 0))(np.ones(1)))"
)


def test_a_kernel_helper_sees_an_edit_of_a_function_it_calls_in_another_file(tmp_path):
    """numba's cache=True alone keys on the helper's own file and would load 2.0 again."""
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{ROOT}"}

    def result(value: float) -> float:
        (tmp_path / "inner.py").write_text(INNER.format(value=value))
        (tmp_path / "outer.py").write_text(OUTER)
        done = subprocess.run([sys.executable, "-c", CALL], capture_output=True, text=True, env=env)
        assert done.returncode == 0, done.stderr
        return float(done.stdout)

    assert result(2.0) == 2.0 and result(2.0) == 2.0  # compiled, then loaded
    assert result(3.0) == 3.0


def test_a_loop_only_kernel_called_from_python_runs_as_python():
    @numba.njit(error_model="numpy")
    def kernel(t, p, x, u, y):
        y[0] = x[0] / t

    x, y = np.ones(1), np.zeros(1)
    loop_only = inlined(kernel)
    loop_only(2.0, (), x, (), y)
    assert y[0] == 0.5 and loop_only.signatures == []  # it ran as Python: nothing compiled
