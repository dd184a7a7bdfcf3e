"""Where the server of this Python environment keeps its socket, its state and its log: a folder
only the user can use ($XDG_RUNTIME_DIR/ltvff, else /tmp/ltvff-<uid>). Standard library only:
the console imports it before deciding whether to import anything else.
"""

from __future__ import annotations

import marshal
import os
import stat
import sys
import zlib

TYPE_CHECKING = False  # typing is not imported: the console starts in a few ms
if TYPE_CHECKING:
    from typing import Any

RUNTIME_ENV = "XDG_RUNTIME_DIR"
DEFAULT_IDLE_S = 900.0  # how long a server waits for a command before it stops
MAX_SOCKET_PATH = 107  # bytes of a UNIX socket's path (sun_path less its terminating NUL)


class UnsafeFolder(Exception):
    """The server's folder exists but others could use it, or it is no folder: not used."""


class ServerFiles:
    """The socket, state and log in `folder` of the server of this interpreter (a virtual
    environment has its own), named by a checksum of sys.executable; the lock that a server
    started by the console holds while it starts, and what `ltvff serve` printed when the last
    such start failed (ltvff.server_autostart)."""

    def __init__(self, folder: str) -> None:
        base = os.path.join(folder, f"{zlib.crc32(os.fsencode(sys.executable)):08x}")
        self.folder = folder
        self.socket, self.state, self.log = f"{base}.sock", f"{base}.state", f"{base}.log"
        self.lock, self.autostart = f"{base}.lock", f"{base}.autostart"


def server_folder() -> str:
    """$XDG_RUNTIME_DIR/ltvff, else /tmp/ltvff-<uid>."""
    runtime = os.environ.get(RUNTIME_ENV)
    if runtime:
        return os.path.join(runtime, "ltvff")
    return f"/tmp/ltvff-{os.getuid()}"


def checked_folder(create: bool) -> str | None:
    """The server's folder if it is the user's alone (a directory, not a link, owned by the
    user, mode 700), created so when `create`; None when it is missing and not created. One
    that others could use raises UnsafeFolder: whoever can write there could answer as the
    server, whoever can connect could run commands as the user."""
    folder = server_folder()
    try:
        info = os.lstat(folder)
    except FileNotFoundError:
        if not create:
            return None
        os.makedirs(os.path.dirname(folder), exist_ok=True)
        os.mkdir(folder, 0o700)
        info = os.lstat(folder)
    _check_private(folder, info)
    return folder


def _check_private(folder: str, info: os.stat_result) -> None:
    if not stat.S_ISDIR(info.st_mode):
        problem, fix = "is not a folder", f"remove it, or set {RUNTIME_ENV}"
    elif info.st_uid != os.getuid():
        problem, fix = f"belongs to another user (uid {info.st_uid})", f"set {RUNTIME_ENV}"
    elif stat.S_IMODE(info.st_mode) != 0o700:
        problem = f"has mode {stat.S_IMODE(info.st_mode):o}, not 700"
        fix = f"chmod 700 {folder}"
    else:
        return
    raise UnsafeFolder(f"the server folder {folder} {problem}, so others could use it: {fix}")


def socket_path_fits(files: ServerFiles) -> bool:
    """Whether the socket's path is short enough for a UNIX socket."""
    return len(os.fsencode(files.socket)) <= MAX_SOCKET_PATH


def read_state(files: ServerFiles) -> dict[str, Any] | None:
    """What the server wrote beside its socket (its pid, token, start time, idle timeout and
    snapshot), or None when there is none or it cannot be read."""
    try:
        with open(files.state, "rb") as handle:
            state = marshal.loads(handle.read())  # (load() reads a file in small pieces)
    except (OSError, EOFError, ValueError, TypeError):
        return None
    return state if isinstance(state, dict) else None


def found_server() -> tuple[ServerFiles, dict[str, Any]] | None:
    """The files and state of this environment's server when its folder is safe and it wrote
    a state; None otherwise."""
    try:
        folder = checked_folder(create=False)
    except (UnsafeFolder, OSError):
        return None
    if folder is None:
        return None
    files = ServerFiles(folder)
    state = read_state(files)
    return None if state is None else (files, state)


def write_state(files: ServerFiles, state: dict[str, Any]) -> None:
    """Write the state atomically: a reader finds the old file, the new one or none."""
    temporary = f"{files.state}.{os.getpid()}"
    with open(temporary, "wb") as handle:
        handle.write(marshal.dumps(state))
    os.replace(temporary, files.state)
