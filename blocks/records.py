"""The namedtuple types kernels receive as p, u and y, shared by field names across diagrams.

Sharing them means a kernel compiled for one diagram is reused by every other diagram whose
block has the same parameter and port names and array types: compile once per process.
"""

from __future__ import annotations

from collections import namedtuple
from functools import cache


@cache
def record_type(fields: tuple[str, ...]) -> type:
    """The namedtuple class with these fields (one per distinct tuple of names)."""
    return namedtuple("Record_" + "_".join(fields), fields)
