"""Test-suite set-up: compiled diagrams are cached under the build tree, shared between runs."""

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

os.environ.setdefault(
    "LTVFF_CACHE_DIR", str(Path(__file__).resolve().parents[1] / ".cache" / "ltvff")
)
# The console commands the tests run start no server, even from `pytest -s` at a terminal (the
# tests of the server set their own; tests/server_harness.py).
os.environ.setdefault("LTVFF_SERVER", "0")
