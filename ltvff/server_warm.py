"""What the server loads before its first command, once: the modules the commands import when
they run, every block type, numba's compiler set up, matplotlib's fonts and text layout, and
the empty figures a run's and a comparison's drawings start from (ltvff.figure_panels).

Nothing of ltvff's compile caches is loaded: no diagram is built or compiled here, so each
command finds its loops and kernels on disk as a fresh process does (blocks.loop_cache), and
says so when it compiles. Whatever a fresh process would print while importing these is
printed by none of the server's commands, so a warm-up that warns is refused.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import warnings

from blocks import LtvffError, block_types
from blocks.forks import library_threads, no_foreign_threads

WARMED_MODULES = (
    "numba",
    "scipy.linalg",
    "scipy.optimize",
    "scipy.signal",
    "ltvff.jobs",
    "ltvff.drawing",
    "ltvff.figures",
    "ltvff.sweep",
    "ltvff.learning",
    "ltvff.loop_bode",
)
"""What the commands import when they run, less rerun (its runtime starts threads, which a
process that forks may not have: blocks.forks), pyarrow and pandas (_import_arrow), dask and
python-control."""

ARROW_ALLOCATOR_ENV = "JE_ARROW_MALLOC_CONF"
"""pyarrow's jemalloc reads its settings here when pyarrow is imported."""

NO_BACKGROUND_THREAD = "background_thread:false"
"""Those settings without jemalloc's background thread (started at the import otherwise)."""


class WarmUpError(Exception):
    """The warm-up did what a server may not keep from its commands: warned, or started a
    thread."""


def _next_integer(x: int) -> int:
    return x + 1


def warm_up() -> list[str]:
    """Load and warm up what the commands use; return the files read besides modules, whose
    change makes the server stale (matplotlib's rc file, style folder and font cache)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("once")  # as the commands' imports run (ltvff.cli.main)
        for name in WARMED_MODULES:
            importlib.import_module(name)
        _import_arrow()
        with contextlib.suppress(LtvffError):  # a type that fails to load fails in the command
            block_types()
        import numba

        numba.njit(_next_integer)(1)  # the compiler's one-time set-up, on a function of its own
        from ltvff import figure_panels, figures

        figures.warm_up()
        for panels in figure_panels.missing_ahead():  # each command's drawer forks with them
            figure_panels.make_ahead(panels)
    if caught:
        first = caught[0]
        raise WarmUpError(f"warming up warned ({first.category.__name__}: {first.message})")
    if not no_foreign_threads() or library_threads():
        raise WarmUpError("warming up started a thread, and a process with one may not fork")
    return _matplotlib_files()


def _import_arrow() -> None:
    """pyarrow and pandas, for a sweep's tables and the recording (pyarrow imports pandas, 0.3 to
    0.7 s, at its first conversion of any data), imported with jemalloc told to start no
    background thread: the setting is read at the import, and the environment is left as it was
    (the commands get their client's). Not when the user has set ARROW_ALLOCATOR_ENV: the
    commands import them as a fresh process does."""
    if ARROW_ALLOCATOR_ENV in os.environ:
        return
    os.environ[ARROW_ALLOCATOR_ENV] = NO_BACKGROUND_THREAD
    try:
        import pandas  # noqa: F401
        import pyarrow
        import pyarrow.parquet

        pyarrow.array([0.0])  # pyarrow's look for pandas, done
    except ImportError:
        pass  # an optional dependency missing: the commands do without it as they would
    finally:
        del os.environ[ARROW_ALLOCATOR_ENV]


def _matplotlib_files() -> list[str]:
    import matplotlib
    from matplotlib import font_manager

    config = matplotlib.get_configdir()
    cache = f"fontlist-v{font_manager.FontManager.__version__}.json"
    return [
        matplotlib.matplotlib_fname(),
        os.path.join(config, "matplotlibrc"),
        os.path.join(config, "stylelib"),
        os.path.join(matplotlib.get_cachedir(), cache),
    ]
