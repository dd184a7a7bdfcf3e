"""The messages between a client and the server on its UNIX socket: tuples, marshalled, each
after its length; a request to run a command carries the client's stdin, stdout, stderr and
current folder as file descriptors. Standard library only (the console imports it).

Client to server: ("run", token, argv0, argv, environ, attributes, ignored signals) with the
descriptors,
("signal", number), ("status",), ("stop",), ("recheck",). Server to client: ("refused",
reason), ("started", pid), ("exit", code), ("status", facts), ("stopping", pid).
"""

from __future__ import annotations

import contextlib
import marshal
import os
import socket
import struct

TYPE_CHECKING = False
if TYPE_CHECKING:
    from collections.abc import Sequence
    from typing import Any

    Message = tuple[Any, ...]

_LENGTH = struct.Struct("!I")
MAX_MESSAGE = 1 << 24
RUN_FDS = 4  # stdin, stdout, stderr, the current folder
_CHUNK = 1 << 16


class ProtocolError(Exception):
    """The other end closed the connection, or sent something that is not a message."""


def close_all(fds: Sequence[int]) -> None:
    """Close descriptors, ignoring those already closed."""
    for fd in fds:
        with contextlib.suppress(OSError):
            os.close(fd)


class Channel:
    """One connection: messages sent whole, and read whole however the bytes arrive."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self._data = b""
        self._fds: list[int] = []

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, message: Message, fds: Sequence[int] = ()) -> None:
        """Send one message, with `fds` beside its first bytes."""
        body = marshal.dumps(message)
        data = _LENGTH.pack(len(body)) + body
        sent = socket.send_fds(self.sock, [data], list(fds)) if fds else self.sock.send(data)
        if sent < len(data):  # (sendall sends even nothing, and fails if the peer has gone)
            self.sock.sendall(data[sent:])

    def receive(self, most_fds: int = 0) -> tuple[Message, list[int]]:
        """The next message and the descriptors that came before it (at most `most_fds`),
        waiting for it."""
        while (message := self._next()) is None:
            self._read(most_fds)
        fds, self._fds = self._fds, []
        return message, fds

    def available(self) -> list[Message]:
        """Read what has arrived (the socket is readable) and return the messages complete."""
        self._read(0)
        found = []
        while (message := self._next()) is not None:
            found.append(message)
        return found

    def close(self) -> None:
        """Close the socket and any descriptor received but not taken."""
        close_all(self._fds)
        self._fds = []
        self.sock.close()

    def _read(self, most_fds: int) -> None:
        if most_fds:
            data, fds, _, _ = socket.recv_fds(self.sock, _CHUNK, most_fds)
            self._fds += fds
        else:
            data = self.sock.recv(_CHUNK)
        if not data:
            raise ProtocolError("connection closed")
        self._data += data

    def _next(self) -> Message | None:
        if len(self._data) < _LENGTH.size:
            return None
        size: int = _LENGTH.unpack_from(self._data)[0]
        if size > MAX_MESSAGE:
            raise ProtocolError(f"a message of {size} bytes")
        end = _LENGTH.size + size
        if len(self._data) < end:
            return None
        body, self._data = self._data[_LENGTH.size : end], self._data[end:]
        try:
            message = marshal.loads(body)
        except (EOFError, ValueError, TypeError) as exc:
            raise ProtocolError(f"not a message: {exc}") from None
        if not isinstance(message, tuple) or not message or not isinstance(message[0], str):
            raise ProtocolError(f"not a message: {message!r}"[:200])
        return message
