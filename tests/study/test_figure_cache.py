"""The figures kept (ltvff.figure_cache): a figure drawn again is copied, to the bytes a fresh
drawing gives; whatever decides its pixels (an argument, rcParams, the drawing's code) makes a
new key; a kept file that is no whole PNG is drawn again; the least recently used go beyond
KEPT; LTVFF_FIGURE_CACHE=0 keeps none."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import matplotlib as mpl
import numpy as np
import pytest

from blocks.loop_cache import CacheWarning
from ltvff import figure_cache
from ltvff.drawing import FigureTask

from .test_drawing import _in_a_fresh_process, _tasks

T = np.linspace(0.0, 0.3, 301)


def _error_task(path: Path, error: np.ndarray) -> FigureTask:
    return FigureTask("tracking_error", (T, {"run": error}, (0.1, 0.2), "e", "e"), path)


def draw_copy_and_fresh(folder: Path) -> None:
    """Draw the tasks three times by a Drawer's worker: with an empty cache, then with
    ltvff.figures.draw failing (so they must be copied), then with no cache; the files must
    be the same. Run by a fresh process (it forks the workers)."""
    from ltvff import figures
    from ltvff.drawing import Drawer

    drawn = {}
    for attempt in ("empty", "copied", "uncached"):
        out = folder / attempt
        out.mkdir()
        os.environ[figure_cache.CACHE_ENV] = "0" if attempt == "uncached" else str(folder / "kept")
        if attempt == "copied":
            original, figures.draw = figures.draw, None  # type: ignore[assignment]
        with Drawer(processes=2) as drawer:
            assert drawer._worker is not None, "a fresh process must fork its drawing workers"
            drawn[attempt] = [path.read_bytes() for path in drawer.draw(_tasks(out))]
        if attempt == "copied":
            figures.draw = original
        if attempt == "empty":
            assert len(list((folder / "kept").glob("*.png"))) == len(_tasks(out))
    assert drawn["copied"] == drawn["empty"] == drawn["uncached"]


def test_a_figure_drawn_again_is_copied_to_the_bytes_of_a_fresh_drawing(tmp_path) -> None:
    _in_a_fresh_process(
        "from pathlib import Path; from tests.study.test_figure_cache import "
        f"draw_copy_and_fresh; draw_copy_and_fresh(Path({str(tmp_path)!r}))"
    )


def test_what_decides_the_pixels_decides_the_key(tmp_path: Path) -> None:
    error = 1e-9 * np.sin(40 * T)
    environment = figure_cache.drawing_environment("ltvff.figures")

    def key_of(task: FigureTask) -> str:
        return figure_cache.key(environment, figure_cache.payload(task))

    same = key_of(_error_task(tmp_path / "a.png", error))
    assert key_of(_error_task(tmp_path / "elsewhere.png", error.copy())) == same  # not the file
    nudged = error.copy()
    nudged[100] = np.nextafter(nudged[100], 1.0)
    assert key_of(_error_task(tmp_path / "a.png", nudged)) != same
    with mpl.rc_context({"lines.linewidth": 2.5}):
        assert figure_cache.drawing_environment("ltvff.figures") != environment


def test_a_change_of_the_drawings_code_changes_the_key(tmp_path, monkeypatch) -> None:
    module = tmp_path / "my_figures.py"
    module.write_text(
        textwrap.dedent(
            """
            from ltvff.figures import DRAWINGS as OURS
            DRAWINGS = {"error": OURS["tracking_error"]}
            """
        )
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    before = figure_cache.drawing_environment("my_figures")
    figure_cache._code_and_fonts.cache_clear()  # as a new process does
    assert figure_cache.drawing_environment("my_figures") == before
    stat = module.stat()
    os.utime(module, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1000))
    figure_cache._code_and_fonts.cache_clear()
    assert figure_cache.drawing_environment("my_figures") != before


def test_a_kept_file_that_is_no_whole_png_is_not_copied(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv(figure_cache.CACHE_ENV, str(tmp_path / "kept"))
    drawn = tmp_path / "drawn.png"
    drawn.write_bytes(b"\x89PNG\r\n\x1a\n" + b"pixels" + figure_cache.PNG_END)
    figure_cache.keep("a" * 64, drawn)
    assert figure_cache.copy_kept("a" * 64, tmp_path / "copy.png")
    assert (tmp_path / "copy.png").read_bytes() == drawn.read_bytes()
    kept = tmp_path / "kept" / f"{'a' * 64}.png"
    kept.write_bytes(drawn.read_bytes()[:-3])  # cut short
    assert not figure_cache.copy_kept("a" * 64, tmp_path / "copy2.png")
    assert not figure_cache.copy_kept("b" * 64, tmp_path / "copy3.png")  # none kept


def test_beyond_kept_the_least_recently_used_go(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv(figure_cache.CACHE_ENV, str(tmp_path / "kept"))
    monkeypatch.setattr(figure_cache, "KEPT", 2)
    drawn = tmp_path / "drawn.png"
    drawn.write_bytes(b"png" + figure_cache.PNG_END)
    for i, name in enumerate("ab"):
        figure_cache.keep(name * 64, drawn)
        os.utime(tmp_path / "kept" / f"{name * 64}.png", ns=(i, i))  # a the oldest
    assert figure_cache.copy_kept("a" * 64, tmp_path / "used.png")  # now the most recent
    figure_cache.keep("c" * 64, drawn)
    kept = sorted(p.name[0] for p in (tmp_path / "kept").iterdir())
    assert kept == ["a", "c"]


@pytest.mark.parametrize("setting", ["0", "not-a-folder"])
def test_none_kept_when_told_or_when_it_cannot_be_written(tmp_path, monkeypatch, setting) -> None:
    (tmp_path / "not-a-folder").write_text("a file")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv(figure_cache.CACHE_ENV, setting)
    drawn = tmp_path / "drawn.png"
    drawn.write_bytes(b"png" + figure_cache.PNG_END)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        figure_cache.keep("a" * 64, drawn)  # no error: the figure is drawn, only not kept
    told = [str(w.message) for w in caught if issubclass(w.category, CacheWarning)]
    if setting == "0":
        assert told == []
    else:  # said, once per process
        assert len(told) == 1 and "cannot create" in told[0] and "none kept" in told[0], told
    assert not figure_cache.copy_kept("a" * 64, tmp_path / "copy.png")


def test_a_figure_folder_others_may_write_to_is_refused_before_the_run(tmp_path) -> None:
    """A figure found in the folder is copied as the user's: one another user could plant is
    refused, in one line naming the variable, before anything runs or is written."""
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    out = tmp_path / "out"
    done = subprocess.run(
        [sys.executable, "-m", "ltvff.cli", "run", "--no-rerun", "--out", str(out)],
        capture_output=True,
        text=True,
        env={**os.environ, figure_cache.CACHE_ENV: str(shared)},
        timeout=600,
    )
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "writable by others" in lines[0], done.stderr
    assert figure_cache.CACHE_ENV in lines[0] and "Traceback" not in done.stderr
    assert not out.exists() and list(shared.iterdir()) == []
