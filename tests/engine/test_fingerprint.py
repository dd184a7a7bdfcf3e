"""The kernels' digest covers every function and constant a kernel can reach, however named."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np

from blocks.fingerprint import fingerprint

ROOT = Path(__file__).resolve().parents[2]

HELPER = """
import numba


@numba.njit
def {name}(t):
    return {value} * t
"""

JITCLASS = """
from numba import float64
from numba.experimental import jitclass


@jitclass([("t", float64)])
class Scale:
    def __init__(self, t):
        self.t = t

    def value(self):
        return {value} * self.t
"""

# Each user module reaches its own helper module, and only it; the helper's value is edited.
USERS = {
    "user_attr.py": """
        import numba
        import help_attr

        @numba.njit
        def f(t):
            return help_attr.g(t)
    """,
    "user_nested.py": """
        import numba
        import pkg.sub

        @numba.njit
        def f(t):
            return pkg.sub.g(t)
    """,
    "pkg/__init__.py": "",
    "pkg/sub.py": """
        import numba
        import help_deep

        @numba.njit
        def g(t):
            return help_deep.h(t) + 1.0
    """,
    "user_closure.py": """
        import numba
        import help_closure

        def make(module):
            @numba.njit
            def f(t):
                return module.g(t)
            return f

        f = make(help_closure)
    """,
    "user_inner.py": """
        import numba
        import help_inner

        @numba.njit
        def f(t):
            def inner(s):
                return help_inner.g(s)
            return inner(t)
    """,
    "user_const.py": """
        import numba
        import help_const

        @numba.njit
        def f(t):
            return help_const.K * t
    """,
    "user_jitclass.py": """
        import numba
        import help_jitclass

        @numba.njit
        def f(t):
            return help_jitclass.Scale(t).value()
    """,
    "user_default.py": """
        import numba
        import help_default

        @numba.njit
        def f(t, scale=help_default.K):
            return scale * t
    """,
    "user_control.py": """
        import numba
        import help_attr  # imported, never named by f: editing it must not change f's digest

        @numba.njit
        def f(t):
            return 2.0 * t
    """,
    "user_block.py": """
        import blocks
        import help_block

        class Scaled(blocks.Block):
            outputs = {"y": 1}

            @blocks.kernel
            def output(t, p, x, u, y):
                y.y[0] = help_block.g(t)
    """,
}

# case -> (helper file, its text with a value)
HELPERS = {
    "attr": ("help_attr.py", lambda v: HELPER.format(name="g", value=v)),
    "nested": ("help_deep.py", lambda v: HELPER.format(name="h", value=v)),
    "closure": ("help_closure.py", lambda v: HELPER.format(name="g", value=v)),
    "inner": ("help_inner.py", lambda v: HELPER.format(name="g", value=v)),
    "const": ("help_const.py", lambda v: f"K = {v}\n"),
    "block": ("help_block.py", lambda v: HELPER.format(name="g", value=v)),
    "default": ("help_default.py", lambda v: f"K = {v}\n"),
    "jitclass": ("help_jitclass.py", lambda v: JITCLASS.format(value=v)),
}

DIGESTS = """
import json
import user_block
from blocks.fingerprint import fingerprint
from blocks.library.sources import Function

found = {case: fingerprint(Function(function=f"user_{case}:f").kernels()[0])
         for case in ("attr", "nested", "closure", "inner", "const", "default", "jitclass",
                      "control")}
found["block"] = fingerprint(user_block.Scaled().kernels()[0])
print(json.dumps(found))
"""


def digests_in_a_new_process(folder: Path) -> dict[str, str]:
    """Each case's kernel digest, computed by a fresh interpreter (as the next run would)."""
    env = {**os.environ, "PYTHONPATH": f"{folder}{os.pathsep}{ROOT}"}
    done = subprocess.run(
        [sys.executable, "-c", DIGESTS], capture_output=True, text=True, cwd=folder, env=env
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def test_editing_helpers_changes_the_digest_of_exactly_the_kernels_that_reach_them(tmp_path):
    (tmp_path / "pkg").mkdir()
    for name, text in USERS.items():
        (tmp_path / name).write_text(textwrap.dedent(text))
    for path, text in HELPERS.values():
        (tmp_path / path).write_text(text(1.0))
    before = digests_in_a_new_process(tmp_path)
    assert digests_in_a_new_process(tmp_path) == before  # stable from one process to the next
    for path, text in HELPERS.values():
        (tmp_path / path).write_text(text(2.0))
    after = digests_in_a_new_process(tmp_path)
    assert {case for case in after if after[case] != before[case]} == set(HELPERS)


def test_rebinding_a_module_attribute_in_process_changes_the_digest(tmp_path, monkeypatch):
    """A reloaded or monkeypatched helper gives a new digest, not the remembered one."""
    (tmp_path / "fp_help.py").write_text(HELPER.format(name="g", value=1.0))
    (tmp_path / "fp_other.py").write_text(HELPER.format(name="g", value=2.0))
    (tmp_path / "fp_user.py").write_text(
        textwrap.dedent(USERS["user_attr.py"]).replace("help_attr", "fp_help")
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    import fp_help
    import fp_other
    import fp_user

    original = fingerprint(fp_user.f)
    monkeypatch.setattr(fp_help, "g", fp_other.g)
    assert fingerprint(fp_user.f) != original
    monkeypatch.undo()
    assert fingerprint(fp_user.f) == original


def test_an_array_constant_changed_in_place_changes_the_digest(tmp_path, monkeypatch):
    """numba freezes a global array into the compiled code: its values are part of the key."""
    (tmp_path / "fp_table.py").write_text(
        textwrap.dedent("""
        import numba
        import numpy as np

        TABLE = np.array([1.0, 2.0])

        @numba.njit
        def f(t):
            return TABLE[0] * t
    """)
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    import fp_table

    original = fingerprint(fp_table.f)
    fp_table.TABLE[0] = 5.0
    assert fingerprint(fp_table.f) != original
    fp_table.TABLE[0] = 1.0
    assert fingerprint(fp_table.f) == original
    assert isinstance(fp_table.TABLE, np.ndarray)
