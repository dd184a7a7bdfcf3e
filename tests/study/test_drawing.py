"""The work a job hands to other processes: figures drawn by a Drawer's worker exactly as in
the job's process, errors raised in the job, a recording made in a forked process, and a job
process that never imports matplotlib or rerun (nor scipy.signal when no block needs it)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np
import pytest

from blocks import Diagram, LtvffError, System
from ltvff.bode import bode_response
from ltvff.drawing import Drawer, FigureTask
from ltvff.forked_logger import LoggerProcess
from plants.modes_blocks import ModalBeam

T = np.linspace(0.0, 0.3, 3001)
SCAN = (0.1, 0.2)


def _tasks(out: Path) -> list[FigureTask]:
    error = 1e-9 * np.sin(40 * T)
    reference = np.column_stack([np.sin(k + T) for k in range(5)])
    bode = bode_response(ModalBeam(n_modes=3), (0.0, 0.2), 1e-4)
    return [
        FigureTask(
            "tracking_error", (T, {"run": error}, SCAN, "Tracking error", "e"), out / "a.png"
        ),
        FigureTask("setpoint", (T, reference, SCAN, "setpoint"), out / "b.png"),
        FigureTask("bode", (bode, "plant"), out / "c.png"),
    ]


def draw_here_and_in_workers(folder: Path) -> None:
    """Draw the tasks in this process and in two forked workers (which this process must be
    able to fork: a fresh one); the files must be the same."""
    here, there = folder / "here", folder / "there"
    here.mkdir()
    there.mkdir()
    with Drawer(processes=0) as drawer:
        assert drawer.draw(_tasks(here)) == [task.path for task in _tasks(here)]
    with Drawer(processes=2) as drawer:
        assert drawer._worker is not None, "a fresh process must fork its drawing workers"
        assert drawer.draw(_tasks(there)) == [task.path for task in _tasks(there)]
    for name in ("a.png", "b.png", "c.png"):
        assert (here / name).read_bytes() == (there / name).read_bytes(), name


def count_made_ahead(folder: Path) -> None:
    """Print how many figures the worker of Drawer(ahead=True), then of Drawer(ahead=False),
    makes ahead before its first drawing (a fresh process, which may fork)."""
    from ltvff import figure_panels

    log = folder / "made"

    make_ahead = figure_panels.make_ahead

    def made(panels: figure_panels.Panels, asked: Callable[[], bool]) -> None:  # the worker's
        make_ahead(panels, asked)
        with open(log, "a") as file:
            file.write("made\n")

    figure_panels.make_ahead = made  # type: ignore[assignment]
    for ahead in (True, False):
        log.write_text("")
        with Drawer(processes=1, ahead=ahead) as drawer:
            assert drawer._worker is not None, "a fresh process must fork its drawing worker"
            deadline = time.monotonic() + 30.0
            while ahead and len(log.read_text().split()) < len(figure_panels.AHEAD):
                assert time.monotonic() < deadline, "the worker made no figure ahead"
                time.sleep(0.05)
            drawer.draw(_tasks(folder)[:1])
        print(len(log.read_text().split()))


def test_a_drawer_for_figures_of_no_panels_makes_none_ahead(tmp_path: Path) -> None:
    """A sweep's figure is none of figure_panels.AHEAD: its drawer makes none ahead, which
    would only take a core from the runs."""
    done = _in_a_fresh_process(
        "from pathlib import Path; from tests.study.test_drawing import count_made_ahead; "
        f"count_made_ahead(Path({str(tmp_path)!r}))"
    )
    from ltvff.figure_panels import AHEAD

    assert done.split() == [str(len(AHEAD)), "0"]


def _in_a_fresh_process(code: str, env: dict[str, str] | None = None) -> str:
    """What `code` prints, run by a fresh Python in the project (this test process may have
    started threads, rerun's among them, that keep it from forking)."""
    done = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
        cwd=Path(__file__).parents[2],
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_workers_draw_the_figures_this_process_draws(tmp_path: Path) -> None:
    _in_a_fresh_process(
        "from pathlib import Path; from tests.study.test_drawing import draw_here_and_in_workers; "
        f"draw_here_and_in_workers(Path({str(tmp_path)!r}))",
        env={"LTVFF_FIGURE_CACHE": "0"},  # each drawn (not copied from the figures kept)
    )


FORK_SAFETY = """
import threading, time
import numba, numpy, scipy.linalg
from ltvff import forking
numpy.linalg.solve(numpy.eye(300) + 1.0, numpy.ones(300))  # numpy's BLAS pool started
scipy.linalg.solve(numpy.eye(300) + 1.0, numpy.ones(300))  # and scipy's
print(forking.fork_safe())
thread = threading.Thread(target=time.sleep, args=(0.3,))
thread.start()
print(forking.fork_safe())
thread.join()
print(forking.fork_safe())
@numba.njit(parallel=True)
def total(a):
    s = 0.0
    for i in numba.prange(a.size):
        s += a[i]
    return s
total(numpy.ones(10))
print(forking.fork_safe())
"""


def test_a_process_forks_only_without_threads_but_its_blas_pools() -> None:
    """Forked while another thread held a lock, a child would wait for it for ever."""
    assert _in_a_fresh_process(FORK_SAFETY).split() == ["True", "False", "True", "False"]
    rerun = "import rerun; from ltvff import forking; print(forking.fork_safe())"
    assert _in_a_fresh_process(rerun).split() == ["False"]
    fresh = "from ltvff import forking; print(forking.fork_safe())"
    assert _in_a_fresh_process(fresh, {"LTVFF_FORK_WORKERS": "0"}).split() == ["False"]
    assert _in_a_fresh_process(fresh, {"LTVFF_FORK_WORKERS": ""}).split() == ["True"]


CALL_FORKED = """
import os, threading
from ltvff import forking
marks = []
def mark():
    marks.append(os.getpid())
def fails():
    raise OSError(28, "No space left on device", "f.parquet")
def unpicklable():
    return lambda: 0
print(forking.call_forked(os.getpid, set_up=mark) != os.getpid(), marks)
try:
    forking.call_forked(fails, set_up=mark)
except OSError as exc:
    print(exc.errno, exc.filename)
try:
    forking.call_forked(unpicklable, set_up=mark)
except RuntimeError as exc:
    print("not sent back" in str(exc))
event = threading.Event()
thread = threading.Thread(target=event.wait)
thread.start()
print(forking.call_forked(os.getpid, set_up=mark) == os.getpid(), marks)
event.set()
"""


def test_a_call_forked_runs_in_a_child_set_up_there_and_raises_its_error() -> None:
    """Its result and error come back (an answer that does not pickle: an error saying what it
    was); set_up runs in the child only; a process that may not fork makes the call itself,
    without set_up."""
    lines = _in_a_fresh_process(CALL_FORKED, {"LTVFF_FORK_WORKERS": ""}).splitlines()
    assert lines == ["True []", "28 f.parquet", "True", "True []"]


@pytest.mark.parametrize("processes", [0, 2])
def test_a_figure_that_cannot_be_written_is_an_error_naming_it(
    tmp_path: Path, processes: int
) -> None:
    taken = tmp_path / "b.png"
    taken.mkdir()  # a folder where a figure goes
    with Drawer(processes) as drawer, pytest.raises(OSError) as info:
        drawer.draw(_tasks(tmp_path))
    assert info.value.filename == str(taken)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png", "b.png"]  # no temporary left


@pytest.mark.parametrize("processes", [0, 2])
def test_a_figure_that_fails_leaves_none_of_the_jobs_figures(
    tmp_path: Path, processes: int
) -> None:
    tasks = _tasks(tmp_path)
    tasks[1] = FigureTask("setpoint", (T, np.zeros((2, 5)), SCAN, "x"), tmp_path / "b.png")
    with Drawer(processes) as drawer, pytest.raises(ValueError):
        drawer.draw(tasks)  # 2 rows of values for 3001 times
    assert list(tmp_path.iterdir()) == []


class ChunkFile:
    """A logger that writes what it was handed to a JSON file, or fails where told."""

    def __init__(self, path: Path, fail: str | None = None) -> None:
        self.path, self.fail, self.seen = path, fail, {"samples": 0, "chunks": []}

    def start(self, system: System, samples: int) -> None:
        if self.fail == "start":
            raise LtvffError("refused at start", "titles")
        self.seen["samples"] = samples
        self.seen["logged"] = list(system.logged)

    def chunk(self, t: np.ndarray, signals: dict[str, np.ndarray]) -> None:
        self.seen["chunks"].append([float(t[0]), len(t), float(signals["src.y"].sum())])

    def finish(self) -> None:
        self.path.write_text(json.dumps(self.seen))


@pytest.fixture(scope="module")
def sines() -> System:
    d = Diagram("sines")
    d.add("src", "sine", amplitude=1.0, frequency_hz=3.0)
    d.add("g", "gain", gain=2.0)
    d.connect("src.y", "g.u")
    return d.build(Ts=1e-3)


def _warm() -> None:
    """A warm-up that takes a while: chunks come before the logger is made."""
    time.sleep(0.5)


def test_a_logger_process_gets_the_system_and_every_chunk(sines: System, tmp_path: Path) -> None:
    forked, inline = tmp_path / "forked.json", tmp_path / "inline.json"
    with LoggerProcess(_warm) as process:
        logger = process.logger(partial(ChunkFile, forked))
        results = sines.run(samples=10_000, loggers=[logger, ChunkFile(inline)], progress=False)
        process.wait()
    assert results.samples == 10_000
    assert json.loads(forked.read_text()) == json.loads(inline.read_text())
    assert len(json.loads(forked.read_text())["chunks"]) == 3


@pytest.mark.parametrize("warm_up", [_warm, None])  # in a process, and in this one
def test_a_loggers_error_is_raised_by_wait(sines: System, tmp_path: Path, warm_up) -> None:
    with LoggerProcess(warm_up) as process, pytest.raises(LtvffError, match="at start") as info:
        logger = process.logger(partial(ChunkFile, tmp_path / "x.json", fail="start"))
        sines.run(samples=100, loggers=[logger], progress=False)
        process.wait()
    assert info.value.key == "titles"


def _modules_after(args: list[str]) -> set[str]:
    """The top modules a fresh process has imported after `ltvff ARGS` (its files written)."""
    script = (
        "import sys; from ltvff.cli import main; code = main(sys.argv[1:]); "
        "print(sorted(sys.modules)); sys.exit(code)"
    )
    done = subprocess.run(
        [sys.executable, "-c", script, *args], capture_output=True, text=True, check=True
    )
    return set(eval(done.stdout.splitlines()[-1]))


def test_a_run_leaves_matplotlib_and_rerun_to_other_processes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The forked workers make them (LTVFF_FORK_WORKERS unset)."""
    monkeypatch.delenv("LTVFF_FORK_WORKERS", raising=False)
    short = ["--set", "blocks.setpoint.distance=0.01", "--set", "sim.t_end=0.15"]
    modules = _modules_after(["run", *short, "--out", str(tmp_path)])
    assert not {m for m in modules if m.split(".")[0] in ("matplotlib", "rerun")}
    for name in ("recording.rrd", "error.png", "fig7_setpoint.png", "bode.png"):
        assert (tmp_path / name).stat().st_size > 0, name


def test_scipy_signal_is_imported_only_by_a_block_that_needs_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("LTVFF_FORK_WORKERS", raising=False)  # the figures' imports elsewhere
    spec = tmp_path / "sines.toml"
    spec.write_text(
        'connect = ["src.y -> g.u"]\n'
        '[sim]\nname = "sines"\nTs = 1e-3\nt_end = 0.1\nlog = ["g.y"]\n'
        '[blocks.src]\ntype = "sine"\n[blocks.g]\ntype = "gain"\ngain = 2.0\n'
    )
    modules = _modules_after(["run", str(spec), "--no-rerun", "--out", str(tmp_path / "out")])
    assert "scipy.signal" not in modules and "matplotlib" not in modules
    assert (tmp_path / "out" / "signals.png").stat().st_size > 0


def test_a_sweep_leaves_matplotlib_to_its_drawing_worker(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("LTVFF_FORK_WORKERS", raising=False)
    short = ["--set", "blocks.setpoint.distance=0.01", "--set", "sim.t_end=0.15"]
    grid = ["--grid", "blocks.ff.omega_s=1500:2500:3"]
    modules = _modules_after(["sweep", *grid, *short, "--out", str(tmp_path)])
    assert "matplotlib" not in modules
    assert (tmp_path / "sweep.png").stat().st_size > 0
