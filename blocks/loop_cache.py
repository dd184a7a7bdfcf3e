"""Load a generated loop compiled (numba, with its disk cache) or in Python, once per process.

Source files live in the cache directory named by a digest of the source and of everything
its kernels reach; numba caches the compiled loop in `__pycache__` beside them, so a second
process loads it without compiling and an edited kernel gives a new file. The folder must be
the user's alone (numba's files are pickles: loading one runs code); a damaged file costs a
warning and a compile, an unwritable folder a warning and a run without the disk cache.
"""

from __future__ import annotations

import contextlib
import glob
import hashlib
import linecache
import os
import sys
import threading
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numba
import numpy as np
from numba.core.caching import CompileResultCacheImpl, FunctionCache, InTreeCacheLocator

from .codegen import generate_source
from .errors import LtvffError
from .files import write_text_atomic
from .fingerprint import fingerprint, importable
from .kernels import nonfinite

if TYPE_CHECKING:
    from .layout import BlockLayout

CACHE_ENV = "LTVFF_CACHE_DIR"


def cache_dir() -> Path:
    """Where generated loops and their numba caches are kept ($LTVFF_CACHE_DIR or ~/.cache)."""
    root = os.environ.get(CACHE_ENV) or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "ltvff"
    )
    return Path(root)


Loop = Callable[..., tuple[int, int]]


class CacheWarning(UserWarning):
    """The disk cache could not be used as found: ltvff repaired it, or compiled without it."""


_WARNED: set[str] = set()
_UNCACHED = "running without the disk cache (each new process compiles again)"


def _warn_once(message: str) -> None:
    """Warn 'ltvff cache: message' once per process, however many diagrams meet the cause."""
    if message not in _WARNED:
        _WARNED.add(message)
        warnings.warn(f"ltvff cache: {message}", CacheWarning, stacklevel=2)


def _reason(exc: BaseException) -> str:
    """An exception in a few words: an OSError's strerror, else its type and message."""
    return getattr(exc, "strerror", None) or f"{type(exc).__name__}: {exc}"


def _check_private(folder: Path) -> None:
    """Refuse a folder another user can write to: numba's cache files are pickles, and loading
    one runs whatever code it holds."""
    info = folder.stat()
    fix = f"point {CACHE_ENV} at a folder of your own"
    if info.st_uid != os.getuid():
        problem = f"belongs to another user (uid {info.st_uid}), whose files would run as code"
    elif info.st_mode & 0o022:
        problem = f"is writable by others (mode {info.st_mode & 0o777:o}), who could plant code"
        fix = f"chmod go-w {folder}, or {fix}"
    else:
        return
    raise LtvffError(f"the cache folder {folder} {problem}: {fix}", CACHE_ENV)


def _usable_folder(folder: Path) -> bool:
    """Create `folder` owner-only if missing and check it is the user's alone; False (after a
    warning) when it cannot be created or written to."""
    try:
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    except OSError as exc:
        _warn_once(f"cannot create {folder} ({_reason(exc)}): {_UNCACHED}")
        return False
    _check_private(folder)
    if not os.access(folder, os.W_OK | os.X_OK):
        _warn_once(f"cannot write to {folder}: {_UNCACHED}")
        return False
    return True


def _cache_folder() -> Path | None:
    """The checked cache folder (numba's files go in its __pycache__), None to go uncached."""
    folder = cache_dir()
    if _usable_folder(folder) and _usable_folder(folder / "__pycache__"):
        return folder
    return None


def _kernels(layouts: Sequence[BlockLayout]) -> list[Callable[..., None]]:
    return [k for b in layouts for k in (b.output_kernel, b.update_kernel) if k is not None]


def loop_digest(source: str, layouts: Sequence[BlockLayout]) -> str:
    """Cache key: the loop source, the code that writes and compiles it, every kernel it
    calls, and the numba, numpy and Python versions (numba compiles its own numpy, so the
    kernels' digest does not walk numpy)."""
    engine = fingerprint(generate_source, _compiled_loop, nonfinite)  # writing, compiling
    kernels = fingerprint(*_kernels(layouts))
    key = "\n".join([source, engine, kernels, numba.__version__, np.__version__, sys.version])
    return hashlib.sha256(key.encode()).hexdigest()[:24]


def _write_once(path: Path, text: str) -> bool:
    """Write `text` atomically unless it is there already; False (after a warning) when it
    cannot be written. A file there with other bytes is damaged (its name is a digest of its
    text): it is replaced."""
    try:
        if path.exists():
            if path.read_bytes() == text.encode():
                return True
            _warn_once(f"{path} was damaged: written again")
        write_text_atomic(path, text)
    except OSError as exc:
        _warn_once(f"cannot write {path} ({_reason(exc)}): {_UNCACHED}")
        return False
    return True


def _kernel_globals(layouts: Sequence[BlockLayout], python: bool) -> dict[str, Any]:
    def pick(kernel: Any) -> Any:
        return kernel.py_func if python else kernel

    found: dict[str, Any] = {}
    for i, block in enumerate(layouts):
        found[f"out{i}"] = pick(block.output_kernel)
        if block.update_kernel is not None:
            found[f"upd{i}"] = pick(block.update_kernel)
    return found


def _import_source(source: str, name: str, filename: str, injected: dict[str, Any]) -> ModuleType:
    """Run `source` as module `name` from memory (no bytecode file to read, trust or repair),
    its lines shown in tracebacks as those of `filename`."""
    module = ModuleType(name)
    module.__dict__.update(injected)
    linecache.cache[filename] = (len(source), None, source.splitlines(keepends=True), filename)
    exec(compile(source, filename, "exec"), module.__dict__)
    sys.modules[name] = module  # numba's cache looks up the module of a cached function
    return module


class _LoopCacheImpl(CompileResultCacheImpl):
    """numba's cache files for a loop: in the __pycache__ beside its source only, never in
    NUMBA_CACHE_DIR or numba's user-wide fallback, folders ltvff does not check."""

    _locator_classes = [InTreeCacheLocator]


class _LoopCache(FunctionCache):
    """numba's disk cache of one loop, where a file that cannot be read or written costs a
    warning and a compile, never an exception: a damaged file is removed for the next process."""

    _impl_class = _LoopCacheImpl

    def load_overload(self, sig: Any, target_context: Any) -> Any:
        try:
            return super().load_overload(sig, target_context)
        except Exception as exc:  # unpickling or rebuilding damaged bytes can raise anything
            _warn_once(f"damaged numba cache {self._base()}.* ({_reason(exc)}): compiling again")
            self._discard()
            return None

    def save_overload(self, sig: Any, data: Any) -> None:
        try:
            super().save_overload(sig, data)
        except Exception as exc:  # the compiled loop is good: only the next process pays
            _warn_once(f"cannot write {self._base()}.* ({_reason(exc)}): {_UNCACHED}")

    def _base(self) -> Path:
        """This loop's cache files, less their ending: '.nbi' (index) or '.N.nbc' (data)."""
        return Path(self.cache_path) / self._impl.filename_base

    def _discard(self) -> None:
        """Remove this loop's index and data files."""
        base = self._base()
        for path in [Path(f"{base}.nbi"), *base.parent.glob(f"{glob.escape(base.name)}.*.nbc")]:
            with contextlib.suppress(OSError):  # then saving fails too, with its own warning
                path.unlink(missing_ok=True)


def _python_loop(source: str, layouts: Sequence[BlockLayout], digest: str) -> Loop:
    """The loop in plain Python, from memory: `ltvff check` never touches the cache."""
    name = f"ltvff_loop_{digest}_py"
    return _import_source(source, name, f"<{name}>", _kernel_globals(layouts, True)).run_chunk


def _compiled_loop(source: str, layouts: Sequence[BlockLayout], digest: str) -> Loop:
    """The njit loop, with numba's disk cache when the cache folder takes it and every kernel
    can be imported again by the process that loads it."""
    name = f"ltvff_loop_{digest}"
    folder = _cache_folder() if importable(*_kernels(layouts)) else None
    path = None if folder is None else folder / f"{name}.py"
    cached = path is not None and _write_once(path, source)
    filename = str(path) if cached else f"<{name}>"
    module = _import_source(source, name, filename, _kernel_globals(layouts, False))
    loop = numba.njit(error_model="numpy")(module.run_chunk)
    return _with_disk_cache(loop) if cached else loop


def _with_disk_cache(loop: Any) -> Any:
    """The njit loop with the guarded disk cache (what loop.enable_caching() sets, but
    guarded), unless numba finds its __pycache__ unwritable."""
    try:
        loop._cache = _LoopCache(loop.py_func)
    except (OSError, RuntimeError) as exc:  # RuntimeError: numba found no cache locator
        _warn_once(
            f"no place for numba's cache of {loop.py_func.__code__.co_filename} "
            f"({_reason(exc)}): {_UNCACHED}"
        )
    return loop


_LOADED: dict[tuple[str, bool], Loop] = {}
_LOCK = threading.Lock()


def load_loop(source: str, layouts: Sequence[BlockLayout], python: bool) -> tuple[Loop, str, bool]:
    """The chunk function of this source (njit with disk cache, or plain Python), its key,
    and whether this process had it already (a rebuild with new numbers reuses it). numba
    compiles it at its first call."""
    digest = loop_digest(source, layouts)
    with _LOCK:
        reused = (digest, python) in _LOADED
        if not reused:
            load = _python_loop if python else _compiled_loop
            _LOADED[(digest, python)] = load(source, layouts, digest)
        return _LOADED[(digest, python)], digest, reused
