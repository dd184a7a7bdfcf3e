"""Atomic file writes: a temporary file beside the target, renamed onto it when complete.

A crash leaves the old file or the new one, never half of one; the file gets the permissions
a plain open() would give (mkstemp's are owner-only).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

_UMASK = os.umask(0)
os.umask(_UMASK)


def temporary_beside(path: Path, suffix: str = "") -> Path:
    """A new empty file in the target's folder (created if needed), hidden by its name; an
    OSError names the target."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    except OSError as exc:
        raise _naming(exc, path) from exc
    os.close(fd)
    return Path(tmp)


def publish(tmp: Path, path: Path) -> Path:
    """Move a finished temporary file onto `path`, with the usual permissions."""
    os.chmod(tmp, 0o666 & ~_UMASK)
    os.replace(tmp, path)
    return path


@contextmanager
def atomic_write(path: str | os.PathLike[str], suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path to write; on success it replaces `path`, on error it is removed.
    An OSError on the way (a full disk) names `path`, not the temporary."""
    target = Path(path)
    tmp = temporary_beside(target, suffix)
    try:
        yield tmp
        publish(tmp, target)
    except OSError as exc:
        raise _naming(exc, target) from exc
    finally:
        tmp.unlink(missing_ok=True)


def _naming(exc: OSError, path: Path) -> OSError:
    """The same error (errno, message) about `path`: writers such as zipfile give none."""
    return OSError(exc.errno, exc.strerror or str(exc), str(path))


def write_text_atomic(path: str | os.PathLike[str], text: str) -> Path:
    """Write `text` to `path` atomically."""
    with atomic_write(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)
