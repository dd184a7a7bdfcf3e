"""Every bad input ends in one line naming its culprit and exit 2, never a traceback: unreadable
specs and overrides, out-of-range integers, 'module:function' strings, names used in paths,
unreadable results, a full disk, and a viewer that is not there (after the files are written)."""

from __future__ import annotations

import errno
import os
import resource
import socket
import subprocess
import sys
import threading
from pathlib import Path

import numba
import numpy as np
import pytest

import blocks.spec
from blocks import BuildError, Diagram, LtvffError, Param, Results, Spec, load_spec, parse_spec
from blocks.block import MAX_RATE
from blocks.params import INTEGER_LIMIT
from ltvff.cli import EXIT_BAD_INPUT, EXIT_OK, main
from tests.study.rrd import read_rrd
from tests.study.test_recording import proxy, received_rows  # noqa: F401 (proxy: a fixture)

BASE = (
    'connect = ["src.y -> g.u"]\n'
    "[sim]\nTs = 1e-3\nt_end = 0.005\n"
    '[blocks.src]\ntype = "step"\n'
    '[blocks.g]\ntype = "gain"\ngain = 2.0\n'
)


@pytest.fixture
def base(tmp_path: Path) -> Path:
    """A two-block spec file (step -> gain)."""
    path = tmp_path / "base.toml"
    path.write_text(BASE)
    return path


def one_line_error(capsys: pytest.CaptureFixture[str], args: list[str], *named: str) -> str:
    """Run the command; it must exit 2 with one 'ltvff: error:' line containing `named`."""
    assert main(args) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ltvff: error: "), err
    for text in named:
        assert text in lines[0], (text, lines[0])
    return lines[0]


# --- reading specs and overrides ---------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "said"),
    [
        (b'[sim]\nTs = 1e-3\nname = "\xff"\n', "byte 0xff at offset 24 (line 3)"),
        (b"x = " + b"9" * 5000 + b"\n", "TOML integers are 64-bit"),
        (b"x = " + b"[" * 5000 + b"]" * 5000 + b"\n", "nested too deeply"),
        (b"x = 9223372036854775808\n", "the integer at x is beyond TOML's 64-bit integers"),
        (b"[sim\n", "not valid TOML"),
    ],
    ids=["utf8", "digits", "nesting", "int64", "syntax"],
)
def test_an_unreadable_spec_file_is_one_line_naming_the_file(tmp_path, capsys, text, said):
    path = tmp_path / "bad.toml"
    path.write_bytes(text)
    one_line_error(capsys, ["check", str(path)], f"error: {path}: ", said)


@pytest.mark.parametrize(
    ("value", "said"),
    [
        ("9" * 5000, "TOML integers are 64-bit"),
        ("[" * 5000 + "]" * 5000, "nested too deeply"),
        (str(2**64), "beyond TOML's 64-bit integers"),
        ("1\nother = 2", "must be one TOML value"),
    ],
    ids=["digits", "nesting", "int64", "two-values"],
)
def test_an_unreadable_override_is_one_line_naming_its_key(base, capsys, value, said):
    args = ["check", str(base), "--set", f"sim.t_end={value}"]
    one_line_error(capsys, args, "error: sim.t_end: ", said)


def test_an_override_that_is_no_toml_value_is_kept_as_text(base):
    """The fallback stays: printed (no quotes) is the string 'printed'."""
    assert blocks.spec.parse_assignment("blocks.ff.k1=printed") == ("blocks.ff.k1", "printed")


def _check_into(path: str, codes: list[int]) -> None:
    codes.append(main(["check", path]))


def _limit_memory() -> None:
    """In the child: at most 2 GiB of address space, so that reading /dev/zero fails fast."""
    resource.setrlimit(resource.RLIMIT_AS, (2 * 2**30, 2 * 2**30))


def test_a_device_is_refused_without_reading_it():
    """`ltvff check /dev/zero` in a child process of bounded memory and time."""
    command = [sys.executable, "-m", "ltvff.cli", "check", "/dev/zero"]
    done = subprocess.run(
        command, preexec_fn=_limit_memory, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == EXIT_BAD_INPUT
    assert (
        done.stderr == "ltvff: error: /dev/zero: not a regular file: a spec is a TOML text file\n"
    )


def test_folders_and_fifos_are_refused_without_reading(tmp_path, capsys):
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    for path in (str(tmp_path), str(fifo)):
        done: list[int] = []
        worker = threading.Thread(target=_check_into, args=(path, done), daemon=True)
        worker.start()
        worker.join(timeout=20)
        if worker.is_alive():  # blocked reading: free it, then fail
            with open(fifo, "w"):
                pass
            pytest.fail(f"reading {path} blocked")
        assert done == [EXIT_BAD_INPUT]
        err = capsys.readouterr().err
        assert f"error: {path}: not a regular file" in err and len(err.splitlines()) == 1


def test_a_spec_above_the_size_limit_is_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(blocks.spec, "MAX_SPEC_BYTES", len(BASE) - 1)
    path = tmp_path / "big.toml"
    path.write_text(BASE)
    one_line_error(capsys, ["check", str(path)], f"error: {path}: larger than")
    monkeypatch.setattr(blocks.spec, "MAX_SPEC_BYTES", len(BASE))
    assert load_spec(path).data["blocks"]["g"]["gain"] == 2.0


def test_an_extended_spec_is_read_the_same_way(tmp_path, capsys):
    (tmp_path / "parent.toml").write_bytes(b"x = '\xfe'\n")
    child = tmp_path / "child.toml"
    child.write_text('extends = "parent.toml"\n')
    named = f"error: {tmp_path / 'parent.toml'}: not UTF-8 text: byte 0xfe at offset 5 (line 1)"
    one_line_error(capsys, ["check", str(child)], named)


def test_a_spec_given_as_text_is_read_the_same_way():
    with pytest.raises(BuildError) as info:
        parse_spec("x = " + "[" * 5000 + "]" * 5000, "text")
    assert info.value.key == "text"


# --- integers a compiled loop can hold ---------------------------------------------------------


@pytest.mark.parametrize(
    ("value", "said"),
    [
        ("1e300", "rate must be a positive integer"),
        (str(2**31 + 1), "of at most 2^31"),
        ("2.5", "rate must be a positive integer"),
    ],
)
def test_a_rate_the_loop_cannot_hold_is_refused_by_check(base, capsys, value, said):
    args = ["check", str(base), "--set", f"blocks.g.rate={value}"]
    one_line_error(capsys, args, "error: blocks.g.rate: ", said)


def test_the_largest_rate_compiles_and_holds_its_output(tmp_path):
    """rate 2^31 runs at k = 0 only within these samples: its output is held from there."""
    d = Diagram()
    d.add("src", "ramp", slope=1000.0)
    d.add("g", "gain", gain=2.0, rate=MAX_RATE)
    d.connect("src.y", "g.u")
    results = d.build(1e-3).run(samples=4)
    np.testing.assert_array_equal(results["src.y"], [0.0, 1.0, 2.0, 3.0])
    np.testing.assert_array_equal(results["g.y"], [0.0, 0.0, 0.0, 0.0])


@pytest.mark.parametrize(
    ("value", "said"),
    [
        (10**400, "must be an integer >= 1 and <= 4096"),
        (1e300, "must be an integer >= 1 and <= 4096"),
        (np.float64("nan"), "must be an integer"),
        (True, "must be an integer"),
        (0, ">= 1 and <= 4096, got 0"),
    ],
)
def test_integer_parameters_are_refused_outside_their_range(value, said):
    with pytest.raises(BuildError, match=said) as info:
        Diagram().add("g", "gain", width=value)
    assert info.value.key == "g.width"


def test_an_unbounded_integer_parameter_stops_at_2_53():
    param = Param(0, kind="integer", name="n")
    assert param.validate(float(INTEGER_LIMIT)) == INTEGER_LIMIT
    for value in (INTEGER_LIMIT + 1, -INTEGER_LIMIT - 1, 2**64):
        with pytest.raises(BuildError, match=r">= -2\^53 and <= 2\^53"):
            param.validate(value)


def test_an_integer_beyond_a_float_is_refused_for_a_number_parameter():
    with pytest.raises(BuildError, match="must be a number") as info:
        Diagram().add("g", "gain", gain=10**400)
    assert info.value.key == "g.gain"


# --- 'module:function' strings and empty values ------------------------------------------------


@pytest.fixture
def noisy_module(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A module that, when imported, writes a file (so a test can see whether it ran)."""
    marker = tmp_path / "imported"
    (tmp_path / "noisy_ltvff_mod.py").write_text(
        f"open({str(marker)!r}, 'w').close()\n\ndef f(t):\n    return t\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "noisy_ltvff_mod", raising=False)
    return marker


def function_spec(tmp_path: Path, function: str) -> Path:
    path = tmp_path / "fn.toml"
    path.write_text(
        f'connect = []\n[sim]\nTs = 1e-3\nt_end = 0.005\n[blocks.f]\ntype = "function"\n'
        f"function = {function!r}\n".replace("'", '"')
    )
    return path


@pytest.mark.parametrize("function", ["noisy_ltvff_mod:f()", "noisy_ltvff_mod:f x", ".x:y", ":y"])
def test_a_malformed_function_path_is_refused_before_importing(
    tmp_path, capsys, noisy_module, function
):
    args = ["check", str(function_spec(tmp_path, function))]
    one_line_error(capsys, args, "error: blocks.f.function: ", "'package.module:function'")
    assert not noisy_module.exists()


@pytest.mark.parametrize("function", ["os:getcwd", "math:pi", "noisy_ltvff_mod:f"])
def test_a_function_path_must_name_an_njit_function(tmp_path, capsys, noisy_module, function):
    args = ["check", str(function_spec(tmp_path, function))]
    one_line_error(capsys, args, "error: blocks.f.function: ", "decorate it with @numba.njit")


def test_a_module_that_fails_to_import_is_one_line(tmp_path, capsys, monkeypatch):
    (tmp_path / "broken_ltvff_mod.py").write_text("raise ValueError('half written')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    args = ["check", str(function_spec(tmp_path, "broken_ltvff_mod:f"))]
    one_line_error(capsys, args, "error: blocks.f.function: ", "ValueError: half written")


def test_every_function_parameter_takes_only_njit_functions():
    param = Param(kind="function", name="f")

    def plain(t: float) -> float:
        return t

    with pytest.raises(BuildError, match=r"numba\.njit") as info:
        param.validate(plain)
    assert info.value.key == "f"
    jitted = numba.njit(plain)
    assert param.validate(jitted) is jitted


def test_an_empty_gain_names_the_gain(base, capsys):
    args = ["check", str(base), "--set", "blocks.g.gain=[]"]
    one_line_error(capsys, args, "error: blocks.g.gain: must not be empty")


def test_empty_stays_valid_where_the_default_is_empty():
    """lti's x0 = [] means zeros: its default is empty."""
    Diagram().add("p", "lti", num=[1.0], den=[1.0, 1.0], x0=[])


# --- names used in paths -----------------------------------------------------------------------


@pytest.mark.parametrize("name", ["../../x", "/abs", "a/b", "..", ".hidden", "", "x" * 101, 5])
def test_sim_name_must_be_a_plain_name(base, capsys, name):
    value = repr(name).replace("'", '"')
    one_line_error(capsys, ["check", str(base), "--set", f"sim.name={value}"], "error: sim.name: ")


def test_a_plain_sim_name_is_used_and_a_file_stem_made_plain():
    assert Spec({"sim": {"name": "run-2.b_c"}}).name == "run-2.b_c"
    assert Spec({"sim": {}}, "/tmp/my spec (2).toml").name == "my_spec_2"
    assert Spec({"sim": {}}, "/tmp/..toml").name == "spec"
    assert Spec({"sim": 3}, "paper.toml").name == "paper"


def test_run_writes_under_out_named_by_a_plain_name(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "a b.toml"
    path.write_text(BASE)
    assert main(["run", str(path), "--python", "--no-rerun"]) == EXIT_OK
    assert (tmp_path / "out" / "a_b" / "results.npz").is_file()
    one_line_error(capsys, ["run", str(path), "--python", "--set", 'sim.name="../x"'], "sim.name")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a b.toml", "out"]


# --- results files -----------------------------------------------------------------------------


def test_a_truncated_or_foreign_results_file_is_an_error_naming_it(tmp_path):
    d = Diagram()
    d.add("c", "constant")
    saved = d.build(1e-3, mode="python").run(samples=3).save(tmp_path / "r.npz")
    data = saved.read_bytes()
    cases = {"truncated.npz": data[: len(data) // 2], "text.npz": b"hello", "empty.npz": b""}
    np.save(tmp_path / "array.npy", np.zeros(3))
    for name, content in cases.items():
        (tmp_path / name).write_bytes(content)
    for name in [*cases, "array.npy", "missing.npz"]:
        with pytest.raises(LtvffError) as info:
            Results.load(tmp_path / name)
        assert info.value.key == str(tmp_path / name)
    assert Results.load(saved).samples == 3


# --- a full disk -------------------------------------------------------------------------------


def no_space(*args: object, **kwargs: object) -> None:
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))  # as zipfile's write gives it


def test_a_full_disk_names_the_file_and_keeps_the_old_one(tmp_path, monkeypatch):
    d = Diagram()
    d.add("c", "constant")
    results = d.build(1e-3, mode="python").run(samples=3)
    target = results.save(tmp_path / "results.npz")
    monkeypatch.setattr(np, "savez", no_space)
    with pytest.raises(OSError) as info:
        results.save(target)
    assert info.value.errno == errno.ENOSPC and info.value.filename == str(target)
    assert [p.name for p in tmp_path.iterdir()] == ["results.npz"]
    assert Results.load(target).samples == 3


def test_the_command_names_the_file_the_disk_refused(base, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(np, "savez", no_space)
    out = tmp_path / "out"
    args = ["run", str(base), "--python", "--no-rerun", "--out", str(out)]
    one_line_error(capsys, args, f"error: {out / 'results.npz'}: No space left on device")
    assert list(out.iterdir()) == []


def test_an_os_error_without_a_file_is_one_line_without_an_empty_key(base, capsys, monkeypatch):
    monkeypatch.setattr(np, "savez", lambda *a, **k: (_ for _ in ()).throw(OSError("no fd")))
    monkeypatch.setattr("blocks.files._naming", lambda exc, path: exc)  # as a bare OSError
    args = ["run", str(base), "--python", "--no-rerun", "--out", str(base.parent / "o")]
    assert one_line_error(capsys, args) == "ltvff: error: no fd"


@pytest.fixture
def tiny_disk(tmp_path: Path):
    """A 16 KiB tmpfs (root only; skipped where it cannot be mounted)."""
    mount = tmp_path / "tiny"
    mount.mkdir()
    made = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=16k", "tmpfs", str(mount)], capture_output=True
    )
    if made.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {made.stderr.decode().strip()}")
    yield mount
    subprocess.run(["umount", str(mount)], check=True)


def test_a_recording_that_fills_the_disk_names_it_and_leaves_no_partial_file(
    base, tiny_disk, capsys
):
    out = tiny_disk / "run"
    args = ["run", str(base), "--python", "--set", "sim.t_end=5", "--out", str(out)]
    one_line_error(capsys, args, f"error: {out / 'recording.rrd'}: No space left on device")
    assert list(out.iterdir()) == []


# --- a viewer that is not there ----------------------------------------------------------------


def closed_port() -> int:
    """A localhost port nothing listens on (bound, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_connect_to_no_viewer_writes_the_files_first(base, tmp_path, capsys):
    out = tmp_path / "out"
    url = f"rerun+http://127.0.0.1:{closed_port()}/proxy"
    args = ["run", str(base), "--python", "--connect", url, "--out", str(out)]
    one_line_error(capsys, args, "error: --connect: no rerun viewer at", f"results are in {out}")
    assert Results.load(out / "results.npz").samples == 5
    assert (out / "recording.rrd").stat().st_size > 0


def test_spawn_without_a_display_is_refused_before_the_run(base, tmp_path, capsys, monkeypatch):
    import rerun as rr

    for name in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(rr.RecordingStream, "spawn", lambda *a, **k: pytest.fail("spawned"))
    out = tmp_path / "out"
    args = ["run", str(base), "--python", "--spawn", "--out", str(out)]
    one_line_error(capsys, args, "error: --spawn: no display")
    assert not out.exists()  # refused before the folder is made


@pytest.mark.parametrize(
    ("args", "named"),
    [(["--connect", "http://x/proxy"], "--connect"), (["--spawn", "--no-rerun"], "--no-rerun")],
)
def test_a_viewer_that_cannot_be_had_is_refused_before_the_run(base, tmp_path, capsys, args, named):
    out = tmp_path / "out"
    one_line_error(capsys, ["run", str(base), "--python", *args, "--out", str(out)], named)
    assert not out.exists()  # refused before the folder is made


def test_the_viewer_is_contacted_after_the_files_are_written(base, tmp_path, monkeypatch):
    from ltvff.recording import RerunRecording

    out, seen = tmp_path / "out", []
    monkeypatch.setattr(
        RerunRecording, "show", lambda self, **kw: seen.append(sorted(os.listdir(out)))
    )
    url = f"rerun+http://127.0.0.1:{closed_port()}/proxy"
    assert main(["run", str(base), "--python", "--connect", url, "--out", str(out)]) == EXIT_OK
    assert len(seen) == 1 and {"recording.rrd", "results.npz", "spec.toml"} <= set(seen[0])


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_connect_sends_the_written_recording_to_a_viewer(base, tmp_path, request):
    port, saved = request.getfixturevalue("proxy")  # the rerun proxy of the recording tests
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    args = ["run", str(base), "--python", "--connect", url, "--out", str(tmp_path / "out")]
    assert main(args) == EXIT_OK
    assert received_rows(saved, "/signals/g/y", 5) == 5
    assert read_rrd(saved, blueprint=True).static  # the layout came along


def test_a_live_viewer_that_is_not_there_is_an_error_naming_it():
    """A RerunRecording streaming during the run (the library's way) fails as one LtvffError."""
    from ltvff.recording import RerunRecording

    d = Diagram()
    d.add("c", "constant")
    url = f"rerun+http://127.0.0.1:{closed_port()}/proxy"
    with pytest.raises(LtvffError, match="no rerun viewer took the recording") as info:
        d.build(1e-3, mode="python").run(samples=3, loggers=[RerunRecording(connect=url)])
    assert info.value.key == "connect"
