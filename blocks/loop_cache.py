"""Load a generated loop compiled (numba, with its disk cache) or in Python, once per process.

Source files live in the cache directory named by a digest of the source and of everything
its kernels reach; numba caches the compiled loop in `__pycache__` beside them, so a second
process loads it without compiling and an edited kernel gives a new file. Each kernel the loop
calls is cached too, in `kernels/`, under a digest of everything it reaches: a new diagram of
known blocks compiles only its loop. The folder must be the user's alone (numba's files are
pickles: loading one runs code); a damaged file costs a warning and a compile, an unwritable
folder a warning and a run without the disk cache. Before numba compiles a loop (not when it
loads one) `compile_notice` is told so in one line, and the kernels it calls that neither
this process nor the disk cache holds are compiled in two processes, this one and a fork
(when blocks.forks allows it). The kernels' helpers (kernel_helper) are kept in numba's own
disk cache beside their sources, keyed on all they reach.
"""

from __future__ import annotations

import contextlib
import functools
import glob
import hashlib
import linecache
import os
import signal
import struct
import sys
import threading
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numba
import numpy as np
from numba.core import sigutils, types
from numba.core.caching import (
    CompileResultCacheImpl,
    FunctionCache,
    InTreeCacheLocator,
    NullCache,
    _CacheLocator,
)
from numba.core.typing import signature

from .codegen import Call, generate_source, loop_calls
from .errors import LtvffError
from .files import write_text_atomic
from .fingerprint import fingerprint, importable, reachable_functions
from .forks import forks_allowed, no_foreign_threads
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


def print_notice(message: str) -> None:
    """Write 'ltvff: message' on stderr, one line."""
    print(f"ltvff: {message}", file=sys.stderr, flush=True)


compile_notice: Callable[[str], None] | None = print_notice
"""Told one line before numba compiles a loop, never when it loads one from the disk cache:
stderr by default; set None for silence, or a function of your own (a log, a progress bar)."""


def _notify(message: str) -> None:
    if compile_notice is not None:
        compile_notice(message)


class CacheWarning(UserWarning):
    """The disk cache could not be used as found: ltvff repaired it, or compiled without it."""


_WARNED: set[str] = set()
_UNCACHED = "running without the disk cache (each new process compiles again)"


def warn_once(message: str) -> None:
    """Warn 'ltvff cache: message' once per process, however many diagrams meet the cause."""
    if message not in _WARNED:
        _WARNED.add(message)
        warnings.warn(f"ltvff cache: {message}", CacheWarning, stacklevel=2)


def reason(exc: BaseException) -> str:
    """An exception in a few words: an OSError's strerror, else its type and message."""
    return getattr(exc, "strerror", None) or f"{type(exc).__name__}: {exc}"


_PLANTED = "code that would run as yours"  # numba's cache files are pickles: loading one runs it


def _check_private(folder: Path, setting: str, planted: str) -> None:
    """Refuse a folder another user can write to, who could plant `planted` there (an error
    naming `setting`, the variable that chose it)."""
    info = folder.stat()
    fix = f"point {setting} at a folder of your own"
    if info.st_uid != os.getuid():
        problem = f"belongs to another user (uid {info.st_uid})"
    elif info.st_mode & 0o022:
        problem = f"is writable by others (mode {info.st_mode & 0o777:o})"
        fix = f"chmod go-w {folder}, or {fix}"
    else:
        return
    raise LtvffError(
        f"the cache folder {folder} {problem}, who could plant {planted}: {fix}", setting
    )


def usable_folder(
    folder: Path, setting: str = CACHE_ENV, without: str = _UNCACHED, planted: str = _PLANTED
) -> bool:
    """Create `folder` owner-only if missing and check it is the user's alone (else an error
    naming `setting`, that another user could plant `planted` there); False, after a warning
    that it goes on `without` it, when it cannot be created or written to."""
    try:
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    except OSError as exc:
        warn_once(f"cannot create {folder} ({reason(exc)}): {without}")
        return False
    _check_private(folder, setting, planted)
    if not os.access(folder, os.W_OK | os.X_OK):
        warn_once(f"cannot write to {folder}: {without}")
        return False
    return True


def _cache_folder() -> Path | None:
    """The checked cache folder (numba's files go in its __pycache__), None to go uncached."""
    folder = cache_dir()
    if usable_folder(folder) and usable_folder(folder / "__pycache__"):
        return folder
    return None


def _kernel_folder(folder: Path | None) -> Path | None:
    """The checked folder of the kernels' numba files, inside the cache folder, or None."""
    if folder is None or not usable_folder(folder / "kernels"):
        return None
    return folder / "kernels"


def _kernels(layouts: Sequence[BlockLayout]) -> list[Callable[..., None]]:
    return [k for b in layouts for k in (b.output_kernel, b.update_kernel) if k is not None]


def _callees(layouts: Sequence[BlockLayout]) -> list[Any]:
    """The njit functions the loop calls, each once: its blocks' kernels and its own check."""
    return list({id(f): f for f in [*_kernels(layouts), nonfinite]}.values())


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
            warn_once(f"{path} was damaged: written again")
        write_text_atomic(path, text)
    except OSError as exc:
        warn_once(f"cannot write {path} ({reason(exc)}): {_UNCACHED}")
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


class _GuardedCache(FunctionCache):
    """numba's disk cache of one function, where a file that cannot be read or written costs a
    warning and a compile, never an exception: a damaged file is removed for the next process."""

    def load_overload(self, sig: Any, target_context: Any) -> Any:
        try:
            return super().load_overload(sig, target_context)
        except Exception as exc:  # unpickling or rebuilding damaged bytes can raise anything
            warn_once(f"damaged numba cache {self._base()}.* ({reason(exc)}): compiling again")
            self._discard()
            return None

    def save_overload(self, sig: Any, data: Any) -> None:
        try:
            super().save_overload(sig, data)
        except Exception as exc:  # the compiled code is good: only the next process pays
            warn_once(f"cannot write {self._base()}.* ({reason(exc)}): {_UNCACHED}")

    def _base(self) -> Path:
        """This function's cache files, less their ending: '.nbi' (index) or '.N.nbc' (data)."""
        return Path(self.cache_path) / self._impl.filename_base

    def _discard(self) -> None:
        """Remove this function's index and data files."""
        base = self._base()
        for path in [Path(f"{base}.nbi"), *base.parent.glob(f"{glob.escape(base.name)}.*.nbc")]:
            with contextlib.suppress(OSError):  # then saving fails too, with its own warning
                path.unlink(missing_ok=True)


class _ReachCache(_GuardedCache):
    """numba's disk cache of a kernel helper, where cache=True keeps it (beside its source),
    keyed also on everything the helper reaches and the numpy version: numba's own key covers
    the helper's file alone, and a function it calls in another file may change."""

    def _index_key(self, sig: Any, codegen: Any) -> tuple[Any, ...]:
        reached = fingerprint(self._py_func)
        return (*super()._index_key(sig, codegen), reached, np.__version__)


def kernel_helper(function: Callable[..., Any]) -> Any:
    """Decorator of a function that kernels call: njit with the kernels' IEEE errors and
    forceinline, so that LLVM inlines it where numba would type an njit(inline="always")
    helper again at every call and copy its IR there (measured: 1.2 s of the resonant
    feedforward update's 2.8 s compile); compiled once per signature and kept in numba's disk
    cache (_ReachCache), so a new cache folder or diagram does not compile it again. Inlined
    before numba prunes reference counts, its calls keep none in the kernel, arrays or not
    (tests/controllers/test_kernel_refcounts.py), and the loop runs as fast (measured)."""
    helper = numba.njit(forceinline=True, error_model="numpy")(function)
    with contextlib.suppress(RuntimeError):  # numba finds no folder for its files: uncached
        helper._cache = _ReachCache(function)
    return helper


@dataclass(frozen=True)
class _BeforeCompiling:
    """What precedes numba's compile of the loop of `diagram`: the notice, the disk caches of
    the functions it calls, in the cache folder (None: uncached), and their compile."""

    diagram: str
    layouts: tuple[BlockLayout, ...]
    callees: tuple[Any, ...]
    folder: Path | None

    def __call__(self, loop_cached: bool, sig: Any) -> None:
        kept = self.folder if loop_cached else None
        _notify(_compile_message(self.diagram, len(self.layouts), kept))
        kernels = _kernel_folder(self.folder)
        _cache_kernels(self.callees, kernels)
        if kernels is not None:
            args, _ = sigutils.normalize_signature(sig)
            _compile_beside(loop_calls(self.layouts, args))


class _LoopCache(_GuardedCache):
    """The guarded disk cache of a loop; what must precede a compile is done on a miss."""

    _impl_class = _LoopCacheImpl

    def __init__(self, py_func: Any, before_compiling: _BeforeCompiling) -> None:
        super().__init__(py_func)
        self._before_compiling = before_compiling

    def load_overload(self, sig: Any, target_context: Any) -> Any:
        found = super().load_overload(sig, target_context)
        if found is None:
            self._before_compiling(loop_cached=True, sig=sig)
        return found


class _Uncached(NullCache):
    """No disk cache for a loop: what must precede a compile is done at each one."""

    def __init__(self, before_compiling: _BeforeCompiling) -> None:
        self._before_compiling = before_compiling

    def load_overload(self, sig: Any, target_context: Any) -> None:
        self._before_compiling(loop_cached=False, sig=sig)


class _KernelLocator(_CacheLocator):
    """Where a kernel's numba files are: the checked kernels folder, under the kernel's digest
    (a file per digest: closures of one function over other values do not take turns)."""

    def __init__(self, folder: Path, digest: str, py_file: str) -> None:
        self._folder, self._digest = folder, digest
        self._py_file = py_file  # where numba's warning of a kernel it cannot cache points

    def ensure_cache_path(self) -> None:
        self._folder.mkdir(mode=0o700, parents=True, exist_ok=True)

    def get_cache_path(self) -> str:
        return str(self._folder)

    def get_source_stamp(self) -> str:
        return self._digest

    def get_disambiguator(self) -> str:
        return self._digest

    @classmethod
    def from_function(cls, py_func: Any, py_file: str) -> None:
        return None  # made for a kernel by _KernelCache, never found by numba's search


class _KernelCacheImpl(CompileResultCacheImpl):
    """numba's compile results of a kernel, at the place its locator says."""

    def __init__(self, py_func: Any, locator: _KernelLocator) -> None:
        self._lineno = py_func.__code__.co_firstlineno
        self._locator = locator
        name = f"{py_func.__module__}.{py_func.__qualname__}"
        self._filename_base = self.get_filename_base(name, getattr(sys, "abiflags", ""))


class _KernelCache(_GuardedCache):
    """The guarded disk cache of a kernel in `folder`, valid while its digest is.

    numba's own key holds the namedtuple classes of p, u and y, which each process makes
    anew, so it never matches in the next process: the key here is the types as text with
    their fields, and a loaded kernel takes this process's types, found the same."""

    def __init__(self, py_func: Any, folder: Path, digest: str) -> None:
        locator = _KernelLocator(folder, digest, py_func.__code__.co_filename)
        self._impl_class = functools.partial(_KernelCacheImpl, locator=locator)
        super().__init__(py_func)

    def _index_key(self, sig: Any, codegen: Any) -> tuple[str, Any]:
        return _types_text(sig), codegen.magic_tuple()

    def load_overload(self, sig: Any, target_context: Any) -> Any:
        found = super().load_overload(sig, target_context)
        return None if found is None else _retyped(found, sig)

    def holds(self, sig: Any, codegen: Any) -> bool:
        """Whether the index lists `sig` (an entry that fails to load is compiled then)."""
        try:
            return self._index_key(sig, codegen) in self._cache_file._load_index()
        except Exception:  # a damaged index: loading it repairs it
            return False


def _types_text(sig: Any) -> str:
    """The argument types of `sig` as text, with the fields of each namedtuple among them."""
    args, _ = sigutils.normalize_signature(sig)
    return repr([_type_text(arg) for arg in args])


def _type_text(numba_type: types.Type) -> tuple[str, Any, list[Any]]:
    fields = getattr(getattr(numba_type, "instance_class", None), "_fields", None)
    inner = numba_type.types if isinstance(numba_type, types.BaseTuple) else ()
    return str(numba_type), fields, [_type_text(item) for item in inner]


def _retyped(found: Any, sig: Any) -> Any:
    """A compile result loaded from disk, with this process's argument types for its own."""
    args, _ = sigutils.normalize_signature(sig)
    found.fndesc.argtypes = tuple(args)
    return found._replace(signature=signature(found.signature.return_type, *args))


def _kernel_digest(kernel: Any) -> str:
    """Cache key of a kernel: everything it reaches, how it is compiled and cached, and the
    numba, numpy and Python versions."""
    options = repr((type(kernel).__qualname__, sorted(kernel.targetoptions.items())))
    reached = fingerprint(kernel, _cache_kernels)
    key = "\n".join([reached, options, numba.__version__, np.__version__, sys.version])
    return hashlib.sha256(key.encode()).hexdigest()[:24]


def _cache_kernels(functions: Sequence[Any], folder: Path | None) -> None:
    """Give each of the njit `functions` that a new process can import the disk cache in
    `folder`, under its digest; None takes back the caches given before."""
    for function in functions:
        if folder is not None and importable(function):
            function._cache = _KernelCache(function.py_func, folder, _kernel_digest(function))
        elif isinstance(function._cache, _KernelCache):
            function._cache = NullCache()


_MOST_TASKS = 2048  # 2-byte tokens in a pipe's smallest buffer (one page), written before reading


def _may_fork() -> bool:
    """Whether a fork may compile beside this process (blocks.forks: allowed, no foreign
    thread), with two CPUs for this process."""
    return forks_allowed() and len(os.sched_getaffinity(0)) > 1 and no_foreign_threads()


def _compile_beside(calls: Sequence[Call]) -> None:
    """Compile the `calls` missing from their kernel disk caches in this process and in a fork
    of it, each process taking the next function from a pipe, the largest first: the fork's
    land in the disk cache, where the loop's compile loads them. Errors are left to the loop's
    compile, which reports them as it would have."""
    tasks = _uncompiled(calls)[:_MOST_TASKS]
    if len(tasks) < 2 or not _may_fork():
        return
    read, write = os.pipe()
    os.write(write, b"".join(struct.pack("=H", i) for i in range(len(tasks))))
    os.close(write)
    try:
        pid = os.fork()
    except OSError:  # no process to spare: the loop's compile compiles them
        os.close(read)
        return
    if pid == 0:  # the fork: leave without running exit handlers or flushing the parent's files
        try:
            _compile_taken(read, tasks)
        finally:
            os._exit(0)
    try:
        _compile_taken(read, tasks)
    except BaseException:
        os.kill(pid, signal.SIGKILL)
        raise
    finally:
        os.close(read)
        os.waitpid(pid, 0)


def _uncompiled(calls: Sequence[Call]) -> list[list[Call]]:
    """The calls a fork can share (through a kernel disk cache) that are neither in this process
    nor on disk yet, grouped by function (one process writes each index file), the largest
    function first (by the bytecode of all it reaches)."""
    tasks: dict[int, list[Call]] = {}
    for function, args in calls:
        cache = function._cache
        if not isinstance(cache, _KernelCache) or tuple(args) in function.overloads:
            continue
        if not cache.holds(args, function.targetctx.codegen()):
            tasks.setdefault(id(function), []).append((function, args))
    return sorted(tasks.values(), key=lambda task: -_bytecode_size(task[0][0]))


def _bytecode_size(function: Any) -> int:
    return sum(len(f.__code__.co_code) for f in reachable_functions(function))


def _compile_taken(read: int, tasks: Sequence[Sequence[Call]]) -> None:
    """Compile the tasks whose indices this process reads from the pipe `read`, till it is empty."""
    while token := os.read(read, 2):
        for function, args in tasks[struct.unpack("=H", token)[0]]:
            with contextlib.suppress(Exception):  # the loop's compile meets it again, says so
                function.compile(args)


def _compile_message(name: str, blocks: int, folder: Path | None) -> str:
    """The notice of a loop's compile: which diagram, and where it is kept for the next runs."""
    diagram = f"diagram {name!r}" if name else "a diagram"
    kept = "not cached: each new process compiles it again"
    if folder is not None:
        kept = f"cached in {folder} for the next runs"
    count = f"{blocks} block" if blocks == 1 else f"{blocks} blocks"
    return f"compiling the loop of {diagram} ({count}); {kept}"


def _python_loop(source: str, layouts: Sequence[BlockLayout], digest: str) -> Loop:
    """The loop in plain Python, from memory: `ltvff check` never touches the cache."""
    name = f"ltvff_loop_{digest}_py"
    return _import_source(source, name, f"<{name}>", _kernel_globals(layouts, True)).run_chunk


def _compiled_loop(source: str, layouts: Sequence[BlockLayout], digest: str, diagram: str) -> Loop:
    """The njit loop of `diagram`, with numba's disk cache when the cache folder takes it and
    every kernel can be imported again by the process that loads it."""
    name = f"ltvff_loop_{digest}"
    folder = _cache_folder()
    path = folder / f"{name}.py" if folder is not None and importable(*_kernels(layouts)) else None
    cached = path is not None and _write_once(path, source)
    filename = str(path) if cached else f"<{name}>"
    module = _import_source(source, name, filename, _kernel_globals(layouts, False))
    loop = numba.njit(error_model="numpy")(module.run_chunk)
    before = _BeforeCompiling(diagram, tuple(layouts), tuple(_callees(layouts)), folder)
    return _with_disk_cache(loop, before) if cached else _without_disk_cache(loop, before)


def _without_disk_cache(loop: Any, before_compiling: _BeforeCompiling) -> Any:
    """The njit loop, compiled by each new process; `before_compiling` precedes each compile."""
    loop._cache = _Uncached(before_compiling)
    return loop


def _with_disk_cache(loop: Any, before_compiling: _BeforeCompiling) -> Any:
    """The njit loop with the guarded disk cache (what loop.enable_caching() sets, but
    guarded), unless numba finds its __pycache__ unwritable."""
    _without_disk_cache(loop, before_compiling)
    try:
        loop._cache = _LoopCache(loop.py_func, before_compiling)
    except (OSError, RuntimeError) as exc:  # RuntimeError: numba found no cache locator
        warn_once(
            f"no place for numba's cache of {loop.py_func.__code__.co_filename} "
            f"({reason(exc)}): {_UNCACHED}"
        )
    return loop


_LOADED: dict[tuple[str, bool], Loop] = {}
_LOCK = threading.Lock()


def load_loop(
    source: str, layouts: Sequence[BlockLayout], python: bool, diagram: str = ""
) -> tuple[Loop, str, bool]:
    """The chunk function of this source (njit with disk cache, or plain Python), its key,
    and whether this process had it already (a rebuild with new numbers reuses it). numba
    compiles it at its first call, telling `compile_notice` first, with the `diagram` name."""
    digest = loop_digest(source, layouts)
    with _LOCK:
        reused = (digest, python) in _LOADED
        if not reused:
            _LOADED[(digest, python)] = (
                _python_loop(source, layouts, digest)
                if python
                else _compiled_loop(source, layouts, digest, diagram)
            )
        return _LOADED[(digest, python)], digest, reused
