"""The warm resident process of `ltvff serve` (docs/server.md): it has imported and warmed up
what the commands use (ltvff.server_warm) and forks a process per command (ltvff.server_child)
on the client's stdin, stdout and stderr, in its folder and environment.

It serves only while it would behave exactly as a fresh process: the client has checked its
snapshot (ltvff.server_snapshot); at each request it checks that the client's environment
and process attributes are its own and that it has no thread a fork would copy badly
(blocks.forks), and, once the command has started, that none of the files it loaded changed
(then it stops). A client that goes away has its command's process group terminated.
It stops after its idle timeout, when told to (`ltvff serve --stop`), or on SIGTERM.
"""

from __future__ import annotations

import contextlib
import functools
import os
import selectors
import signal
import socket
import struct
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from blocks.forks import no_foreign_threads
from ltvff import forking
from ltvff.server_child import run_command
from ltvff.server_files import ServerFiles, write_state
from ltvff.server_protocol import RUN_FDS, Channel, ProtocolError, close_all
from ltvff.server_snapshot import changed_file, comparable_environment, process_attributes

if TYPE_CHECKING:
    from ltvff.server_protocol import Message

REQUEST_TIMEOUT_S = 5.0  # for a client to send its request once connected
KILL_GRACE_S = 2.0  # between SIGTERM and SIGKILL to the command of a client gone
FORWARDED = frozenset({signal.SIGINT, signal.SIGTSTP, signal.SIGCONT})
_STOPPING = (signal.SIGTERM, signal.SIGINT)


@dataclass
class _Job:
    """A command running: its process (the leader of its group), a descriptor that becomes
    readable when it ends, and the client's connection (None once the client is gone)."""

    pid: int
    pidfd: int
    channel: Channel | None
    kill_at: float | None = None


class Server:
    """The serving loop on a listening socket, for clients whose checks match `snapshot`;
    `changes` are what its imports set in its environment since it started."""

    def __init__(
        self,
        files: ServerFiles,
        listener: socket.socket,
        snapshot: dict[str, Any],
        changes: tuple[dict[str, str], list[str]],
        idle_s: float,
    ) -> None:
        self.files, self.listener, self.snapshot, self.idle_s = files, listener, snapshot, idle_s
        self.changes = changes  # to its environment since it started: ltvff.server_child
        self.token = os.urandom(16).hex()
        self.started = time.time()
        self.served = 0
        self.stopping = False
        self.jobs: dict[int, _Job] = {}
        self.attributes = process_attributes()
        self.selector = selectors.DefaultSelector()
        self._wake_read, self._wake_write = os.pipe2(os.O_NONBLOCK | os.O_CLOEXEC)
        self._signalled = False
        self._handlers: dict[int, Any] = {}
        self._last_activity = time.monotonic()

    def state(self) -> dict[str, Any]:
        """What it writes beside its socket for clients to check before connecting."""
        return {
            "pid": os.getpid(),
            "token": self.token,
            "started": self.started,
            "idle_s": self.idle_s,
            "snapshot": self.snapshot,
        }

    def facts(self) -> dict[str, Any]:
        """What `ltvff serve --status` says of it."""
        return {
            "pid": os.getpid(),
            "started": self.started,
            "served": self.served,
            "running": sorted(self.jobs),
            "idle_s": self.idle_s,
            "socket": self.files.socket,
        }

    def publish(self) -> None:
        """Write its state beside the socket: clients find it from now on (and connect; the
        requests wait until it serves)."""
        write_state(self.files, self.state())

    def serve(self) -> None:
        """Serve until idle, told to stop or signalled, and every command has ended."""
        for number in _STOPPING:
            self._handlers[number] = signal.signal(number, self._stop_signal)
        signal.set_wakeup_fd(self._wake_write)
        self.selector.register(self.listener, selectors.EVENT_READ, "accept")
        self.selector.register(self._wake_read, selectors.EVENT_READ, "wake")
        try:
            while not (self.stopping and not self.jobs):
                for key, _ in self.selector.select(self._timeout()):
                    self._dispatch(key.data)
                self._on_time()
        finally:
            self.stop()
            self._restore_signals()
            for job in list(self.jobs.values()):  # only when the loop failed
                self._kill(job, signal.SIGKILL)
            self.selector.close()
            close_all([self._wake_read, self._wake_write])

    def stop(self) -> None:
        """Take no more requests and remove the socket and state (a new server may start at
        once); the loop ends when the commands running have ended."""
        if self.stopping:
            return
        self.stopping = True
        with contextlib.suppress(KeyError, ValueError):
            self.selector.unregister(self.listener)
        self.listener.close()
        for path in (self.files.state, self.files.socket):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(path)

    def _stop_signal(self, _number: int, _frame: object) -> None:
        self._signalled = True

    def _restore_signals(self) -> None:
        signal.set_wakeup_fd(-1)
        for number, handler in self._handlers.items():
            signal.signal(number, handler)

    def _timeout(self) -> float | None:
        now = time.monotonic()
        deadlines = [job.kill_at for job in self.jobs.values() if job.kill_at is not None]
        if not self.jobs and not self.stopping:
            deadlines.append(self._last_activity + self.idle_s)
        return max(0.0, min(deadlines) - now) if deadlines else None

    def _on_time(self) -> None:
        now = time.monotonic()
        if self._signalled or (not self.jobs and now >= self._last_activity + self.idle_s):
            self.stop()
        for job in self.jobs.values():
            if job.kill_at is not None and now >= job.kill_at:
                self._kill(job, signal.SIGKILL)
                job.kill_at = None

    def _dispatch(self, what: Any) -> None:
        if what == "accept":
            self._accept()
        elif what == "wake":
            with contextlib.suppress(BlockingIOError):
                os.read(self._wake_read, 512)
        elif what[0] == "client":
            self._from_client(what[1])
        else:
            self._reap(what[1])

    def _accept(self) -> None:
        try:
            sock, _ = self.listener.accept()
        except OSError:
            return
        self._last_activity = time.monotonic()
        channel, kept, fds = Channel(sock), False, []
        try:
            sock.settimeout(REQUEST_TIMEOUT_S)
            if _peer_uid(sock) == os.getuid():
                message, fds = channel.receive(most_fds=RUN_FDS)
                kept = self._answer(channel, message, fds)
        except (OSError, ProtocolError, ValueError, TypeError, IndexError):
            kept = False
        finally:
            close_all(fds)  # the command's process has its own copies
            if not kept:
                channel.close()

    def _answer(self, channel: Channel, message: Message, fds: Sequence[int]) -> bool:
        """Answer a request; True when the connection now belongs to a running command."""
        kind = message[0]
        if kind == "run":
            return self._run(channel, message, fds)
        if kind == "stop" or (kind == "recheck" and changed_file(self.snapshot) is not None):
            self.stop()
            channel.send(("stopping", os.getpid()))
        else:
            channel.send(("status", self.facts()))
        return False

    def _refusal(self, message: Message, fds: Sequence[int]) -> str | None:
        """Why this server may not run the request as a fresh process would, or None. Its
        files the client has checked just before (ltvff.console): the server checks them
        again once the command has started, beside it, and stops if one changed."""
        _, token, _, argv, environ, attributes, _ = message
        if len(fds) != RUN_FDS or token != self.token:
            return "the request is not for this server"
        if list(argv[:1]) == ["serve"]:
            return "`ltvff serve` runs in its own process"
        if self.stopping:
            return "the server is stopping"
        if comparable_environment(environ) != self.snapshot["environment"]:
            return "the environment differs from the server's"
        if tuple(attributes) != self.attributes:
            return "the process attributes (user, umask, limits...) differ from the server's"
        if not no_foreign_threads():
            return "the server runs a thread, and may not fork"
        return None

    def _run(self, channel: Channel, message: Message, fds: Sequence[int]) -> bool:
        reason = self._refusal(message, fds)
        if reason is not None:
            channel.send(("refused", reason))
            return False
        _, _, argv0, argv, environ, _, ignored = message
        self.served += 1
        pid = forking.fork()
        if pid == 0:
            close = functools.partial(self._close_in_child, channel)
            run_command(argv0, argv, (environ, *self.changes), ignored, fds, close)
        with contextlib.suppress(OSError):  # the child does the same; either may be first
            os.setpgid(pid, pid)
        job = _Job(pid, os.pidfd_open(pid), channel)
        self.jobs[pid] = job
        channel.sock.settimeout(None)
        self.selector.register(job.pidfd, selectors.EVENT_READ, ("exited", job))
        self.selector.register(channel, selectors.EVENT_READ, ("client", job))
        with contextlib.suppress(OSError):
            channel.send(("started", pid))
        if changed_file(self.snapshot) is not None:  # while the command starts: see _refusal
            self.stop()
        return True

    def _close_in_child(self, channel: Channel) -> None:
        """In a command's process: close every descriptor of the server (the connection of
        its client too: the server answers it), restore the signals' handlers."""
        self._restore_signals()
        self.selector.close()
        self.listener.close()
        channel.close()
        close_all([self._wake_read, self._wake_write])
        for job in self.jobs.values():
            os.close(job.pidfd)
            if job.channel is not None:
                job.channel.close()

    def _from_client(self, job: _Job) -> None:
        assert job.channel is not None
        try:
            messages = job.channel.available()
        except (OSError, ProtocolError):
            self._abandoned(job)
            return
        for message in messages:
            if message[0] == "signal" and message[1] in FORWARDED:
                self._kill(job, message[1])

    def _abandoned(self, job: _Job) -> None:
        """The client went away (killed, its terminal closed): terminate its command's
        process group, and kill it if it has not ended within KILL_GRACE_S."""
        assert job.channel is not None
        self.selector.unregister(job.channel)
        job.channel.close()
        job.channel = None
        self._kill(job, signal.SIGTERM)
        self._kill(job, signal.SIGCONT)  # a stopped process takes SIGTERM when continued
        job.kill_at = time.monotonic() + KILL_GRACE_S

    def _kill(self, job: _Job, number: int) -> None:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(job.pid, number)

    def _reap(self, job: _Job) -> None:
        """The command's process ended: its exit code to the client (the shell's 128 + N for
        a signal N). Of a client gone, what remains of the group is killed first, while the
        unreaped process keeps its group's number from being reused."""
        if job.channel is None:
            self._kill(job, signal.SIGKILL)
        _, status = os.waitpid(job.pid, 0)
        code = os.waitstatus_to_exitcode(status)
        self.selector.unregister(job.pidfd)
        os.close(job.pidfd)
        del self.jobs[job.pid]
        self._last_activity = time.monotonic()
        if job.channel is not None:
            self.selector.unregister(job.channel)
            with contextlib.suppress(OSError):
                job.channel.send(("exit", code if code >= 0 else 128 - code))
            job.channel.close()


def _peer_uid(sock: socket.socket) -> int:
    """The user id of the process at the other end of a UNIX socket."""
    credentials = sock.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
    uid: int = struct.unpack("3i", credentials)[1]
    return uid
