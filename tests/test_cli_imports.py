"""The command line starts without the heavy libraries: each command imports what it needs
when it runs (matplotlib, rerun, scipy.signal, python-control, the learning and margins
code), so that `ltvff -h`, `ltvff blocks` or `ltvff check` do not pay for them."""

from __future__ import annotations

import subprocess
import sys

HEAVY = ("matplotlib", "rerun", "scipy.signal", "control", "ltvff.learning", "controllers.margins")


def test_the_cli_imports_no_heavy_library() -> None:
    probe = f"import sys, ltvff.cli; print([m for m in {HEAVY!r} if m in sys.modules])"
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"
