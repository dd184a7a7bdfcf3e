"""`ltvff serve`: a command run by the warm server behaves as the same command run by a fresh
process (the same bytes on stdout and stderr, exit code and files); the server is not used
where it would not (a file it loaded changed, another environment, LTVFF_SERVER=0, a folder
others could use); Ctrl-C reaches the command, and a client killed takes its command along.
Every server runs in a runtime folder of its own and is stopped (killed if need be) after."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from ltvff.commands.common import EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_OK
from ltvff.server_snapshot import changed_file, comparable_environment, record, signature

from .server_harness import TIMEOUT_S, Served, wait_until

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux only")

TIMINGS = re.compile(rb"build [0-9.]+ s, compile [0-9.]+ s, run [0-9.]+ s \([0-9]+ ns/sample\)")
RUNS = 4000  # a sweep of several seconds
SWEEP = (
    "sweep",
    "--grid",
    f"blocks.ff.omega_s=1500:3500:{RUNS}",
    "--workers",
    "2",
    "--out",
    "sweep",
)


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    served = Served(tmp_path_factory.mktemp("work"))
    served.start()
    yield served
    served.close()


def _alone(server: Served, *args: str, cwd: Path) -> subprocess.CompletedProcess[bytes]:
    return server.ltvff(*args, cwd=cwd, env={"LTVFF_SERVER": "0"})


def _served(server: Served, *args: str, cwd: Path) -> subprocess.CompletedProcess[bytes]:
    """The command through the server, which must have run it (one more served)."""
    before = server.served()
    done = server.ltvff(*args, cwd=cwd)
    assert server.served() == before + 1
    return done


def _folders(tmp_path: Path) -> tuple[Path, Path]:
    alone, served = tmp_path / "alone", tmp_path / "served"
    alone.mkdir()
    served.mkdir()
    return alone, served


def test_a_run_through_the_server_is_that_of_a_fresh_process(server, tmp_path) -> None:
    alone, served = _folders(tmp_path)
    _alone(server, "run", "--no-rerun", "--out", "warm", cwd=alone)  # the compile cache warm
    fresh = _alone(server, "run", "--no-rerun", "--out", "out", cwd=alone)
    warm = _served(server, "run", "--no-rerun", "--out", "out", cwd=served)
    assert (warm.returncode, warm.stderr) == (fresh.returncode, fresh.stderr) == (EXIT_OK, b"")
    assert TIMINGS.sub(b"", warm.stdout) == TIMINGS.sub(b"", fresh.stdout)
    assert b"scan_max_abs_e = " in warm.stdout and b"wrote out/results.npz" in warm.stdout
    metrics = [json.loads((folder / "out/metrics.json").read_text()) for folder in (alone, served)]
    for found in metrics:
        found.pop("timing")
    assert metrics[0] == metrics[1]
    with np.load(alone / "out/results.npz") as a, np.load(served / "out/results.npz") as b:
        assert sorted(a.files) == sorted(b.files)
        for name in a.files:
            if name != "__meta__":  # the timing is in it
                assert np.array_equal(a[name], b[name], equal_nan=True), name
    figures = sorted(p.name for p in (served / "out").glob("*.png"))
    assert figures == sorted(p.name for p in (alone / "out").glob("*.png")) and figures
    for name in figures:  # drawn from the server's figures made ahead: the same pixels, bytes
        assert (served / "out" / name).read_bytes() == (alone / "out" / name).read_bytes(), name


def test_an_error_and_a_listing_are_those_of_a_fresh_process(server, tmp_path) -> None:
    alone, served = _folders(tmp_path)
    bad = ("check", "--set", "blocks.ff.zeta_s=abc")
    fresh, warm = _alone(server, *bad, cwd=alone), _served(server, *bad, cwd=served)
    message = b"ltvff: error: blocks.ff.zeta_s: must be a number or array of numbers, got 'abc'\n"
    assert (warm.returncode, warm.stdout, warm.stderr) == (EXIT_BAD_INPUT, b"", message)
    assert (fresh.returncode, fresh.stdout, fresh.stderr) == (EXIT_BAD_INPUT, b"", message)
    fresh, warm = _alone(server, "blocks", cwd=alone), _served(server, "blocks", cwd=served)
    assert (warm.returncode, warm.stdout, warm.stderr) == (fresh.returncode, fresh.stdout, b"")
    assert b"\nmodal_beam: " in warm.stdout and warm.returncode == EXIT_OK
    usage = _served(server, "run", "--no-such-option", cwd=served)  # argparse's SystemExit
    assert usage.returncode == 2 and b"unrecognized arguments: --no-such-option" in usage.stderr
    assert usage.stderr == _alone(server, "run", "--no-such-option", cwd=alone).stderr


def test_not_used_with_another_environment_or_when_told_not_to(server, tmp_path) -> None:
    alone, served = _folders(tmp_path)
    before = server.served()
    limited = {"LTVFF_MEMORY_LIMIT": "1K"}  # too small for the paper diagram: refused
    fresh = server.ltvff("check", cwd=alone, env={**limited, "LTVFF_SERVER": "0"})
    other = server.ltvff("check", cwd=served, env=limited)
    assert (other.returncode, other.stdout, other.stderr) == (
        fresh.returncode,
        fresh.stdout,
        fresh.stderr,
    )
    assert fresh.returncode == EXIT_BAD_INPUT and b"1 KiB" in fresh.stderr
    assert _alone(server, "blocks", cwd=served).returncode == EXIT_OK
    assert server.served() == before  # neither was sent to it, and it still runs
    status = server.ltvff("serve", "--status", env=limited)
    assert b"not used here: its environment differs" in status.stdout


def _wait_for_runs(folder: Path, process: subprocess.Popen[bytes], n: int) -> None:
    journal = folder / "sweep" / "runs.jsonl"

    def started() -> bool:
        assert process.poll() is None, process.communicate()
        return journal.exists() and journal.read_text().count("\n") >= n

    wait_until(started, TIMEOUT_S, f"{n} runs of the sweep")


def test_ctrl_c_interrupts_the_command(server, tmp_path) -> None:
    before = server.served()
    client = server.popen(*SWEEP, cwd=tmp_path)
    try:
        _wait_for_runs(tmp_path, client, 3)
        os.killpg(client.pid, signal.SIGINT)  # what Ctrl-C sends to the terminal's group
        _, err = client.communicate(timeout=TIMEOUT_S)
    finally:
        client.kill()
    assert client.returncode == EXIT_INTERRUPTED
    assert err.endswith(b"ltvff: interrupted\n") and b"sweep interrupted" in err
    assert b"Traceback" not in err
    assert server.served() == before + 1


def test_a_command_killed_is_reported_as_the_shell_would(server, tmp_path) -> None:
    client = server.popen(*SWEEP, cwd=tmp_path)
    try:
        _wait_for_runs(tmp_path, client, 3)
        facts = server.facts()
        assert facts is not None and len(facts["running"]) == 1
        os.kill(facts["running"][0], signal.SIGKILL)
        client.communicate(timeout=TIMEOUT_S)
    finally:
        client.kill()
    assert client.returncode == 128 + signal.SIGKILL


def test_a_killed_client_takes_its_command_along(server, tmp_path) -> None:
    client = server.popen(*SWEEP, cwd=tmp_path)
    try:
        _wait_for_runs(tmp_path, client, 3)
        facts = server.facts()
        assert facts is not None and len(facts["running"]) == 1
        os.killpg(client.pid, signal.SIGKILL)  # the terminal closed at once
        client.communicate(timeout=TIMEOUT_S)
    finally:
        client.kill()
    command = facts["running"][0]
    assert server.wait_gone(command, 5)
    wait_until(lambda: server.facts()["running"] == [], 5, "the command reaped")
    journal = tmp_path / "sweep" / "runs.jsonl"
    rows = journal.read_text().count("\n")
    assert rows < RUNS
    time.sleep(1.0)
    assert journal.read_text().count("\n") == rows  # no worker writes on alone


def test_a_changed_file_makes_the_server_stale(tmp_path) -> None:
    """A module the server loaded (of a package on PYTHONPATH) touched: the console runs the
    command itself, and tells the server, which stops."""
    package = tmp_path / "site" / "probe_package"
    package.mkdir(parents=True)
    (package / "__init__.py").write_text("")
    probe = package / "probe.py"
    probe.write_text("LOADED = True\n")
    script = "import ltvff.console\nimport probe_package.probe\nltvff.console.console()\n"
    path = os.pathsep.join(filter(None, [str(tmp_path / "site"), os.environ.get("PYTHONPATH")]))
    served = Served(tmp_path, script, env={"PYTHONPATH": path})
    try:
        served.start()
        warm = served.ltvff("blocks", "pid")
        assert warm.returncode == EXIT_OK and served.served() == 1
        os.utime(probe, ns=(probe.stat().st_atime_ns, probe.stat().st_mtime_ns + 10**9))
        status = served.ltvff("serve", "--status").stdout.decode()
        assert f"not used here: {probe} changed since it started" in status
        fresh = served.ltvff("blocks", "pid")
        assert (fresh.returncode, fresh.stdout, fresh.stderr) == (
            warm.returncode,
            warm.stdout,
            warm.stderr,
        )
        assert served.pid is not None and served.wait_gone(served.pid, 10)
    finally:
        served.close()


def test_an_unsafe_folder_is_refused(tmp_path) -> None:
    served = Served(tmp_path)
    try:
        folder = served.runtime / "ltvff"
        folder.mkdir(mode=0o755)
        folder.chmod(0o755)
        for args in (("serve",), ("serve", "--status")):
            done = served.ltvff(*args)
            assert done.returncode == EXIT_BAD_INPUT
            assert done.stderr.decode() == (
                f"ltvff: error: the server folder {folder} has mode 755, not 700, so others "
                f"could use it: chmod 700 {folder}\n"
            )
        assert list(folder.iterdir()) == []  # no server started
        assert served.ltvff("blocks", "pid").returncode == EXIT_OK  # run by the console
    finally:
        served.close()


def test_in_the_foreground_until_terminated(tmp_path) -> None:
    served = Served(tmp_path)
    server = subprocess.Popen(
        served.command("serve", "--foreground", "--idle-timeout", "60"),
        cwd=tmp_path,
        env=served.env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        assert server.stdout is not None
        ready = server.stdout.readline().decode()
        assert ready.startswith(f"ltvff: serving at {served.files.socket} (pid {server.pid})")
        assert served.ltvff("blocks", "pid").returncode == EXIT_OK and served.served() == 1
        server.terminate()
        _, err = server.communicate(timeout=30)
        assert (server.returncode, err) == (EXIT_OK, b"")
        assert not Path(served.files.socket).exists() and not Path(served.files.state).exists()
    finally:
        server.kill()
        served.close()


def test_status_and_stop(tmp_path) -> None:
    served = Served(tmp_path)
    try:
        line = served.start(idle_s=30)
        assert line.startswith(f"ltvff: serving at {served.files.socket} (pid {served.pid})")
        assert "stops after 30 s without a command" in line
        status = served.ltvff("serve", "--status").stdout.decode()
        assert f"server pid {served.pid} at {served.files.socket}" in status
        assert "0 commands served (0 running), stops after 30 s idle" in status
        assert served.ltvff("serve").stdout.decode().startswith("ltvff: a server of this")
        stopped = served.ltvff("serve", "--stop").stdout.decode()
        assert stopped == f"ltvff: stopped the server (pid {served.pid})\n"
        assert served.pid is not None and served.wait_gone(served.pid, 1)
        assert (
            served.ltvff("serve", "--status").stdout
            == b"ltvff: no server runs for this environment\n"
        )
        assert not Path(served.files.socket).exists() and not Path(served.files.state).exists()
    finally:
        served.close()


def test_the_console_imports_only_the_standard_library_to_decide(tmp_path) -> None:
    probe = (
        "import sys\nstarted = set(sys.modules)\nfrom ltvff.console import served\n"
        "assert served(['blocks']) is None\n"  # no server in an empty runtime folder
        "print(sorted(m for m in set(sys.modules) - started\n"
        "    if m.split('.')[0] not in sys.stdlib_module_names))\n"
    )
    env = {**os.environ, "XDG_RUNTIME_DIR": str(tmp_path)}
    env.pop("LTVFF_SERVER", None)  # (the suite's: no server)
    done = subprocess.run(
        [sys.executable, "-c", probe], env=env, capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout == "['ltvff', 'ltvff.console', 'ltvff.server_files']\n"


def test_a_snapshot_sees_a_file_touched_or_replaced(tmp_path) -> None:
    module = tmp_path / "module.py"
    module.write_text("x = 1\n")
    start = {"path": [], "environment": {}}
    snapshot = record(start, [str(module), str(tmp_path / "absent")])
    assert changed_file(snapshot) is None
    assert dict(snapshot["files"])[str(tmp_path / "absent")] is None
    os.utime(module, ns=(0, module.stat().st_mtime_ns + 1))
    assert changed_file(snapshot) == str(module)
    snapshot = record(start, [str(module)])
    replacement = tmp_path / "replacement.py"
    replacement.write_text("x = 2\n")  # the same size, put in its place
    os.replace(replacement, module)
    assert changed_file(snapshot) == str(module)
    (tmp_path / "absent").write_text("")
    assert signature(str(tmp_path / "absent")) is not None


def test_the_shells_bookkeeping_is_not_compared() -> None:
    environ = {"PWD": "/a", "OLDPWD": "/b", "_": "/bin/x", "SHLVL": "3", "HOME": "/h"}
    assert comparable_environment(environ) == {"HOME": "/h"}
    assert comparable_environment({**environ, "LTVFF_MEMORY_LIMIT": "1G"}) != {"HOME": "/h"}


def _warm_up_in_a_fresh_process(code: str, **env: str) -> subprocess.CompletedProcess[str]:
    """`code` run by a fresh Python, in this environment less JE_ARROW_MALLOC_CONF, plus `env`."""
    environment = {k: v for k, v in os.environ.items() if k != "JE_ARROW_MALLOC_CONF"} | env
    return subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
        env=environment,
    )


def test_the_warm_up_makes_the_figures_ahead_for_every_command() -> None:
    """Each command's drawer is forked with the empty figures its drawings start from (made
    once by the server) and with matplotlib warmed: it makes and warms none again."""
    done = _warm_up_in_a_fresh_process(
        "import os, sys\n"
        "from ltvff import figure_panels, figures, server_warm\n"
        "server_warm.warm_up()\n"
        "print(figure_panels.missing_ahead(), figures.warmed_up())\n"
        "print('pandas' in sys.modules, 'pyarrow.parquet' in sys.modules)\n"
        "names = {open(f'/proc/self/task/{t}/comm').read().strip()"
        " for t in os.listdir('/proc/self/task')}\n"
        "print(sorted(names), os.environ.get('JE_ARROW_MALLOC_CONF'))\n"
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["[]", "True", "True", "True", "['python']", "None"]


def test_pyarrow_and_pandas_are_loaded_without_a_thread_that_forks_badly() -> None:
    """pyarrow's jemalloc starts a background thread when loaded, which a server that forks may
    not have: loaded with it off (the environment as it was), or, where the user sets jemalloc's
    settings, not loaded; a warm-up that leaves such a thread is refused."""
    done = _warm_up_in_a_fresh_process(
        "from ltvff import server_warm; import sys\n"
        "server_warm.warm_up(); print('pandas' in sys.modules)\n",
        JE_ARROW_MALLOC_CONF="narenas:2",
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["False"]
    done = _warm_up_in_a_fresh_process(
        "import pyarrow; pyarrow.array([0.0])\n"
        "from ltvff import server_warm\n"
        "try:\n    server_warm.warm_up()\nexcept server_warm.WarmUpError as exc:\n    print(exc)\n"
    )
    assert "started a thread" in done.stdout, done.stderr
