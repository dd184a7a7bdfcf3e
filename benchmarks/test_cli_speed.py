"""The command line as a user waits for it: `ltvff run` of the paper scenario (figures and
recording), `ltvff run --no-rerun` and `ltvff compare` (8 variants), each a subprocess on a warm
cache, against the floor of every Python command here: `python -c "import numpy"`; the same
three through the console script with a warm server running (`ltvff serve`, its own runtime
folder); and for reference `ltvff run` with its figures and recording made in its own process
(no forks).

    pytest benchmarks/test_cli_speed.py -q -s      # ~4 min on 2 cores

Each row's time is the fastest of ROUNDS (the rows interleaved round by round, so that a busy
moment of the machine weighs on all of them), as seconds and as a ratio to the floor;
issue 12's targets are in seconds on the 2-core machine of the README.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import pytest

from ltvff.metrics import write_json

RESULTS = "benchmarks/results/cli_speed.json"
ROUNDS = 5
LTVFF = (sys.executable, "-m", "ltvff.cli")
CONSOLE = (str(Path(sys.executable).parent / "ltvff"),)  # the console script: uses a server
ONE_PROCESS = (  # ltvff with its figures and recording made in its own process, for reference
    sys.executable,
    "-c",
    "import sys, ltvff.forking; ltvff.forking.FORKS = False; "
    "from ltvff.cli import main; sys.exit(main(sys.argv[1:]))",
)
ROWS = {
    "floor": ((sys.executable, "-c", "import numpy"), None),
    "run": ((*LTVFF, "run", "--force", "--out"), 1.5),
    "run_no_rerun": ((*LTVFF, "run", "--no-rerun", "--force", "--out"), 1.2),
    "compare": ((*LTVFF, "compare", "--force", "--out"), 2.0),
    "run_in_one_process": ((*ONE_PROCESS, "run", "--force", "--out"), None),
    "run_served": ((*CONSOLE, "run", "--force", "--out"), 1.5),
    "run_no_rerun_served": ((*CONSOLE, "run", "--no-rerun", "--force", "--out"), 1.2),
    "compare_served": ((*CONSOLE, "compare", "--force", "--out"), 2.0),
}
SERVED_ENV: dict[str, str] = {}  # the served rows' runtime folder (the server's), set below


def _served_environment() -> dict[str, str]:
    """The environment of the server and of the served rows: this one without pytest's
    PYTEST_CURRENT_TEST (it names the current test: a server is used only by commands of the
    environment it started in), with the server's runtime folder."""
    kept = {k: v for k, v in os.environ.items() if k != "PYTEST_CURRENT_TEST"}
    return kept | SERVED_ENV


def _command(row: str, out: Path) -> list[str]:
    command, _ = ROWS[row]
    return [*command, str(out / row)] if row != "floor" else list(command)


def _seconds(row: str, out: Path) -> float:
    """Wall time of one subprocess of the row (its output discarded, its exit code checked)."""
    env = _served_environment() if row.endswith("_served") else None
    started = time.perf_counter()
    subprocess.run(_command(row, out), check=True, capture_output=True, env=env)
    return time.perf_counter() - started


def _serve(*args: str) -> str:
    done = subprocess.run(
        [*CONSOLE, "serve", *args], capture_output=True, text=True, env=_served_environment()
    )
    return done.stdout + done.stderr


def _served_count() -> int:
    status = _serve("--status")
    assert "commands served" in status and "not used here" not in status, status
    return int(status.split(" commands served")[0].rsplit(" ", 1)[-1])


@pytest.fixture(scope="module")
def out() -> Any:
    with tempfile.TemporaryDirectory(prefix="ltvff-cli-bench-") as folder:
        SERVED_ENV["XDG_RUNTIME_DIR"] = str(Path(folder) / "runtime")
        (Path(folder) / "runtime").mkdir(mode=0o700)
        assert "serving at" in _serve("--idle-timeout", "900")
        try:
            for row in ROWS:  # the loops compiled and cached, the folders claimed: a warm start
                _seconds(row, Path(folder))
            yield Path(folder)
        finally:
            _serve("--stop")


@pytest.mark.parametrize("row", list(ROWS))
def test_cli_row(benchmark: Any, out: Path, row: str) -> None:
    benchmark.group = "ltvff commands, warm cache"
    benchmark.pedantic(lambda: _seconds(row, out), rounds=3)


def test_report_cli_speed(
    request: pytest.FixtureRequest, out: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The fastest of ROUNDS of each row, its ratio to the floor and its target, into results/."""
    times: dict[str, list[float]] = {row: [] for row in ROWS}
    for _ in range(ROUNDS):
        for row in ROWS:
            times[row].append(_seconds(row, out))
    served = _served_count()
    assert served >= 3 * (ROUNDS + 1), f"the served rows ran in their own processes ({served})"
    floor = min(times["floor"])
    numbers: dict[str, Any] = {"rounds": ROUNDS, "floor_s": floor}
    for row, (_, target) in ROWS.items():
        if row == "floor":
            continue
        best = min(times[row])
        numbers[row] = {"s": best, "slowest_s": max(times[row]), "ratio_to_floor": best / floor}
        if target is not None:
            numbers[row] |= {"target_s": target, "meets_target": best <= target}
    write_json(request.config.rootpath / RESULTS, numbers)
    with capsys.disabled():
        print("\nltvff commands, warm cache:", json.dumps(numbers))
