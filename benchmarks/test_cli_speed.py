"""The command line as a user waits for it: `ltvff run` of the paper scenario (figures and
recording), `ltvff run --no-rerun` and `ltvff compare` (8 variants), each a subprocess of the
console script on a warm cache without a server (LTVFF_SERVER=0: a script's, or a terminal's
first command), against the floor of every Python command here: `python -c "import numpy"`;
the same three as the next commands at a terminal are, served by the warm server that the
console started after a first one there (benchmarks/served.py, its own runtime folder); and
for reference `ltvff run` with its figures and recording made in its own process (no forks).
The same run repeated finds all its figures drawn before (ltvff.figure_cache); the rows of a
new design set a feedforward damping never run before, so that error.png is drawn each time
(bode.png and the trajectory's figures are the same, and copied), as when a user tunes it.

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
import time
from pathlib import Path
from typing import Any

import pytest

from benchmarks.served import CONSOLE, served_count, served_environment, warm_server
from ltvff.metrics import write_json

RESULTS = "benchmarks/results/cli_speed.json"

ROUNDS = 5
LTVFF = CONSOLE  # the console script, run with LTVFF_SERVER=0: no server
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
    "run_new_design": ((*LTVFF, "run", "--force", "--out"), 1.5),
    "run_no_rerun_new_design": ((*LTVFF, "run", "--no-rerun", "--force", "--out"), 1.2),
    "compare": ((*LTVFF, "compare", "--force", "--out"), 2.0),
    "run_in_one_process": ((*ONE_PROCESS, "run", "--force", "--out"), None),
    "run_served": ((*CONSOLE, "run", "--force", "--out"), 1.5),
    "run_no_rerun_served": ((*CONSOLE, "run", "--no-rerun", "--force", "--out"), 1.2),
    "compare_served": ((*CONSOLE, "compare", "--force", "--out"), 2.0),
}


def new_damping() -> float:
    """The paper's feedforward damping 0.15, changed in its 6th digit or below by the clock's
    microseconds: a design no run has had (the figure cache has not seen its error.png)."""
    return 0.15 + 1e-13 * (time.time_ns() // 1000 % 10**8)


def _command(row: str, out: Path) -> list[str]:
    """The row's command; a new design's with a feedforward damping never run before."""
    command, _ = ROWS[row]
    if row == "floor":
        return list(command)
    new = ["--set", f"blocks.ff.zeta_s={new_damping()}"] if "new_design" in row else []
    return [*command, str(out / row), *new]


def _seconds(row: str, out: Path) -> float:
    """Wall time of one subprocess of the row (its output discarded, its exit code checked)."""
    env = served_environment() if row.endswith("_served") else {**os.environ, "LTVFF_SERVER": "0"}
    started = time.perf_counter()
    subprocess.run(_command(row, out), check=True, capture_output=True, env=env)
    return time.perf_counter() - started


@pytest.fixture(scope="module")
def out() -> Any:
    with warm_server("ltvff-cli-bench-") as folder:
        for row in ROWS:  # the loops compiled and cached, the folders claimed: a warm start
            _seconds(row, folder)
        yield folder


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
    served = served_count()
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
