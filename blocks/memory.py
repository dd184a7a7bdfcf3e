"""Memory a build or a run would take, checked before it is allocated.

A size beyond what the machine can hold is refused naming the spec key that asked for it, what
it would need and what is available, instead of an out-of-memory kill or an error deep in NumPy.
The limit is the memory available now, or $LTVFF_MEMORY_LIMIT (bytes, or with a K/M/G/T suffix:
"64G") when set, e.g. to run beyond it on purpose or to keep a shared machine usable.
"""

from __future__ import annotations

import os
import re

from .errors import BuildError

LIMIT_ENV = "LTVFF_MEMORY_LIMIT"
MEMINFO = "/proc/meminfo"
FLOAT_BYTES = 8
UNCHECKED_BYTES = 2**20
"""Sizes up to this are not compared with the available memory, only with $LTVFF_MEMORY_LIMIT
when set: any process that runs has that much, and reading what is available (/proc/meminfo)
costs more than a small run does (a sweep asks at every run)."""
_UNITS = {"": 1, "K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40, "P": 2**50}
_SIZE = re.compile(r"^\s*(\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)\s*([KMGTP]?)(?:i?B)?\s*$", re.IGNORECASE)


class SizeError(BuildError):
    """A size refused before allocation (rooted keys: see BuildError)."""


def parse_size(text: str, key: str = LIMIT_ENV) -> int:
    """Bytes of '8G', '512M', '1.5T', '1e9' (binary units; 'GiB' and 'GB' read the same). A
    size refused is keyed `key` alone (rooted), whichever block's check first reads it."""
    found = _SIZE.match(text)
    if not found:
        message = f"must be a size like 64G, 512M or 1e9 (bytes), got {text!r}"
        raise BuildError(message, key, rooted=True)
    return int(float(found[1]) * _UNITS[found[2].upper()])


def available_bytes() -> int:
    """Memory available to a new allocation now (Linux: MemAvailable), else physical memory."""
    try:  # read in one system call, not as a text file: every run of a sweep asks
        meminfo = os.open(MEMINFO, os.O_RDONLY)
        try:
            text = os.read(meminfo, 1 << 14)
        finally:
            os.close(meminfo)
        start = text.index(b"MemAvailable:") + len(b"MemAvailable:")
        return int(text[start : text.index(b"\n", start)].split()[0]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, AttributeError):
        return 2**63 - 1  # no way to know: only the engine's own limits apply


def memory_limit() -> int:
    """The most a build or run may allocate: $LTVFF_MEMORY_LIMIT, else the available memory."""
    given = os.environ.get(LIMIT_ENV)
    return parse_size(given) if given else available_bytes()


def format_bytes(n: float) -> str:
    """1536 -> '1.5 KiB'; up to EiB."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024:
            return f"{n:.3g} {unit}"
        n /= 1024
    return f"{n:.3g} EiB"


def require(nbytes: float, key: str, what: str, rooted: bool = False) -> None:
    """Refuse (SizeError naming `key`) when `what` would need more than the memory limit
    (a size up to UNCHECKED_BYTES, only more than $LTVFF_MEMORY_LIMIT)."""
    if nbytes <= UNCHECKED_BYTES and not os.environ.get(LIMIT_ENV):
        return
    limit = memory_limit()
    if nbytes > limit:
        raise SizeError(
            f"{what} would need {format_bytes(nbytes)}, and {format_bytes(limit)} is available "
            f"(set {LIMIT_ENV}, e.g. {LIMIT_ENV}=64G, to allow more)",
            key,
            rooted,
        )
