"""A server of `ltvff serve` started for a test in a runtime folder of its own, its clients run
as the console script runs them, and nothing left running afterwards."""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from ltvff.commands.serve import ended
from ltvff.server_client import ask
from ltvff.server_files import ServerFiles

CONSOLE_SCRIPT = "from ltvff.console import console\nconsole()\n"
"""What the `ltvff` console script runs (pyproject's [project.scripts])."""

TIMEOUT_S = 180


def _default_signals() -> None:
    """Ctrl-C and Ctrl-Z as a terminal gives them (a test run in the background starts with
    SIGINT ignored, which a client would inherit and keep)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


class Served:
    """A server in a runtime folder of its own (short: a socket's path is at most 107 bytes),
    and the console script in a folder of its own (sys.path[0], whose changes make a server
    stale), run in `work`."""

    def __init__(self, work: Path, script: str = CONSOLE_SCRIPT, env: dict[str, str] | None = None):
        self.runtime = Path(tempfile.mkdtemp(prefix="ltvff-test-"))
        self.bin = Path(tempfile.mkdtemp(prefix="ltvff-bin-"))
        self.console = self.bin / "ltvff"
        self.console.write_text(script)
        self.work = work
        self.env = {**os.environ, "XDG_RUNTIME_DIR": str(self.runtime), **(env or {})}
        self.env.pop("LTVFF_SERVER", None)
        self.pid: int | None = None

    @property
    def files(self) -> ServerFiles:
        return ServerFiles(str(self.runtime / "ltvff"))

    def command(self, *args: str) -> list[str]:
        return [sys.executable, str(self.console), *args]

    def ltvff(
        self, *args: str, cwd: Path | None = None, env: dict[str, str] | None = None
    ) -> subprocess.CompletedProcess[bytes]:
        """A command as the console script runs it, its output as bytes."""
        return subprocess.run(
            self.command(*args),
            cwd=cwd or self.work,
            env={**self.env, **(env or {})},
            capture_output=True,
            timeout=TIMEOUT_S,
        )

    def popen(self, *args: str, cwd: Path | None = None) -> subprocess.Popen[bytes]:
        """A command started in a session of its own, as from a terminal of its own."""
        return subprocess.Popen(
            self.command(*args),
            cwd=cwd or self.work,
            env=self.env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            start_new_session=True,
            preexec_fn=_default_signals,
        )

    def start(self, idle_s: float = 120) -> str:
        """`ltvff serve`; its ready line."""
        done = self.ltvff("serve", "--idle-timeout", f"{idle_s:g}")
        assert done.returncode == 0, done.stderr
        line = done.stdout.decode()
        found = re.search(r"\(pid (\d+)\)", line)
        assert found, line
        self.pid = int(found[1])
        return line

    def facts(self) -> dict[str, Any] | None:
        """What the server says of itself (pid, commands served, those running), or None."""
        answer = ask(self.files, ("status",))
        return None if answer is None or answer[0] != "status" else answer[1]

    def served(self) -> int:
        facts = self.facts()
        assert facts is not None, "the server is not running"
        served: int = facts["served"]
        return served

    def wait_gone(self, pid: int, wait_s: float) -> bool:
        """Whether process `pid` has ended within `wait_s`."""
        return ended(pid, wait_s)

    def close(self) -> None:
        """Stop the server and what it runs (killed if it does not end), remove the folders."""
        facts = self.facts() or {}
        self.ltvff("serve", "--stop")
        for pid in [*facts.get("running", []), self.pid]:
            if pid is not None and not self.wait_gone(pid, 10):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
                self.wait_gone(pid, 10)
        shutil.rmtree(self.runtime, ignore_errors=True)
        shutil.rmtree(self.bin, ignore_errors=True)


def wait_until(condition: Any, wait_s: float, what: str) -> None:
    """Poll `condition()` until it is true, failing after `wait_s`."""
    deadline = time.monotonic() + wait_s
    while not condition():
        assert time.monotonic() < deadline, f"not in {wait_s:g} s: {what}"
        time.sleep(0.02)
