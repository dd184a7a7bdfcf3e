"""What an output folder holds and when a command may write into it.

Every command writes `spec.toml` into its folder: the resolved spec of its results (after
--set and the variant), headed by a comment naming the command, which repeats them when given
that file. A command writes into a folder that is new or empty, or that holds its own results
of the same spec (they are replaced, with a notice); any other folder is refused, naming
--out, unless --force.
"""

from __future__ import annotations

import errno
import os
import sys
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from blocks import BuildError, LtvffError, Spec
from blocks.files import write_text_atomic
from blocks.spec import PLAIN_NAME

SPEC_FILE = "spec.toml"
COMMANDS = ("run", "compare", "sweep", "learn")


def header(command: str) -> str:
    """The first line of spec.toml: the command whose results it resolves, and how to repeat."""
    return (
        f"# ltvff {command} wrote the results here from this spec; "
        f"`ltvff {command} spec.toml` repeats them"
    )


def spec_text(spec: Spec, command: str) -> str:
    """The text of spec.toml for `command`'s results of `spec`."""
    return f"{header(command)}\n{spec.to_toml()}"


def write_spec(out: Path, spec: Spec, command: str) -> Path:
    """Write spec.toml into `out`, atomically."""
    return write_text_atomic(out / SPEC_FILE, spec_text(spec, command))


def named(spec: Spec, name: str, key: str) -> Spec:
    """A copy of `spec` with sim.name = `name`, the folder a run of it writes to by default
    (refused, keyed `key`, unless a plain name; a [sim] that is no table refused first)."""
    if not PLAIN_NAME.fullmatch(name):
        raise BuildError(f"makes the output folder name {name!r}, which is not a plain name", key)
    data = {**spec.data, "sim": {**spec.sim(), "name": name}}
    return Spec(data, spec.source, spec.extra_sections, spec.overrides)


def _without(data: Mapping[str, Any], ignored: tuple[str, ...]) -> dict[str, Any]:
    return {key: value for key, value in data.items() if key not in ignored}


def _same(previous: str, spec: Spec, command: str, ignored: tuple[str, ...]) -> bool:
    """Whether spec.toml text `previous` is `command`'s, of `spec` (the `ignored` tables aside)."""
    first, _, body = previous.partition("\n")
    if first != header(command):
        return False
    try:
        data = tomllib.loads(body)
    except tomllib.TOMLDecodeError:
        return False
    return _without(data, ignored) == _without(spec.data, ignored)


def _previous(folder: Path) -> str | None:
    """The text of the folder's spec.toml, or None when there is none to read."""
    try:
        return (folder / SPEC_FILE).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return None


def _held(previous: str | None, command: str) -> str:
    """What a folder that `command` may not write holds, as its refusal says it."""
    first = (previous or "").partition("\n")[0]
    if previous is None:
        return "other files (no spec.toml of ltvff)"
    if first == header(command):
        return "the results of another spec"
    return next(
        (f"the results of ltvff {other}" for other in COMMANDS if first == header(other)),
        "other files (no spec.toml of ltvff)",
    )


def checked_folder(path: str | Path) -> Path:
    """`path` as a folder the command can write into or make, checked without making it: a
    folder that cannot be made fails before the run, and nothing is touched before the
    command's own checks pass (claim_folder makes it)."""
    folder = Path(path)
    existing = folder
    while not existing.exists() and existing.parent != existing:
        existing = existing.parent
    if not existing.is_dir():
        _cannot_make(folder, errno.EEXIST if existing == folder else errno.ENOTDIR)
    if not os.access(existing, os.W_OK | os.X_OK):
        _cannot_make(folder, errno.EACCES)
    return folder


def _cannot_make(folder: Path, code: int) -> None:
    raise LtvffError(f"cannot create the output folder {folder}: {os.strerror(code)}", "--out")


def claim_folder(
    out: Path, spec: Spec, command: str, force: bool = False, ignored: tuple[str, ...] = ()
) -> bool:
    """Whether `command`'s results of `spec` replace results in `out` (said on stderr), `out`
    made when it is new; a folder holding anything else is refused unless `force`.
    `ignored`: tables that do not decide the results (a sweep's plan)."""
    if not out.is_dir() or not any(out.iterdir()):
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            _cannot_make(out, exc.errno or errno.EIO)
        return False
    previous = _previous(out)
    if not force and (previous is None or not _same(previous, spec, command, ignored)):
        raise BuildError(
            f"{out} holds {_held(previous, command)}; give another --out, or --force to "
            "replace them",
            "--out",
        )
    print(f"ltvff: replacing the results in {out}", file=sys.stderr)
    return True
