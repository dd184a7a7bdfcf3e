"""The client's side of the server (docs/server.md): have it run a command on this process's
stdin, stdout and stderr, in its folder and environment, forward Ctrl-C and Ctrl-Z, and give
its exit code; ask it for its status, or to stop. Standard library only.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import sys

from ltvff.server_protocol import Channel, ProtocolError
from ltvff.server_snapshot import process_attributes

TYPE_CHECKING = False
if TYPE_CHECKING:
    from collections.abc import Sequence
    from types import FrameType
    from typing import Any

    from ltvff.server_files import ServerFiles
    from ltvff.server_protocol import Message

LOST_CODE = 1
"""The exit code when the server stops before the command it runs ends (killed)."""


def connect(files: ServerFiles) -> Channel | None:
    """A connection to the server's socket, or None when nothing listens there."""
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        sock.connect(files.socket)
    except OSError:
        sock.close()
        return None
    return Channel(sock)


def ask(files: ServerFiles, message: Message) -> Message | None:
    """Send `message` and return the answer; None when the server cannot be reached."""
    channel = connect(files)
    if channel is None:
        return None
    try:
        channel.send(message)
        return channel.receive()[0]
    except (OSError, ProtocolError):
        return None
    finally:
        channel.close()


def run_by_server(files: ServerFiles, token: str, argv: Sequence[str]) -> int | None:
    """The exit code of `argv` run by the server of `files` and `token` (checked: ltvff.console),
    or None when it cannot be reached or refuses: the caller runs it itself."""
    channel = connect(files)
    if channel is None:
        return None
    try:
        return _run(channel, token, argv)
    finally:
        channel.close()


def tell(files: ServerFiles, message: Message) -> None:
    """Send `message` without waiting for an answer (a server found stale: check again)."""
    channel = connect(files)
    if channel is not None:
        with contextlib.suppress(OSError):
            channel.send(message)
        channel.close()


def _run(channel: Channel, token: str, argv: Sequence[str]) -> int | None:
    ignored = [int(n) for n in signal.valid_signals() if signal.getsignal(n) == signal.SIG_IGN]
    attributes = process_attributes()
    request = ("run", token, sys.argv[0], list(argv), dict(os.environ), attributes, ignored)
    with _Forwarding(channel) as forwarding:
        try:
            folder = os.open(".", os.O_PATH | os.O_DIRECTORY)
        except OSError:
            return None
        try:
            channel.send(request, [0, 1, 2, folder])
            reply = channel.receive()[0]
        except (OSError, ValueError, ProtocolError):  # ValueError: what marshal cannot send
            return None
        finally:
            os.close(folder)
        if reply[0] != "started":
            return None
        forwarding.started()
        try:
            reply = channel.receive()[0]
        except (OSError, ProtocolError):
            reply = ("lost",)
    if reply[0] != "exit":
        print("ltvff: error: the server stopped before the command ended", file=sys.stderr)
        return LOST_CODE
    code: int = reply[1]
    return code


class _Forwarding:
    """While a command runs in the server, Ctrl-C (SIGINT) and Ctrl-Z (SIGTSTP, then SIGCONT
    when resumed) go to it as the terminal would send them. A Ctrl-C before it started waits;
    if the server then refuses, it interrupts this process as it would have."""

    def __init__(self, channel: Channel) -> None:
        self.channel = channel
        self.running = False
        self.interrupted = False
        self.previous: dict[int, Any] = {}

    def __enter__(self) -> _Forwarding:
        for number in (signal.SIGINT, signal.SIGTSTP):
            if signal.getsignal(number) != signal.SIG_IGN:  # as by nohup: ignored, not sent
                self.previous[number] = signal.signal(number, self._caught)
        return self

    def started(self) -> None:
        self.running = True
        if self.interrupted:
            self._forward(signal.SIGINT)

    def __exit__(self, *exc: object) -> None:
        for number, handler in self.previous.items():
            signal.signal(number, handler)
        if self.interrupted and not self.running:
            signal.raise_signal(signal.SIGINT)

    def _caught(self, number: int, _frame: FrameType | None) -> None:
        if number == signal.SIGINT:
            self.interrupted = True
            if self.running:
                self._forward(number)
            return
        if self.running:
            self._forward(signal.SIGTSTP)
        signal.signal(signal.SIGTSTP, signal.SIG_DFL)  # stopped here, as the shell expects
        os.kill(os.getpid(), signal.SIGTSTP)
        signal.signal(signal.SIGTSTP, self._caught)  # resumed
        if self.running:
            self._forward(signal.SIGCONT)

    def _forward(self, number: int) -> None:
        with contextlib.suppress(OSError):  # the server is gone: the wait for the exit says so
            self.channel.send(("signal", number))
