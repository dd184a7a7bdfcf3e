"""What a server records when it starts, and what a process compares with it before a command
is run by the server: the server is used only where it behaves as this process would.

A snapshot holds the interpreter (executable, version, sys.path, flags, -X and -W options), the
environment, and the identity (inode, size, mtime, ctime) of every file the server has loaded
or read at start: each module's file and its folder, every sys.path folder (a package
installed or removed changes it), each distribution's metadata and entry points, the .pth
files. Standard library only, and only stat calls to check: the console checks it at each
command.
"""

from __future__ import annotations

import os
import sys

TYPE_CHECKING = False  # typing is not imported: the console checks a snapshot in a few ms
if TYPE_CHECKING:
    from collections.abc import Iterable, Mapping
    from typing import Any

VOLATILE = frozenset({"PWD", "OLDPWD", "_", "SHLVL", "LTVFF_SERVER"})
"""Environment variables left out of the comparison: the shell's own bookkeeping, which no
code that the server runs at its start reads (a command's process gets the client's own
environment whole), and the variable that chooses whether to use a server at all."""

CWD_FILES = ("matplotlibrc", ".numba_config.yaml")
"""Files that matplotlib and numba read from the current folder when imported: where one is
present, a fresh process would read it and the server did not, so the server is not used."""

DISTRIBUTION_FILES = ("METADATA", "PKG-INFO", "entry_points.txt")
"""What importlib.metadata reads of a distribution: versions, and the entry points of plugin
block types."""

Signature = tuple[int, int, int, int] | None


def signature(path: str) -> Signature:
    """A file's identity: inode, size, mtime and ctime in ns (a file replaced, edited or touched
    differs), or None when there is none."""
    try:
        info = os.stat(path)
    except (OSError, ValueError):
        return None
    return (info.st_ino, info.st_size, info.st_mtime_ns, info.st_ctime_ns)


def comparable_environment(environ: Mapping[str, str]) -> dict[str, str]:
    """The environment less VOLATILE."""
    return {key: value for key, value in environ.items() if key not in VOLATILE}


def environment_changes(start: Mapping[str, str]) -> tuple[dict[str, str], list[str]]:
    """What this process's imports and ltvff.cli.main have set in its environment since it
    started with `start`, and removed: a command's process forked from the server applies
    them to its client's environment, as a fresh process's imports would have."""
    now = os.environ
    changed = {key: value for key, value in now.items() if start.get(key) != value}
    return changed, sorted(key for key in start if key not in now)


def _in_current_folder(entry: str) -> bool:
    """Whether imports from this sys.path entry depend on the current folder: a relative path
    (as '' of `python -c`) that no path hook of its own claims (an editable install's does)."""
    from importlib.machinery import FileFinder

    finder = sys.path_importer_cache.get(entry)
    return not os.path.isabs(entry) and (finder is None or isinstance(finder, FileFinder))


def interpreter(environ: Mapping[str, str]) -> dict[str, Any]:
    """This interpreter as a command's behaviour depends on it: sys.executable, the version,
    sys.path (and the current folder, when sys.path has a relative entry), flags, -u, -X and
    -W, and `environ`, the environment it started with."""
    relative = any(_in_current_folder(entry) for entry in sys.path)
    return {
        "executable": sys.executable,
        "version": sys.version,
        "path": list(sys.path),
        "cwd": os.getcwd() if relative else None,
        "flags": tuple(sys.flags),
        "unbuffered": unbuffered(),
        "xoptions": dict(sys._xoptions),
        "warnoptions": list(sys.warnoptions),
        "environment": comparable_environment(environ),
    }


def unbuffered() -> bool | None:
    """Whether Python was started with -u (which sys.flags does not tell): its standard
    streams write through; None when it started with neither stdout nor stderr."""
    stream = sys.__stdout__ or sys.__stderr__
    return None if stream is None else stream.write_through


def process_attributes() -> tuple[Any, ...]:
    """What a process inherits and a command may depend on, beyond the interpreter: user and
    groups, umask (read at import by blocks.files), CPU affinity, priority, resource limits."""
    import resource

    umask = os.umask(0)
    os.umask(umask)
    limits = sorted(
        (name, resource.getrlimit(getattr(resource, name)))
        for name in dir(resource)
        if name.startswith("RLIMIT_")
    )
    return (
        os.getuid(),
        os.geteuid(),
        os.getgid(),
        os.getegid(),
        sorted(os.getgroups()),
        umask,
        sorted(os.sched_getaffinity(0)),
        os.getpriority(os.PRIO_PROCESS, 0),
        limits,
    )


def _loaded_paths() -> set[str]:
    """The file of every loaded module and its folder, and each package's folders."""
    found: set[str] = set()
    for module in list(sys.modules.values()):
        names = vars(module) if hasattr(module, "__dict__") else {}
        file = names.get("__file__")
        if isinstance(file, str):
            found.update((os.path.abspath(file), os.path.dirname(os.path.abspath(file))))
        found.update(os.path.abspath(p) for p in names.get("__path__") or () if isinstance(p, str))
    return found


def _installed_paths(folders: Iterable[str]) -> set[str]:
    """Each sys.path folder, and in each its .pth files, distributions and their metadata."""
    found: set[str] = set()
    for folder in folders:
        found.add(os.path.abspath(folder))
        try:
            entries = list(os.scandir(folder))
        except OSError:
            continue
        for entry in entries:
            if entry.name.endswith((".dist-info", ".egg-info")):
                found.add(entry.path)
                found.update(os.path.join(entry.path, name) for name in DISTRIBUTION_FILES)
            elif entry.name.endswith(".pth"):
                found.add(entry.path)
    return found


def record(start: Mapping[str, Any], read: Iterable[str]) -> dict[str, Any]:
    """The snapshot of a warmed-up server: `start` (interpreter() when it started), and the
    signatures of what it loaded and installed, of `read` (other files it read at start) and
    of its executable. CWD_FILES must be absent from its current folder (it imported
    matplotlib and numba there)."""
    for name in CWD_FILES:
        if os.path.lexists(name):
            path = os.path.abspath(name)
            raise ValueError(f"{path} is read at import: start the server in another folder")
    paths = _loaded_paths() | _installed_paths(start["path"]) | set(read) | {sys.executable}
    return {**start, "files": sorted((path, signature(path)) for path in paths)}


def mismatch(snapshot: Mapping[str, Any], environ: Mapping[str, str]) -> str | None:
    """How this process, started with `environ` (ltvff.console.STARTING_ENVIRONMENT), differs
    from the server's (its interpreter, environment, or a file of CWD_FILES in its folder), or
    None."""
    mine = interpreter(environ)
    for key, value in mine.items():
        if snapshot.get(key) != value:
            return f"its {key} differs"
    for name in CWD_FILES:
        if os.path.lexists(name):
            return f"{name} in this folder"
    return None


def unusable(snapshot: Mapping[str, Any], environ: Mapping[str, str]) -> tuple[str, bool] | None:
    """Why the server of `snapshot` may not run the commands of this process, started with
    `environ`, and whether that is because it is stale (a file it loaded changed: it should
    stop); None when it may."""
    reason = mismatch(snapshot, environ)
    if reason is not None:
        return f"{reason} from this process's", False
    changed = changed_file(snapshot)
    if changed is not None:
        return f"{changed} changed since it started", True
    return None


def changed_file(snapshot: Mapping[str, Any]) -> str | None:
    """The first recorded file that is no longer as it was, or None: the server is stale."""
    for path, seen in snapshot["files"]:
        if signature(path) != seen:
            return path
    return None
