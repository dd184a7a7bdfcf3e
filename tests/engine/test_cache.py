"""The compiled-loop cache: keyed by structure and kernel sources, not by numeric values."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numba
import numpy as np
import pytest

from blocks import Diagram, loop_cache
from blocks.loop_cache import CACHE_ENV
from blocks.records import record_type

from .test_semantics import Ts, closed_loop

ROOT = Path(__file__).resolve().parents[2]

USER_BLOCK = '''
import blocks


@blocks.register
class Scale{n}(blocks.Block):
    """y = FACTOR * u (FACTOR written into the source)."""

    type_name = "test_scale_{n}"
    inputs = {{"u": 1}}
    outputs = {{"y": 1}}

    @blocks.kernel
    def output(t, p, x, u, y):
        y.y[0] = {factor} * u.u[0]
'''


def load_user_block(folder: Path, n: int, factor: float) -> type:
    path = folder / f"user_block_{n}.py"
    path.write_text(USER_BLOCK.format(n=n, factor=factor))
    spec = importlib.util.spec_from_file_location(f"user_block_{n}_{factor:g}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return getattr(module, f"Scale{n}")


def scaled_ramp(block) -> Diagram:
    d = Diagram()
    d.add("r", "ramp")
    d.add("s", block)
    d.connect("r.y", "s.u")
    return d


def test_editing_a_kernel_invalidates_the_cache(tmp_path):
    first = scaled_ramp(load_user_block(tmp_path, 1, 2.0)()).build(Ts)
    edited = scaled_ramp(load_user_block(tmp_path, 1, 3.0)()).build(Ts)
    assert first.source == edited.source and first.digest != edited.digest
    t = np.arange(5) * Ts
    np.testing.assert_allclose(first.run(samples=5)["s.y"], 2 * t)
    np.testing.assert_allclose(edited.run(samples=5)["s.y"], 3 * t)


def test_changing_a_numeric_parameter_does_not_recompile():
    a, b = closed_loop(3.0).build(Ts), closed_loop(4.0).build(Ts)
    assert a.digest == b.digest and a.loop is b.loop
    assert not np.array_equal(a.run(samples=10)["plant.y"], b.run(samples=10)["plant.y"])


BUILDS = {
    "closed loop": "from tests.engine.test_semantics import closed_loop, Ts\n"
    "system = closed_loop(5.0).build(Ts)\n",
    # its kernels reach a namedtuple (generated methods) and closures made at bind
    "paper scenario": "from ltvff.study import load_scenario\nsystem = load_scenario().build()\n",
}


@pytest.mark.parametrize("build", BUILDS.values(), ids=BUILDS.keys())
def test_a_second_process_loads_the_loop_from_disk(build: str) -> None:
    """After this process compiled the loop, a fresh interpreter finds it in numba's cache."""
    exec(build, {})
    script = build + textwrap.dedent("""
        stats = system.loop.stats
        print(sum(stats.cache_hits.values()), sum(stats.cache_misses.values()))
    """)
    root = Path(__file__).resolve().parents[2]
    out = subprocess.run(
        [sys.executable, "-c", script],
        capture_output=True,
        text=True,
        cwd=root,
        env={**os.environ, "PYTHONPATH": str(root)},
        check=True,
    ).stdout.split()
    assert out == ["1", "0"], out


HELPMOD = """
import numba


@numba.njit
def g(t):
    return {value} * t
"""

USERMOD = """
import numba
import helpmod


@numba.njit
def f(t):
    return helpmod.g(t)
"""

RUN_FUNCTION_BLOCK = """
from blocks import Diagram

d = Diagram()
d.add("f", "function", function="usermod:f")
print(d.build(0.5).run(samples=3)["f.y"][-1])
"""


def test_a_helper_edited_between_processes_is_seen_through_a_module_attribute(tmp_path):
    """f calls helpmod.g(t): the next process runs the edited g, not the cached loop."""
    (tmp_path / "usermod.py").write_text(USERMOD)
    root = Path(__file__).resolve().parents[2]
    env = {
        **os.environ,
        "PYTHONPATH": f"{tmp_path}{os.pathsep}{root}",
        "LTVFF_CACHE_DIR": str(tmp_path / "cache"),
    }

    def y_at_one_second() -> float:
        done = subprocess.run(
            [sys.executable, "-c", RUN_FUNCTION_BLOCK], capture_output=True, text=True, env=env
        )
        assert done.returncode == 0, done.stderr
        return float(done.stdout)

    (tmp_path / "helpmod.py").write_text(HELPMOD.format(value=2.0))
    assert y_at_one_second() == 2.0
    (tmp_path / "helpmod.py").write_text(HELPMOD.format(value=3.0))
    assert y_at_one_second() == 3.0


CACHE_STATS = """
import json
from tests.engine.test_semantics import closed_loop, Ts
system = closed_loop(5.0).build(Ts, log={log!r})
kernels = [k for b in system.layout.block_layouts for k in (b.output_kernel, b.update_kernel) if k]
loop = system.loop.stats
print(json.dumps({{
    "loop": [sum(loop.cache_hits.values()), sum(loop.cache_misses.values())],
    "kernels": [sum(sum(k.stats.cache_hits.values()) for k in kernels),
                sum(sum(k.stats.cache_misses.values()) for k in kernels), len(kernels)],
    "y": system.run(samples=20)["plant.y"].tolist(),
}}))
"""


def cache_stats_in_a_new_process(cache: Path, log: list[str]) -> dict[str, list]:
    """Build the closed loop logging `log` in a fresh interpreter: its loop's and kernels' disk
    cache (hits, misses) and its response. Without forks: kernels compiled by a forked process
    beside the build would count as hits of this one."""
    done = subprocess.run(
        [sys.executable, "-c", CACHE_STATS.format(log=log)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={
            **os.environ,
            "PYTHONPATH": str(ROOT),
            CACHE_ENV: str(cache),
            "LTVFF_FORK_WORKERS": "0",
        },
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def test_a_new_diagram_of_known_blocks_compiles_only_its_loop(tmp_path):
    first = cache_stats_in_a_new_process(tmp_path, ["plant.y"])
    assert first["loop"] == [0, 1] and first["kernels"][:2] == [0, first["kernels"][2]]
    other = cache_stats_in_a_new_process(tmp_path, ["plant.y", "err.y"])  # another loop
    assert other["loop"] == [0, 1] and other["kernels"][:2] == [other["kernels"][2], 0]
    assert other["y"] == first["y"]


def test_the_kernel_key_tells_namedtuples_apart_by_their_fields():
    """Two record types whose class names are the same text ('Record_a_b_c')."""
    one, two = record_type(("a_b", "c")), record_type(("a", "b_c"))
    x = np.zeros(1)
    signatures = [(numba.typeof(record(x, x)),) for record in (one, two)]
    assert str(signatures[0]) == str(signatures[1])
    assert loop_cache._types_text(signatures[0]) != loop_cache._types_text(signatures[1])


@pytest.fixture
def notices(monkeypatch, tmp_path) -> list[str]:
    """The compile notices given, with an empty cache and no loop loaded in this process."""
    told: list[str] = []
    monkeypatch.setattr(loop_cache, "compile_notice", told.append)
    monkeypatch.setattr(loop_cache, "_LOADED", {})
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    return told


def test_a_compile_is_announced_once_naming_the_diagram_and_the_cache(notices, tmp_path):
    closed_loop(2.0).build(Ts)
    assert notices == [
        f"compiling the loop of diagram 'p_loop' (4 blocks); cached in {tmp_path / 'cache'} "
        "for the next runs"
    ]
    closed_loop(3.0).build(Ts)  # the same loop, in this process
    loop_cache._LOADED.clear()
    closed_loop(4.0).build(Ts)  # the same loop, from the disk cache as a new process would
    closed_loop(4.0).build(Ts, mode="python")
    assert len(notices) == 1


def test_an_uncached_compile_says_so(notices, monkeypatch, tmp_path):
    monkeypatch.setattr(loop_cache, "_cache_folder", lambda: None)
    closed_loop(2.0).build(Ts)
    assert notices == [
        "compiling the loop of diagram 'p_loop' (4 blocks); not cached: each new process "
        "compiles it again"
    ]


def test_the_notice_is_one_stderr_line_by_default_and_can_be_silenced(notices, monkeypatch, capsys):
    monkeypatch.setattr(loop_cache, "compile_notice", loop_cache.print_notice)
    closed_loop(2.0).build(Ts)
    err = capsys.readouterr().err
    assert err.startswith("ltvff: compiling the loop of diagram 'p_loop'") and err.count("\n") == 1
    loop_cache._LOADED.clear()
    monkeypatch.setattr(loop_cache, "compile_notice", None)
    monkeypatch.setenv(CACHE_ENV, str(Path(os.environ[CACHE_ENV]).parent / "other"))
    closed_loop(2.0).build(Ts)
    assert capsys.readouterr().err == ""
