"""Benchmark set-up: compiled loops are cached under the build tree, shared with tests/ and with
the cold-start subprocesses (which inherit LTVFF_CACHE_DIR)."""

import os
from pathlib import Path

os.environ.setdefault(
    "LTVFF_CACHE_DIR", str(Path(__file__).resolve().parents[1] / ".cache" / "ltvff")
)
