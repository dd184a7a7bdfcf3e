"""Generate the one loop over time of a scheduled diagram, and load it compiled or in Python.

The generated module defines `run_chunk(k0, n, Ts, sig, state, params, log, strict)`:
for each sample k = k0 .. k0+n-1 at t = k Ts it runs the output kernels in schedule order,
writes the logged columns, then runs the update kernels. Blocks at rate r run only where
k % r == 0 and hold their outputs in between. Every signal after the outputs of each sample
and every state after its updates is added, times 0, into an accumulator (`seen_sig`,
`seen_state`: 0 while all is finite, NaN from the first NaN or Inf on, a few vectorized
additions a sample); one test of them at the end of the chunk gives (3, n): some value was
non-finite at some sample, even one that no block read, no log kept and the next sample
overwrote. Only when `strict` does the loop test every sample, to name where it began:
(1, i) an output at sample k0+i, (2, i) a state updated at sample k0+i. (0, n): all finite.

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
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numba
import numpy as np
from numba.core.caching import CompileResultCacheImpl, FunctionCache, InTreeCacheLocator

from .errors import LtvffError
from .files import write_text_atomic
from .fingerprint import fingerprint, importable
from .kernels import nonfinite

CACHE_ENV = "LTVFF_CACHE_DIR"


@dataclass(frozen=True)
class BlockLayout:
    """Where one leaf block's numbers live in the flat buffers of the loop."""

    path: str
    rate: int
    param_names: tuple[str, ...]
    param_slots: tuple[int, ...]
    inputs: tuple[tuple[str, int, int], ...]  # (port, start, stop) in sig
    outputs: tuple[tuple[str, int, int], ...]
    state: tuple[int, int]
    output_kernel: Callable[..., None]
    update_kernel: Callable[..., None] | None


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


def _tuple_of(items: Sequence[str]) -> str:
    return "(" + "".join(f"{item}, " for item in items) + ")"


def _namedtuple(kind: str, index: int, fields: Sequence[str]) -> str:
    return f"_{kind}{index} = record_type({tuple(fields)!r})"


def _log_lines(logged: Sequence[tuple[int, int]]) -> list[str]:
    """Copy the logged signal slices into row i of `log`, with constant indices."""
    lines, column = [], 0
    for a, b in logged:
        if b - a == 1:
            lines.append(f"        log[i, {column}] = sig[{a}]")
        else:
            lines += [
                f"        for j in range({b - a}):",
                f"            log[i, {column} + j] = sig[{a} + j]",
            ]
        column += b - a
    return lines


def generate_source(
    layouts: Sequence[BlockLayout],
    calls: Sequence[int],
    n_sig: int,
    n_state: int,
    logged: Sequence[tuple[int, int]],
    check_every_sample: bool = True,
) -> str:
    """Python source of the fused loop for blocks `layouts`, outputs called in order `calls`,
    logging the signal slices `logged` (start, stop) side by side. check_every_sample=False
    checks only the values at the end of each chunk: the baseline of its cost's benchmark."""
    head = [
        '"""Generated by ltvff.blocks.codegen: one loop over time for one diagram."""',
        "import numpy as np",
        "from blocks.kernels import accumulate_nonfinite, nonfinite",
        "from blocks.records import record_type",
        "",
    ]
    bind: list[str] = []
    for i, block in enumerate(layouts):
        for kind, fields in (
            ("P", block.param_names),
            ("U", [p for p, _, _ in block.inputs]),
            ("Y", [p for p, _, _ in block.outputs]),
        ):
            if fields:
                head.append(_namedtuple(kind, i, fields))
        params = [f"params[{slot}]" for slot in block.param_slots]
        ins = [f"sig[{a}:{b}]" for _, a, b in block.inputs]
        outs = [f"sig[{a}:{b}]" for _, a, b in block.outputs]
        bind += [
            f"    # {block.path}",
            f"    p{i} = _P{i}{_tuple_of(params)}" if params else f"    p{i} = ()",
            f"    u{i} = _U{i}{_tuple_of(ins)}" if ins else f"    u{i} = ()",
            f"    y{i} = _Y{i}{_tuple_of(outs)}" if outs else f"    y{i} = ()",
            f"    x{i} = state[{block.state[0]}:{block.state[1]}]",
        ]

    def guarded(i: int, statement: str) -> list[str]:
        rate = layouts[i].rate
        if rate == 1:
            return [f"        {statement}"]
        return [f"        if k % {rate} == 0:", f"            {statement}"]

    seen = "seen_" if check_every_sample else ""  # every value so far, or the last ones
    body = [
        "",
        "def run_chunk(k0, n, Ts, sig, state, params, log, strict):",
        *bind,
        f"    seen_sig, seen_state = np.zeros({n_sig}), np.zeros({n_state})",
        "    for i in range(n):",
        "        k = k0 + i",
        "        t = k * Ts",
    ]
    for i in calls:
        body += guarded(i, f"out{i}(t, p{i}, x{i}, u{i}, y{i})")
    if check_every_sample:
        body.append(f"        accumulate_nonfinite(seen_sig, sig, {n_sig})")
    # The in-loop checks, never true unless strict, also keep LLVM from transforming the loop
    # into slower code (measured: 167 vs 210 ns/sample on the representative loop).
    body += [f"        if strict and nonfinite(sig, {n_sig}):", "            return 1, i"]
    body += _log_lines(logged)
    for i, block in enumerate(layouts):
        if block.update_kernel is not None:
            body += guarded(i, f"upd{i}(t, p{i}, x{i}, u{i})")
    if check_every_sample:
        body.append(f"        accumulate_nonfinite(seen_state, state, {n_state})")
    body += [
        f"        if strict and nonfinite(state, {n_state}):",
        "            return 2, i",
        f"    if nonfinite({seen}sig, {n_sig}) or nonfinite({seen}state, {n_state}):",
        "        return 3, n",
        "    return 0, n",
        "",
    ]
    return "\n".join(head + body)


def _kernels(layouts: Sequence[BlockLayout]) -> list[Callable[..., None]]:
    return [k for b in layouts for k in (b.output_kernel, b.update_kernel) if k is not None]


def loop_digest(source: str, layouts: Sequence[BlockLayout]) -> str:
    """Cache key: the loop source, every kernel it calls, and the numba, numpy and Python
    versions (numba compiles its own numpy, so the kernels' digest does not walk numpy)."""
    engine = fingerprint(generate_source, nonfinite)  # how this module turns kernels into a loop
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
