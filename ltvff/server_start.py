"""Starting the server of this environment: warmed up, its snapshot recorded, listening; in this
process (`ltvff serve --foreground`) or in a detached one forked from it, so that it has this
process's interpreter, sys.path, flags and environment exactly."""

from __future__ import annotations

import contextlib
import os
import select
import signal
import socket
import sys
import time
import traceback
import warnings
from typing import NoReturn

from blocks import LtvffError
from ltvff import forking
from ltvff.server import Server
from ltvff.server_client import connect
from ltvff.server_files import ServerFiles, socket_path_fits
from ltvff.server_snapshot import environment_changes, interpreter, record
from ltvff.server_warm import warm_up

READY_TIMEOUT_S = 300.0  # the warm-up of a new machine builds matplotlib's font cache


def open_server(files: ServerFiles, idle_s: float) -> Server:
    """Warm up, record what was loaded, listen on the socket and write the state: a server
    that clients find, ready to serve."""
    from ltvff.console import STARTING_ENVIRONMENT, STARTING_WARNINGS

    warnings.resetwarnings()  # out of `ltvff serve`'s own main(): as the process started
    warnings.filters.extend(STARTING_WARNINGS[0])
    warnings.formatwarning = STARTING_WARNINGS[1]
    if not socket_path_fits(files):
        raise LtvffError(f"the socket path {files.socket} is too long: set XDG_RUNTIME_DIR")
    start = interpreter(STARTING_ENVIRONMENT)
    if start["cwd"] is None:  # sys.path has no relative entry: no folder of the user's held
        os.chdir("/")
    snapshot = record(start, warm_up())
    changes = environment_changes(STARTING_ENVIRONMENT)
    server = Server(files, _listen(files), snapshot, changes, idle_s)
    server.publish()
    return server


def ready_line(server: Server) -> str:
    """What `ltvff serve` prints once the server is ready."""
    return (
        f"ltvff: serving at {server.files.socket} (pid {os.getpid()}); it stops after "
        f"{server.idle_s:g} s without a command, or with `ltvff serve --stop`"
    )


def serve_in_foreground(files: ServerFiles, idle_s: float) -> None:
    """Serve in this process until idle, stopped, or interrupted (Ctrl-C, SIGTERM)."""
    _close_inherited(keep=())
    server = open_server(files, idle_s)
    print(ready_line(server), flush=True)
    server.serve()


def start_in_background(files: ServerFiles, idle_s: float) -> str:
    """Start the server detached (its own session, stdin and stdout /dev/null, stderr its log)
    and return its ready line once it listens; its failure to start as an LtvffError."""
    if not forking.fork_safe():
        raise LtvffError("this process may not fork (blocks.forks): run `ltvff serve` alone")
    read, write = os.pipe()
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    pid = forking.fork()
    if pid == 0:
        os.close(read)
        _become_server(files, idle_s, write)
    os.close(write)
    os.waitpid(pid, 0)
    try:
        return _answer(read, files)
    finally:
        os.close(read)


def _become_server(files: ServerFiles, idle_s: float, report: int) -> NoReturn:
    """In the fork: detach (a new session, then a fork that is no session leader), tell
    `report` its pid and then 'ready LINE' or 'error MESSAGE', and serve."""
    try:
        os.setsid()
        if forking.fork() != 0:
            os._exit(0)
        _close_inherited(keep=(report,))
        _detach_streams(files)
        os.write(report, f"pid {os.getpid()}\n".encode())
        server = open_server(files, idle_s)
        os.write(report, f"ready {ready_line(server)}\n".encode())
        os.close(report)
    except BaseException as exc:
        with contextlib.suppress(BaseException):
            traceback.print_exc()  # into the log, once detached
        with contextlib.suppress(OSError):
            os.write(report, f"error {' '.join(str(exc).split())}\n".encode())
        os._exit(1)
    try:
        server.serve()
    except BaseException:
        traceback.print_exc()  # into the log
        os._exit(1)
    os._exit(0)


def _answer(read: int, files: ServerFiles) -> str:
    """The ready line the starting server reports on `read`, or its error as an LtvffError."""
    lines = _read_lines(read, time.monotonic() + READY_TIMEOUT_S)
    found = dict(line.split(" ", 1) for line in lines if " " in line)
    if "ready" in found:
        return found["ready"]
    if "error" in found:
        raise LtvffError(f"the server could not start: {found['error']} (log: {files.log})")
    if "pid" in found:  # still warming up, or hung: it is not left running
        with contextlib.suppress(ProcessLookupError, ValueError):
            os.kill(int(found["pid"]), signal.SIGKILL)
    raise LtvffError(f"the server did not start within {READY_TIMEOUT_S:g} s (log: {files.log})")


def _read_lines(read: int, deadline: float) -> list[str]:
    """Lines from `read` until it is closed or the deadline passes."""
    data = b""
    while (left := deadline - time.monotonic()) > 0 and select.select([read], [], [], left)[0]:
        chunk = os.read(read, 4096)
        if not chunk:
            break
        data += chunk
    return data.decode(errors="replace").splitlines()


def _close_inherited(keep: tuple[int, ...]) -> None:
    """Close the descriptors this process inherited beyond 0, 1 and 2 (a test's or a
    terminal's pipes), except `keep`: no command's process may inherit them, and a detached
    server must not hold its starter's output open. Missing 0, 1 or 2 become /dev/null, so
    that a command's descriptors land there."""
    start = 3
    for fd in sorted(keep):
        os.closerange(start, fd)
        start = fd + 1
    os.closerange(start, os.sysconf("SC_OPEN_MAX"))
    for fd in range(3):
        try:
            os.fstat(fd)
        except OSError:
            os.open(os.devnull, os.O_RDWR)  # the lowest descriptor free: this one


def _detach_streams(files: ServerFiles) -> None:
    """stdin and stdout /dev/null, stderr the log (owner-only), all of them open as files."""
    null = os.open(os.devnull, os.O_RDWR)
    log = os.open(files.log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    for fd, target in ((null, 0), (null, 1), (log, 2)):
        os.dup2(fd, target)
    os.close(null)
    os.close(log)


def _listen(files: ServerFiles) -> socket.socket:
    """The listening socket; a socket file left by a server that is gone is replaced."""
    if os.path.lexists(files.socket):
        alive = connect(files)
        if alive is not None:
            alive.close()
            raise LtvffError(f"another server already listens at {files.socket}")
        os.unlink(files.socket)
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    listener.bind(files.socket)
    listener.listen(64)
    return listener
