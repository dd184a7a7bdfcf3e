"""Whether this process may fork now: the rule the engine's compile beside a build and
ltvff's workers (ltvff.forking) follow.

A forked child has only the thread that forked: a lock another thread held at the fork stays
held in the child for ever. A process whose only threads besides its own are the BLAS pools
of numpy and scipy (which shut down for a fork and are rebuilt in the child) may fork; one
that has started others (another Python thread, rerun's Rust runtime, numba's parallel
threading layer) does its work itself. LTVFF_FORK_WORKERS=0 refuses every fork.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading

FORK_ENV = "LTVFF_FORK_WORKERS"
"""The environment variable that, set to 0, keeps ltvff from forking at all."""

THREADED_MODULES = ("rerun_bindings",)
"""Extensions that start threads of their own when loaded (rerun: a Rust runtime and its
allocator's background thread): a process that has loaded one is not forked."""


LIBRARY_THREADS = ("jemalloc_bg_thd",)
"""Threads that libraries start on their own, by the name the kernel shows (pyarrow's jemalloc
allocator at its import, unless told otherwise): no_foreign_threads does not look for them."""


def library_threads() -> set[str]:
    """The threads of LIBRARY_THREADS running in this process now (Linux; none elsewhere)."""
    names = set()
    with contextlib.suppress(OSError):
        for task in os.listdir("/proc/self/task"):
            with contextlib.suppress(OSError), open(f"/proc/self/task/{task}/comm") as comm:
                names.add(comm.read().strip())
    return names & set(LIBRARY_THREADS)


def forks_allowed() -> bool:
    """Linux (where a fork starts at once with the parent's modules), and FORK_ENV not 0."""
    return sys.platform.startswith("linux") and os.environ.get(FORK_ENV) != "0"


def no_foreign_threads() -> bool:
    """No thread in this process but its own and the BLAS pools: no other Python thread, no
    module of THREADED_MODULES loaded, numba's parallel layer not started."""
    parallel = sys.modules.get("numba.np.ufunc.parallel")
    return (
        threading.active_count() == 1
        and not any(name in sys.modules for name in THREADED_MODULES)
        and not getattr(parallel, "_is_initialized", False)
    )
