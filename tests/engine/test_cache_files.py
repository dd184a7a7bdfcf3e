"""The cache folder: damaged files are repaired, an unwritable folder runs uncached, and a folder
other users can write to is refused (numba's cache files are pickles: loading one runs code)."""

from __future__ import annotations

import errno
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numba.core.caching
import numpy as np
import pytest

from blocks import Diagram, LtvffError, loop_cache
from blocks.loop_cache import CACHE_ENV, CacheWarning
from ltvff.cli import main

Ts = 0.01

SPEC = """
connect = ["r.y -> g.u"]

[sim]
Ts = 0.01
t_end = 0.05

[blocks.r]
type = "ramp"

[blocks.g]
type = "gain"
gain = 3.0
"""


def ramp_times_three() -> Diagram:
    d = Diagram("ramp_times_three")
    d.add("r", "ramp", slope=1.0)
    d.add("g", "gain", gain=3.0)
    d.connect("r.y", "g.u")
    return d


@pytest.fixture(autouse=True)
def new_process(monkeypatch):
    """Each test sees the disk as a new process would: no loop loaded, no warning given yet."""
    monkeypatch.setattr(loop_cache, "_LOADED", {})
    monkeypatch.setattr(loop_cache, "_WARNED", set())


def build_and_check():
    """Build the ramp times three, check what it computes, and return the system."""
    loop_cache._LOADED.clear()
    system = ramp_times_three().build(Ts)
    np.testing.assert_allclose(system.run(samples=5)["g.y"], 3.0 * np.arange(5) * Ts)
    return system


def hits_and_misses(system) -> tuple[int, int]:
    stats = system.loop.stats
    return sum(stats.cache_hits.values()), sum(stats.cache_misses.values())


def cache_warnings(record) -> list[str]:
    return [str(w.message) for w in record if issubclass(w.category, CacheWarning)]


def files_in(folder: Path) -> dict[Path, bytes]:
    return {path: path.read_bytes() for path in folder.rglob("*") if path.is_file()}


@pytest.fixture(scope="module")
def filled_cache(tmp_path_factory):
    """A cache folder holding the compiled loop, and its files' good bytes."""
    folder = tmp_path_factory.mktemp("cache") / "ltvff"
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv(CACHE_ENV, str(folder))
        patch.setattr(loop_cache, "_LOADED", {})
        build_and_check()
        yield folder, files_in(folder)


DAMAGES = {
    "empty": lambda data: b"",
    "truncated": lambda data: data[: len(data) // 2],
    "garbage": lambda data: b"\x80\x04\xff garbage \x00" * 64,
}


@pytest.mark.parametrize("damage", DAMAGES)
@pytest.mark.parametrize("suffix", [".py", ".nbi", ".nbc"])
def test_a_damaged_file_warns_once_recompiles_and_is_replaced(
    filled_cache, monkeypatch, suffix, damage
):
    folder, good = filled_cache
    monkeypatch.setenv(CACHE_ENV, str(folder))
    for path, data in good.items():
        path.write_bytes(data)
    (target,) = [p for p in good if p.suffix == suffix and p.name.startswith("ltvff_loop")]
    target.write_bytes(DAMAGES[damage](good[target]))
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        build_and_check()
    (message,) = cache_warnings(record)
    assert message.startswith("ltvff cache: ") and target.name.split(".")[0] in message
    with warnings.catch_warnings():
        warnings.simplefilter("error", CacheWarning)
        assert hits_and_misses(build_and_check()) == (1, 0)  # repaired for the next process


def test_a_folder_that_cannot_be_created_runs_uncached_with_one_warning(tmp_path, monkeypatch):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    monkeypatch.setenv(CACHE_ENV, str(blocker / "cache"))
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        build_and_check()
        build_and_check()  # the same cause again: no second warning
    (message,) = cache_warnings(record)
    assert "cannot create" in message and "without the disk cache" in message


def test_a_read_only_folder_runs_uncached_and_writes_nothing(tmp_path, monkeypatch):
    """Root can write anywhere, so the read-only folder is what os.access says of it."""
    folder = tmp_path / "cache"
    folder.mkdir(mode=0o700)
    real_access = os.access
    monkeypatch.setattr(
        os, "access", lambda path, mode: Path(path) != folder and real_access(path, mode)
    )
    monkeypatch.setenv(CACHE_ENV, str(folder))
    with pytest.warns(CacheWarning, match="cannot write to"):
        system = build_and_check()
    assert hits_and_misses(system) == (0, 1) and list(folder.iterdir()) == []


def no_space(*args, **kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def test_a_full_disk_for_the_loop_source_runs_uncached(tmp_path, monkeypatch):
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    monkeypatch.setattr(loop_cache, "write_text_atomic", no_space)
    with pytest.warns(CacheWarning, match="No space left on device"):
        build_and_check()
    assert not list((tmp_path / "cache").glob("*.py"))


def test_a_full_disk_for_numbas_files_warns_and_the_next_process_caches(tmp_path, monkeypatch):
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    with monkeypatch.context() as full:
        full.setattr(numba.core.caching.IndexDataCacheFile, "_save_index", no_space)
        with pytest.warns(CacheWarning, match="No space left on device"):
            build_and_check()
    assert hits_and_misses(build_and_check()) == (0, 1)  # nothing was cached; now it is
    assert hits_and_misses(build_and_check()) == (1, 0)


def test_numba_finding_no_writable_cache_place_runs_uncached(tmp_path, monkeypatch):
    """numba would fall back to its own user-wide folder, which ltvff does not check."""
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    monkeypatch.setattr(numba.core.caching.InTreeCacheLocator, "ensure_cache_path", no_space)
    with pytest.warns(CacheWarning, match="no place for numba's cache"):
        system = build_and_check()
    assert hits_and_misses(system) == (0, 1)
    assert not list((tmp_path / "cache" / "__pycache__").iterdir())


def test_a_new_cache_folder_is_created_owner_only(tmp_path, monkeypatch):
    folder = tmp_path / "new" / "cache"
    monkeypatch.setenv(CACHE_ENV, str(folder))
    build_and_check()
    assert folder.stat().st_mode & 0o777 == 0o700
    assert (folder / "__pycache__").stat().st_mode & 0o777 == 0o700


@pytest.mark.parametrize("inner", ["", "__pycache__"])
def test_a_folder_others_can_write_to_is_refused(tmp_path, monkeypatch, inner):
    folder = tmp_path / "cache"
    (folder / "__pycache__").mkdir(mode=0o700, parents=True)
    (folder / inner).chmod(0o775)
    monkeypatch.setenv(CACHE_ENV, str(folder))
    with pytest.raises(LtvffError, match=r"writable by others.*chmod go-w") as info:
        ramp_times_three().build(Ts)
    assert info.value.key == CACHE_ENV and str(folder / inner) in info.value.message


@pytest.mark.skipif(os.getuid() != 0, reason="making a folder another user's needs root")
def test_a_folder_another_user_owns_is_refused(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    folder.mkdir(mode=0o700)
    os.chown(folder, 1, -1)
    monkeypatch.setenv(CACHE_ENV, str(folder))
    with pytest.raises(LtvffError, match="belongs to another user") as info:
        ramp_times_three().build(Ts)
    assert info.value.key == CACHE_ENV


def test_the_cli_refuses_a_shared_folder_in_one_line(tmp_path, monkeypatch, capsys):
    folder = tmp_path / "cache"
    folder.mkdir()
    folder.chmod(0o777)
    (tmp_path / "spec.toml").write_text(SPEC)
    monkeypatch.setenv(CACHE_ENV, str(folder))
    code = main(["run", str(tmp_path / "spec.toml"), "--out", str(tmp_path / "out"), "--no-rerun"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert err.startswith(f"ltvff: error: {CACHE_ENV}: the cache folder {folder} is writable")


def test_check_never_writes_the_cache(tmp_path, monkeypatch, capsys):
    (tmp_path / "spec.toml").write_text(SPEC)
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    assert main(["check", str(tmp_path / "spec.toml")]) == 0
    assert not (tmp_path / "cache").exists()


BUILD_IN_A_NEW_PROCESS = """
from tests.engine.test_cache_files import build_and_check
build_and_check()
"""


def build_in_a_new_process(folder: Path) -> str:
    """Build and check the ramp times three in a fresh interpreter; its stderr."""
    root = Path(__file__).resolve().parents[2]
    done = subprocess.run(
        [sys.executable, "-W", "always", "-c", BUILD_IN_A_NEW_PROCESS],
        capture_output=True,
        text=True,
        cwd=root,
        env={**os.environ, "PYTHONPATH": str(root), CACHE_ENV: str(folder)},
    )
    assert done.returncode == 0, done.stderr
    return done.stderr


def test_a_damaged_kernel_file_warns_recompiles_and_is_replaced(tmp_path):
    """A new process compiling a loop reads its kernels' files (this one compiled them)."""
    folder = tmp_path / "cache"
    build_in_a_new_process(folder)
    (index,) = (folder / "kernels").glob("*Gain.output*.nbi")
    index.write_bytes(b"\x80\x04\xff garbage \x00" * 64)
    for loop_file in folder.rglob("ltvff_loop_*"):
        loop_file.unlink()
    err = build_in_a_new_process(folder)
    assert "ltvff cache: damaged numba cache" in err and index.name.split(".nbi")[0] in err
    for loop_file in folder.rglob("ltvff_loop_*"):
        loop_file.unlink()
    assert "ltvff cache" not in build_in_a_new_process(folder)


def test_the_cli_says_when_it_compiles_and_not_when_it_loads(tmp_path, monkeypatch, capsys):
    (tmp_path / "spec.toml").write_text(SPEC)
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    monkeypatch.setattr(loop_cache, "compile_notice", loop_cache.print_notice)

    def run(out: str) -> str:
        args = ["run", str(tmp_path / "spec.toml"), "--out", str(tmp_path / out), "--no-rerun"]
        assert main(args) == 0
        return capsys.readouterr().err

    assert run("first") == (
        f"ltvff: compiling the loop of diagram 'spec' (2 blocks); cached in {tmp_path / 'cache'} "
        "for the next runs\n"
    )
    loop_cache._LOADED.clear()  # as a new process: the loop is on disk
    assert run("second") == ""
