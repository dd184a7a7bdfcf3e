"""Test-suite set-up: compiled diagrams are cached under the build tree, shared between runs."""

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

os.environ.setdefault(
    "LTVFF_CACHE_DIR", str(Path(__file__).resolve().parents[1] / ".cache" / "ltvff")
)
