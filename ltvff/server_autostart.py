"""The server started by the console itself (docs/server.md): after a command it ran itself at a
terminal (or anywhere, with LTVFF_SERVER=1), when no server of this environment runs or
starts, `ltvff serve` is started detached, in this command's environment, so that the next
commands are served. Standard library only: the console imports it after its command.
"""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
import time

from ltvff.console import SERVER_ENV
from ltvff.server_files import DEFAULT_IDLE_S, ServerFiles, UnsafeFolder, checked_folder, read_state

TYPE_CHECKING = False
if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence
    from typing import Any

STARTING_LINE = (
    "ltvff: starting a warm server for the next commands of this environment (it stops after "
    f"{DEFAULT_IDLE_S:g} s without one, or with `ltvff serve --stop`; {SERVER_ENV}=0 starts none)"
)


def wanted(argv: Sequence[str], environment: Mapping[str, str]) -> bool:
    """Whether a command `argv`, run by the console itself, starts a server afterwards: on
    Linux, not `ltvff serve`, not with LTVFF_SERVER=0, and with standard error at a terminal
    (someone waits for the commands) or LTVFF_SERVER=1 (a script that runs many)."""
    setting = environment.get(SERVER_ENV)
    if setting == "0" or list(argv[:1]) == ["serve"] or not sys.platform.startswith("linux"):
        return False
    return setting == "1" or _at_terminal()


def _at_terminal() -> bool:
    try:
        return os.isatty(sys.stderr.fileno())
    except (AttributeError, ValueError, OSError):  # no standard error, or not a file
        return False


def start_for_next_commands(environment: Mapping[str, str]) -> bool:
    """Start `ltvff serve` detached, in `environment` (the one this process started with) and
    this process's interpreter, unless a server of this environment runs (usable here or
    not: `ltvff serve` would replace one of another environment) or starts (it holds the lock
    of the server's files until it is ready); whether it was started."""
    try:
        folder = checked_folder(create=True)
    except (UnsafeFolder, OSError):
        return False  # `ltvff serve` says why, when asked
    files = ServerFiles(folder)
    if _running(read_state(files)) or _failed_lately(files):
        return False
    try:
        lock = os.open(files.lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o600)
    except OSError:
        return False
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:  # held: a server is starting
        os.close(lock)
        return False
    try:  # the lock goes with `ltvff serve`, which holds it until its server is ready
        errors = os.open(files.autostart, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        try:
            subprocess.Popen(
                serve_command(),
                env=dict(environment),
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=errors,  # empty unless it could not start: then why
                start_new_session=True,  # the terminal's Ctrl-C and hang-up are not its
                pass_fds=(lock,),
            )
        finally:
            os.close(errors)
    except OSError:
        return False
    finally:
        os.close(lock)
    return True


def _failed_lately(files: ServerFiles) -> bool:
    """Whether the last server started here could not start (what `ltvff serve` printed is in
    `files.autostart`), within the idle timeout: not tried again at every command (a warm-up
    that fails, such as one that leaves a thread, fails again); `ltvff serve` says why."""
    try:
        info = os.stat(files.autostart)
    except OSError:
        return False
    return info.st_size > 0 and time.time() - info.st_mtime < DEFAULT_IDLE_S


def _running(state: dict[str, Any] | None) -> bool:
    """Whether the server that wrote `state` still runs (asked without a connection, which
    would count as activity and put its idle timeout off)."""
    if state is None or not isinstance(state.get("pid"), int):
        return False
    try:
        os.kill(state["pid"], 0)
    except ProcessLookupError:
        return False
    except OSError:  # another user's process: not this server
        return False
    return True


def serve_command() -> list[str]:
    """`ltvff serve` as this process was started: its interpreter, with the same options, and
    its script, module or code (what decides sys.path), a server being used only by commands
    of the interpreter it started in."""
    script = len(sys.orig_argv) - len(sys.argv) + 1  # sys.argv[0] and what came before it
    return [sys.executable, *sys.orig_argv[1:script], "serve"]
